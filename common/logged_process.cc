#include "common/logged_process.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/time/clock.h"

namespace rpl {

LoggedProcess::LoggedProcess(std::string name, const std::filesystem::path& log_dir)
    : name_(std::move(name)),
      out_path_((log_dir / (name_ + ".out")).string()),
      err_path_((log_dir / (name_ + ".err")).string()) {}

LoggedProcess::~LoggedProcess() { Kill(); }

absl::Status LoggedProcess::Spawn(const std::vector<std::string>& args) {
  if (args.empty()) return absl::InvalidArgumentError(absl::StrCat(name_, ": no program"));
  if (pid_ > 0) return absl::FailedPreconditionError(absl::StrCat(name_, ": already running"));
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  const int out = open(out_path_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  const int err = open(err_path_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (out < 0 || err < 0) {
    if (out >= 0) close(out);
    if (err >= 0) close(err);
    return absl::UnavailableError(absl::StrCat(name_, ": cannot open its logs ", out_path_));
  }
  sigset_t none;
  sigemptyset(&none);
  status_.reset();
  pid_ = fork();
  if (pid_ < 0) {
    close(out);
    close(err);
    return absl::UnavailableError(absl::StrCat(name_, ": fork: ", std::strerror(errno)));
  }
  if (pid_ == 0) {
    setpgid(0, 0);  // a terminal's Ctrl-C reaches the supervisor only
    sigprocmask(SIG_SETMASK, &none, nullptr);
    signal(SIGINT, SIG_DFL);
    signal(SIGTERM, SIG_DFL);
    dup2(out, 1);
    dup2(err, 2);
    execv(argv[0], argv.data());
    _exit(127);
  }
  close(out);
  close(err);
  return absl::OkStatus();
}

absl::StatusOr<std::string> LoggedProcess::WaitForLine(const std::string& prefix,
                                                       absl::Duration timeout) {
  const absl::Time deadline = absl::Now() + timeout;
  while (true) {
    std::ifstream in(out_path_);
    std::string line;
    // Only whole lines: the last one counts once its newline is there.
    while (std::getline(in, line)) {
      if (line.rfind(prefix, 0) == 0 && !in.eof()) return line.substr(prefix.size());
    }
    if (!Alive()) {
      // A line written just before the exit.
      std::ifstream again(out_path_);
      while (std::getline(again, line)) {
        if (line.rfind(prefix, 0) == 0) return line.substr(prefix.size());
      }
      return absl::UnavailableError(absl::StrCat(name_, " exited (", DescribeExit(),
                                                 ") before printing '", prefix, "'; see ",
                                                 err_path_, ": ", LastLines(err_path_, 5)));
    }
    if (absl::Now() >= deadline) {
      return absl::DeadlineExceededError(absl::StrCat(name_, " did not print '", prefix,
                                                      "' within ", absl::FormatDuration(timeout),
                                                      "; see ", err_path_));
    }
    absl::SleepFor(absl::Milliseconds(50));
  }
}

bool LoggedProcess::Alive() {
  if (pid_ <= 0) return false;
  int status = 0;
  if (waitpid(pid_, &status, WNOHANG) == pid_) {
    pid_ = -1;
    status_ = status;
    return false;
  }
  return true;
}

int LoggedProcess::Stop(int sig, absl::Duration timeout) {
  if (Alive()) {
    kill(pid_, sig);
    const absl::Time deadline = absl::Now() + timeout;
    while (Alive() && absl::Now() < deadline) absl::SleepFor(absl::Milliseconds(20));
    if (Alive()) {
      std::fprintf(stderr, "%s did not stop within %s, killing it\n", name_.c_str(),
                   absl::FormatDuration(timeout).c_str());
      Kill();
    }
  }
  return ExitCode();
}

void LoggedProcess::Kill() {
  if (pid_ <= 0) return;
  kill(pid_, SIGKILL);
  int status = 0;
  waitpid(pid_, &status, 0);
  status_ = status;
  pid_ = -1;
}

int LoggedProcess::ExitCode() const {
  if (!status_) return -1;
  return WIFEXITED(*status_) ? WEXITSTATUS(*status_) : 128 + WTERMSIG(*status_);
}

std::string LoggedProcess::DescribeExit() const {
  if (!status_) return "running";
  if (WIFEXITED(*status_)) return absl::StrCat("exit code ", WEXITSTATUS(*status_));
  return absl::StrCat("signal ", WTERMSIG(*status_));
}

std::string LoggedProcess::LastLines(const std::string& path, int n) {
  std::ifstream in(path);
  std::vector<std::string> lines;
  std::string line;
  while (std::getline(in, line)) lines.push_back(line);
  const size_t from = lines.size() > size_t(n) ? lines.size() - n : 0;
  return absl::StrJoin(lines.begin() + from, lines.end(), " | ");
}

}  // namespace rpl
