// Status helpers in the style of Reverb's: propagate an error, or bind a StatusOr's value.
#ifndef RPL_COMMON_STATUS_MACROS_H_
#define RPL_COMMON_STATUS_MACROS_H_

#include "absl/status/status.h"
#include "absl/status/statusor.h"

#define RPL_CONCAT_INNER_(a, b) a##b
#define RPL_CONCAT_(a, b) RPL_CONCAT_INNER_(a, b)

// Returns from the enclosing function if `expr` (an absl::Status) is not OK.
#define RETURN_IF_ERROR(expr)                  \
  do {                                         \
    ::absl::Status rpl_status_ = (expr);       \
    if (!rpl_status_.ok()) return rpl_status_; \
  } while (0)

// `lhs` = value of the absl::StatusOr `expr`, or returns its error.
#define ASSIGN_OR_RETURN(lhs, expr) \
  ASSIGN_OR_RETURN_IMPL_(RPL_CONCAT_(rpl_statusor_, __LINE__), lhs, expr)
#define ASSIGN_OR_RETURN_IMPL_(tmp, lhs, expr) \
  auto tmp = (expr);                           \
  if (!tmp.ok()) return tmp.status();          \
  lhs = std::move(tmp).value()

#endif  // RPL_COMMON_STATUS_MACROS_H_
