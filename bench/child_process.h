// A child process started with fork() + execv() for the benchmarks: its stdin and stdout are
// pipes to this process, its stderr is this process's. The argument vector is built before
// fork(), so the child calls only async-signal-safe functions until execv().
#ifndef RPL_BENCH_CHILD_PROCESS_H_
#define RPL_BENCH_CHILD_PROCESS_H_

#include <sys/types.h>

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/time/time.h"

namespace rpl::bench {

class ChildProcess {
 public:
  // Starts argv[0] with `argv`. With `discard_stdout`, the child's stdout goes to /dev/null.
  static absl::StatusOr<ChildProcess> Start(const std::vector<std::string>& argv,
                                            bool discard_stdout = false);
  ChildProcess() = default;
  ChildProcess(ChildProcess&& other) noexcept { *this = std::move(other); }
  ChildProcess& operator=(ChildProcess&& other) noexcept;
  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;
  ~ChildProcess();  // Kill()

  pid_t pid() const { return pid_; }
  // Writes `text` to the child's stdin.
  bool Write(const std::string& text);
  // Closes the child's stdin.
  void CloseStdin();
  // The next line of the child's stdout (without the newline); DeadlineExceeded at the
  // timeout, OutOfRange at end of file.
  absl::StatusOr<std::string> ReadLine(absl::Duration timeout);
  // Everything the child writes to stdout until it closes it (or the timeout).
  std::string ReadAll(absl::Duration timeout);
  // Waits for the child to exit; its exit status (128 + signal when killed), or -1 at the
  // timeout.
  int Wait(absl::Duration timeout);
  // SIGKILL and reap (no-op once reaped).
  void Kill();

 private:
  pid_t pid_ = -1;
  int stdin_fd_ = -1, stdout_fd_ = -1;
  std::string buffered_;
  bool eof_ = false;
};

// Creates a fresh directory under $TMPDIR (else /tmp) named PREFIX-XXXXXX; removed by the
// destructor.
class TempDir {
 public:
  static absl::StatusOr<TempDir> Create(const std::string& prefix);
  TempDir() = default;
  TempDir(TempDir&& o) noexcept : path_(std::move(o.path_)) { o.path_.clear(); }
  TempDir& operator=(TempDir&& o) noexcept;
  ~TempDir();
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

}  // namespace rpl::bench

#endif  // RPL_BENCH_CHILD_PROCESS_H_
