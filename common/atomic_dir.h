// Replacing a whole directory of files so that, at every instant (a SIGKILL or a power cut
// included), the directory holds either its old complete set of files or the new complete set.
//
// ReplaceDirectoryAtomically(DIR, write):
//   1. removes a leftover DIR.next and creates it empty;
//   2. `write(DIR.next)` writes the new set into it;
//   3. fsyncs every file in DIR.next and DIR.next itself;
//   4. swaps DIR.next and DIR with renameat2(RENAME_EXCHANGE) (a plain rename when DIR does not
//      exist yet), fsyncs the parent;
//   5. removes DIR.next, now the old set.
// A crash leaves DIR complete (old or new) and maybe a DIR.next (partial new, or complete old):
// RecoverDirectory(DIR) at start removes it. Where the file system cannot exchange (EINVAL), step
// 4 renames DIR to DIR.old, DIR.next to DIR, and removes DIR.old; RecoverDirectory then puts a
// DIR.old back when DIR is missing.
#ifndef RPL_COMMON_ATOMIC_DIR_H_
#define RPL_COMMON_ATOMIC_DIR_H_

#include <functional>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace rpl {

// The steps of ReplaceDirectoryAtomically, for tests that stop a process after one of them.
enum class ReplaceStep {
  kStagingCreated,  // DIR.next exists, empty
  kStagingWritten,  // write() returned OK
  kStagingSynced,   // files and DIR.next fsynced
  kSwapped,         // DIR is the new set, DIR.next the old (or gone), parent fsynced
  kOldRemoved,      // done
};

struct ReplaceDirectoryOptions {
  // Called after each step (tests: _exit() there to simulate a crash).
  std::function<void(ReplaceStep)> after_step;
  // Tests: behave as if the file system could not exchange (the rename fallback).
  bool no_exchange = false;
};

// See above. `write` gets the staging directory's path. On error (of `write` or of a step) DIR
// is unchanged, the staging directory is removed, and the error names the path and the reason.
absl::Status ReplaceDirectoryAtomically(
    const std::string& dir, const std::function<absl::Status(const std::string& staging)>& write,
    const ReplaceDirectoryOptions& options = {});

// What RecoverDirectory did, for the caller's log; empty when there was nothing to do.
// Removes a leftover DIR.next; renames DIR.old back to DIR when DIR is missing, else removes it.
absl::StatusOr<std::string> RecoverDirectory(const std::string& dir);

// The staging directory of DIR ("DIR.next").
std::string StagingDirectory(const std::string& dir);

}  // namespace rpl

#endif  // RPL_COMMON_ATOMIC_DIR_H_
