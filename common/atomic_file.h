// Writing a whole file so that readers see the old content or the new, never a mix.
#ifndef RPL_COMMON_ATOMIC_FILE_H_
#define RPL_COMMON_ATOMIC_FILE_H_

#include <string>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"

namespace rpl {

// Writes `bytes` to a temporary file beside `path` ("PATH.tmp.PID"), fsyncs it and renames it
// over `path`. On failure the temporary file is removed, `path` is unchanged, and the error
// (Internal) names the file and the reason.
absl::Status WriteFileAtomically(const std::string& path, absl::string_view bytes);

}  // namespace rpl

#endif  // RPL_COMMON_ATOMIC_FILE_H_
