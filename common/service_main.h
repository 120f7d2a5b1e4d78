// The main() of the service binaries (rpl-replay, rpl-learner, rpl-actor), around their
// Run(): SIGINT and SIGTERM blocked before any thread starts (gRPC's included), so that Run
// can wait for them; gRPC held for the life of the process, since destroying the last gRPC
// object would otherwise run gRPC's library shutdown, which can wait ~10 s for its executor;
// the command line parsed (service_args.h); and an exit without library teardown once Run has
// stopped and written everything. Needs gRPC (only the binaries include it).
#ifndef RPL_COMMON_SERVICE_MAIN_H_
#define RPL_COMMON_SERVICE_MAIN_H_

#include <signal.h>
#include <time.h>

#include <atomic>
#include <cstdio>
#include <functional>
#include <string>
#include <thread>
#include <vector>

#include "common/service_args.h"
#include "grpc/grpc.h"

namespace rpl {

// The stop signals the service binaries block in every thread and wait for.
inline sigset_t StopSignalSet() {
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGTERM);
  return set;
}

// Sets `stop` once SIGINT or SIGTERM arrives (ServiceMain blocks both in every thread), from a
// thread of its own, and says so on stderr ("PROGRAM: SIGTERM, WHAT"); the destructor joins
// the thread. The one signal waiter of the service binaries: their Run functions take the
// flag, as their tests do.
class StopOnSignal {
 public:
  StopOnSignal(const char* program, const char* what) {
    thread_ = std::thread([this, program, what] {
      const sigset_t set = StopSignalSet();
      const timespec period{0, 100'000'000};
      while (!finished_.load()) {
        const int sig = sigtimedwait(&set, nullptr, &period);
        if (sig == SIGINT || sig == SIGTERM) {
          std::fprintf(stderr, "%s: %s, %s\n", program, sig == SIGINT ? "SIGINT" : "SIGTERM", what);
          stop_.store(true);
          return;
        }
      }
    });
  }
  ~StopOnSignal() {
    finished_.store(true);
    thread_.join();
  }
  StopOnSignal(const StopOnSignal&) = delete;
  StopOnSignal& operator=(const StopOnSignal&) = delete;

  std::atomic<bool>* flag() { return &stop_; }

 private:
  std::atomic<bool> stop_{false}, finished_{false};
  std::thread thread_;
};

[[noreturn]] inline void ServiceMain(int argc, char** argv, const char* program,
                                     const char* usage, const std::vector<std::string>& options,
                                     const std::function<int(const ServiceArgs&)>& run) {
  const sigset_t stop_signals = StopSignalSet();
  pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);
  // A shell starts background jobs with SIGINT ignored, and an ignored signal is discarded
  // even while blocked: restore the default so that sigtimedwait sees it.
  signal(SIGINT, SIG_DFL);
  signal(SIGTERM, SIG_DFL);
  grpc_init();
  ServiceArgs args;
  if (auto exit_code = ParseServiceArgs(argc, argv, program, usage, options, &args)) {
    ExitNow(*exit_code);
  }
  ExitNow(run(args));
}

}  // namespace rpl

#endif  // RPL_COMMON_SERVICE_MAIN_H_
