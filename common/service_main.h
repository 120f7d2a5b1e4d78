// The main() of the service binaries (rpl-replay, rpl-learner, rpl-actor), around their
// Run(): SIGINT and SIGTERM blocked before any thread starts (gRPC's included), so that Run
// can wait for them; gRPC held for the life of the process, since destroying the last gRPC
// object would otherwise run gRPC's library shutdown, which can wait ~10 s for its executor;
// the command line parsed (service_args.h); and an exit without library teardown once Run has
// stopped and written everything. Needs gRPC (only the binaries include it).
#ifndef RPL_COMMON_SERVICE_MAIN_H_
#define RPL_COMMON_SERVICE_MAIN_H_

#include <signal.h>

#include <functional>
#include <string>
#include <vector>

#include "common/service_args.h"
#include "grpc/grpc.h"

namespace rpl {

[[noreturn]] inline void ServiceMain(int argc, char** argv, const char* program,
                                     const char* usage, const std::vector<std::string>& options,
                                     const std::function<int(const ServiceArgs&)>& run) {
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGINT);
  sigaddset(&stop_signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);
  grpc_init();
  ServiceArgs args;
  if (auto exit_code = ParseServiceArgs(argc, argv, program, usage, options, &args)) {
    ExitNow(*exit_code);
  }
  ExitNow(run(args));
}

}  // namespace rpl

#endif  // RPL_COMMON_SERVICE_MAIN_H_
