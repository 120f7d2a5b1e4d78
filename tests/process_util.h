// A child process for tests that run the project's binaries: stdout on a pipe (read line by
// line with a timeout), stderr in a file, killed and reaped when the object goes away.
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
#include "gtest/gtest.h"

namespace rpl::testing_process {

struct Child {
  pid_t pid = -1;
  int out = -1;
  std::string buffered;

  Child() = default;
  Child(const Child&) = delete;
  Child& operator=(const Child&) = delete;

  // Starts args[0] (a path) with args; stdout to the pipe, stderr appended to stderr_path.
  void Spawn(const std::vector<std::string>& args, const std::string& stderr_path) {
    int fds[2];
    ASSERT_EQ(pipe(fds), 0);
    // Everything the child uses is prepared before fork: it only calls async-signal-safe
    // functions.
    std::vector<char*> argv;
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    pid = fork();
    if (pid == 0) {
      dup2(fds[1], 1);
      const int err = open(stderr_path.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      if (err >= 0) dup2(err, 2);
      close(fds[0]);
      close(fds[1]);
      execv(argv[0], argv.data());
      _exit(127);
    }
    close(fds[1]);
    out = fds[0];
  }

  // The next stdout line, or "" at EOF or the timeout.
  std::string ReadLine(absl::Duration timeout) {
    const absl::Time deadline = absl::Now() + timeout;
    while (true) {
      const size_t nl = buffered.find('\n');
      if (nl != std::string::npos) {
        std::string line = buffered.substr(0, nl);
        buffered.erase(0, nl + 1);
        return line;
      }
      const int ms = static_cast<int>(absl::ToInt64Milliseconds(deadline - absl::Now()));
      if (ms <= 0 || out < 0) return "";
      pollfd p{out, POLLIN, 0};
      if (poll(&p, 1, ms) <= 0) return "";
      char buf[4096];
      const ssize_t n = read(out, buf, sizeof buf);
      if (n <= 0) return "";
      buffered.append(buf, n);
    }
  }

  // Reads lines until one starts with `prefix`; the rest of that line, or "" at the timeout.
  std::string WaitForLine(const std::string& prefix, absl::Duration timeout) {
    const absl::Time deadline = absl::Now() + timeout;
    while (absl::Now() < deadline) {
      std::string line = ReadLine(deadline - absl::Now());
      if (line.rfind(prefix, 0) == 0) return line.substr(prefix.size());
      if (line.empty() && out >= 0 && absl::Now() >= deadline) break;
    }
    return "";
  }

  // The exit status, 128 + signal for a killed child, or -1 after killing it at the timeout.
  int Wait(absl::Duration timeout) {
    const absl::Time deadline = absl::Now() + timeout;
    int status = 0;
    while (absl::Now() < deadline) {
      if (waitpid(pid, &status, WNOHANG) == pid) {
        pid = -1;
        if (out >= 0) close(out);
        out = -1;
        return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      }
      absl::SleepFor(absl::Milliseconds(20));
    }
    Kill();
    return -1;
  }

  void Signal(int sig) {
    if (pid > 0) kill(pid, sig);
  }

  void Kill() {
    if (pid <= 0) return;
    kill(pid, SIGKILL);
    waitpid(pid, nullptr, 0);
    pid = -1;
    if (out >= 0) close(out);
    out = -1;
  }
  ~Child() { Kill(); }
};

inline std::string ReadFile(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

}  // namespace rpl::testing_process

#endif  // RPL_TESTS_PROCESS_UTIL_H_
