// Whole files: written so that readers see the old content or the new, never a mix, and read
// back with an error that names the file. The one home of both for the project (keys,
// certificates, weights, checkpoints, state files).
#ifndef RPL_COMMON_ATOMIC_FILE_H_
#define RPL_COMMON_ATOMIC_FILE_H_

#include <sys/types.h>

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace rpl {

// Writes `bytes` to a temporary file beside `path` ("PATH.tmp.PID.N", permissions `mode`
// whatever the umask), fsyncs it, renames it over `path` and fsyncs the directory, so that
// the new content survives a power loss once this returns. On failure the temporary file is
// removed, `path` is unchanged, and the error names the file, the step and the reason:
// NotFound when the directory does not exist, Internal otherwise.
absl::Status WriteFileAtomically(const std::string& path, absl::string_view bytes,
                                 mode_t mode = 0644);

// The whole content of `path`. NotFound ("PATH: no such file") when it does not exist,
// PermissionDenied when it may not be read, InvalidArgument when it is not a regular file (a
// directory, a FIFO), Internal for any other failure to read it; `what` (e.g. "signing key")
// prefixes the message when given.
absl::StatusOr<std::string> ReadFileToString(const std::string& path, absl::string_view what = "");

}  // namespace rpl

#endif  // RPL_COMMON_ATOMIC_FILE_H_
