// Locating the project's other executables (rpl-replay, rpl-learner, rpl-actor) from a tool
// that starts them (`rpl fleet up`, `rpl bench fleet`).
#ifndef RPL_COMMON_FIND_BINARY_H_
#define RPL_COMMON_FIND_BINARY_H_

#include <string>

#include "absl/status/statusor.h"

namespace rpl {

// The executable `name`, the first of: `bin_dir`/name (when bin_dir is not empty),
// $RPL_BIN_DIR/name, beside this process's executable (installed together), and
// ../`component`/name from it (the build tree: build/cli/rpl -> build/replay/rpl-replay).
// NotFound listing the paths tried.
absl::StatusOr<std::string> FindBinary(const std::string& name, const std::string& component,
                                       const std::string& bin_dir = "");

}  // namespace rpl

#endif  // RPL_COMMON_FIND_BINARY_H_
