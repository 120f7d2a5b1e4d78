// A supervised child process: started with fork() + execv() in its own process group (a
// terminal's Ctrl-C reaches only the supervisor), the default dispositions of SIGINT and SIGTERM
// and an empty signal mask, its stdout and stderr in log files. What `rpl fleet up` runs its
// services with; the supervisor reads a child's announcements ("listening on ...") from its
// stdout log. The argument vector is built before fork(), so the child calls only
// async-signal-safe functions until execv().
#ifndef RPL_COMMON_LOGGED_PROCESS_H_
#define RPL_COMMON_LOGGED_PROCESS_H_

#include <sys/types.h>

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"

namespace rpl {

class LoggedProcess {
 public:
  // Logs: log_dir/NAME.out and log_dir/NAME.err (truncated by Spawn).
  LoggedProcess(std::string name, const std::filesystem::path& log_dir);
  LoggedProcess(const LoggedProcess&) = delete;
  LoggedProcess& operator=(const LoggedProcess&) = delete;
  ~LoggedProcess();  // Kill()

  // Starts args[0] with `args`. Unavailable naming the process when a log cannot be opened or
  // fork fails; a binary that cannot be executed exits 127.
  absl::Status Spawn(const std::vector<std::string>& args);

  // The rest of the first stdout line that starts with `prefix`, waiting up to `timeout`.
  // Unavailable (naming the exit and the last lines of its stderr) when the child exits
  // first, DeadlineExceeded at the timeout.
  absl::StatusOr<std::string> WaitForLine(const std::string& prefix, absl::Duration timeout);

  // Whether it runs (reaps it when it has exited).
  bool Alive();
  // Sends `sig` and waits up to `timeout` for the exit; SIGKILL after that. The exit code
  // (128 + signal when killed by one).
  int Stop(int sig, absl::Duration timeout);
  // SIGKILL and reap (no-op once reaped).
  void Kill();

  // The exit code once reaped (128 + signal), -1 while running or never started.
  int ExitCode() const;
  // "exit code N", "signal N" or "running".
  std::string DescribeExit() const;
  // The last n lines of a file, joined with " | ".
  static std::string LastLines(const std::string& path, int n);

  const std::string& name() const { return name_; }
  const std::string& out_path() const { return out_path_; }
  const std::string& err_path() const { return err_path_; }

 private:
  std::string name_, out_path_, err_path_;
  pid_t pid_ = -1;
  std::optional<int> status_;
};

}  // namespace rpl

#endif  // RPL_COMMON_LOGGED_PROCESS_H_
