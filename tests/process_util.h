// A child process for the tests that run the service binaries: stdout on a pipe (read line by
// line with a timeout), stderr into a file. argv and the stderr file are prepared before fork,
// so the child only calls async-signal-safe functions. The destructor kills what is left.
#ifndef RPL_TESTS_PROCESS_UTIL_H_
#define RPL_TESTS_PROCESS_UTIL_H_

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "absl/time/clock.h"
#include "absl/time/time.h"

namespace rpl::testing_process {

class Child {
 public:
  Child() = default;
  Child(const Child&) = delete;
  Child& operator=(const Child&) = delete;
  ~Child() { Kill(); }

  // Starts args[0] with args; false when the pipe, the file or fork fails.
  bool Spawn(const std::vector<std::string>& args, const std::string& stderr_path) {
    std::vector<char*> argv;
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    const int err = open(stderr_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    int fds[2];
    if (err < 0 || pipe(fds) != 0) return false;
    pid_ = fork();
    if (pid_ == 0) {
      dup2(fds[1], STDOUT_FILENO);
      dup2(err, STDERR_FILENO);
      close(fds[0]);
      close(fds[1]);
      execv(argv[0], argv.data());
      _exit(127);
    }
    close(fds[1]);
    close(err);
    out_ = fds[0];
    return pid_ > 0;
  }

  pid_t pid() const { return pid_; }
  bool Signal(int sig) const { return pid_ > 0 && kill(pid_, sig) == 0; }

  // The next stdout line (without '\n'), or "" at EOF or the timeout.
  std::string ReadLine(absl::Duration timeout) {
    const absl::Time deadline = absl::Now() + timeout;
    while (true) {
      const size_t nl = buffered_.find('\n');
      if (nl != std::string::npos) {
        std::string line = buffered_.substr(0, nl);
        buffered_.erase(0, nl + 1);
        lines_.push_back(line);
        return line;
      }
      const int ms = static_cast<int>(absl::ToInt64Milliseconds(deadline - absl::Now()));
      if (ms <= 0 || out_ < 0) return "";
      pollfd p{out_, POLLIN, 0};
      if (poll(&p, 1, ms) <= 0) return "";
      char buf[512];
      const ssize_t n = read(out_, buf, sizeof buf);
      if (n <= 0) return "";
      buffered_.append(buf, n);
    }
  }

  // Reads lines until one starts with `prefix`: that whole line, or "" at EOF or the timeout.
  std::string WaitForPrefix(const std::string& prefix, absl::Duration timeout) {
    const absl::Time deadline = absl::Now() + timeout;
    while (absl::Now() < deadline) {
      std::string line = ReadLine(deadline - absl::Now());
      if (line.rfind(prefix, 0) == 0 && !line.empty()) return line;
      if (line.empty() && !Running()) break;
    }
    return "";
  }
  // The rest of the first line that starts with `prefix` (e.g. the address after
  // "listening on "), or "" at EOF or the timeout.
  std::string WaitForLine(const std::string& prefix, absl::Duration timeout) {
    const std::string line = WaitForPrefix(prefix, timeout);
    return line.empty() ? "" : line.substr(prefix.size());
  }
  // Reads lines until one equals `want` (true), or EOF or the timeout (false).
  bool WaitForExactLine(const std::string& want, absl::Duration timeout) {
    const absl::Time deadline = absl::Now() + timeout;
    while (absl::Now() < deadline) {
      std::string line = ReadLine(deadline - absl::Now());
      if (line == want) return true;
      if (line.empty() && !Running()) return false;
    }
    return false;
  }
  // Reads what the child has written so far without waiting, into lines() (a partial last
  // line stays buffered). A test that leaves a chatty child running for long calls this now and
  // then: a pipe nobody reads fills (64 KiB) and the child blocks in its next write.
  void ReadAvailable() {
    while (out_ >= 0) {
      pollfd p{out_, POLLIN, 0};
      if (poll(&p, 1, 0) <= 0) break;
      char buf[4096];
      const ssize_t n = read(out_, buf, sizeof buf);
      if (n <= 0) break;
      buffered_.append(buf, n);
    }
    for (size_t nl; (nl = buffered_.find('\n')) != std::string::npos;) {
      lines_.push_back(buffered_.substr(0, nl));
      buffered_.erase(0, nl + 1);
    }
  }
  // Reads every line up to EOF (or the timeout).
  void ReadToEnd(absl::Duration timeout) {
    const absl::Time deadline = absl::Now() + timeout;
    while (absl::Now() < deadline && out_ >= 0) {
      if (ReadLine(deadline - absl::Now()).empty() && !Running()) break;
    }
  }
  // Every stdout line read so far, in order.
  const std::vector<std::string>& lines() const { return lines_; }

  // True while the process has not exited.
  bool Running() {
    if (pid_ <= 0) return false;
    int status = 0;
    if (waitpid(pid_, &status, WNOHANG) != pid_) return true;
    exit_code_ = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    pid_ = -1;
    return false;
  }

  // The exit status (128 + signal when killed by one), or -1 after killing it at the timeout.
  int Wait(absl::Duration timeout) {
    const absl::Time deadline = absl::Now() + timeout;
    while (absl::Now() < deadline) {
      if (!Running()) return exit_code_;
      absl::SleepFor(absl::Milliseconds(20));
    }
    Kill();
    return -1;
  }

  void Kill() {
    if (pid_ > 0) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
      pid_ = -1;
    }
    if (out_ >= 0) {
      close(out_);
      out_ = -1;
    }
  }

 private:
  pid_t pid_ = -1;
  int out_ = -1;
  int exit_code_ = -1;
  std::string buffered_;
  std::vector<std::string> lines_;
};

inline std::string ReadFile(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

}  // namespace rpl::testing_process

#endif  // RPL_TESTS_PROCESS_UTIL_H_
