// The rpl command line, one file per subcommand group (cli/*_commands.cc): each group adds its
// subcommands and flags to the app and registers what runs each one; rpl_main.cc parses and
// runs the parsed one. What the groups share: one exit code per Status, the transport-security
// flags of the commands that serve policies, the simulator config loader, the figure printer.
#ifndef RPL_CLI_COMMANDS_H_
#define RPL_CLI_COMMANDS_H_

#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "common/signing.h"
#include "common/tls.h"
#include "fleet_sim/config.h"
#include "nlohmann/json.hpp"

namespace rpl::cli {

// The one mapping of a Status to rpl's exit code: 0 OK; 2 bad input (InvalidArgument, a
// missing file or entry: NotFound, a refused precondition: FailedPrecondition); 1 a runtime
// failure.
int ExitCodeOf(const absl::Status& s);

// Prints "PROGRAM: message" on stderr; returns ExitCodeOf(s).
int Fail(const absl::Status& s, const char* program = "rpl");

// The leaf subcommands and what runs each once parsed. Each group's flags are function-local
// statics of its Add* function: they live for the process, as the parsed values must.
class Commands {
 public:
  void Add(CLI::App* command, std::function<int()> run) {
    commands_.emplace_back(command, std::move(run));
  }
  // The run of the parsed subcommand's; 2 when none was parsed.
  int RunParsed() const {
    for (const auto& [command, run] : commands_) {
      if (command->parsed()) return run();
    }
    return 2;
  }

 private:
  std::vector<std::pair<CLI::App*, std::function<int()>>> commands_;
};

// rpl eval, rpl train (eval_commands.cc).
void AddEvalCommands(CLI::App& app, Commands* commands);
// rpl bench sim | learner | replay | replay-publisher | policy-api | fleet (bench_commands.cc).
void AddBenchCommands(CLI::App& app, Commands* commands);
// rpl inspect (inspect_command.cc).
void AddInspectCommand(CLI::App& app, Commands* commands);
// rpl serve-policy, fetch-policy, keygen, policy rollback | list, certs (policy_commands.cc).
void AddPolicyCommands(CLI::App& app, Commands* commands);
// rpl report, fleet up, health (ops_commands.cc).
void AddOpsCommands(CLI::App& app, Commands* commands);

// --tls-ca, --tls-cert or --tls-key given.
bool AnyTlsFlag(const TlsConfig& tls);

// --tls-ca, --tls-cert and --tls-key go together: InvalidArgument naming the first one missing
// when some are given, followed by `why`.
absl::Status CheckTlsFlagsTogether(const TlsConfig& tls, absl::string_view why);

// The transport security and signing of a command that serves policies (`rpl serve-policy`,
// `rpl train --serve`): the settings rpl-learner takes from its config (tls, fleet,
// signing_key_path), as flags. Without any, plaintext and unsigned, as rpl-learner without a
// tls section and a signing_key_path.
struct ServeSecurityFlags {
  TlsConfig tls;
  std::string fleet;
  std::string signing_key;
};
void AddServeSecurityOptions(CLI::App* cmd, ServeSecurityFlags* f);
// The signing key (null: unsigned), after checking the flags together and the TLS files.
absl::StatusOr<std::shared_ptr<const SigningKey>> LoadServeSecurity(const ServeSecurityFlags& f);
// "gRPC ..., signed by key K" for the start-up line.
std::string ServeSecuritySummary(const ServeSecurityFlags& f, const SigningKey* key);

// A simulator config file (empty path: the defaults).
absl::StatusOr<fleet_sim::SimConfig> LoadConfig(const std::string& path);

// Prints a service benchmark's figures: the JSON object, or one "name value" line per figure.
int PrintFigures(const absl::StatusOr<nlohmann::json>& r, bool as_json);

}  // namespace rpl::cli

#endif  // RPL_CLI_COMMANDS_H_
