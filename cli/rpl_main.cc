// rpl: the rpl-powertrain command line. Each subcommand group (cli/commands.h) adds its flags
// and what runs it; this parses the command line and runs the parsed subcommand, whose Status
// becomes the exit code (0 ok, 1 runtime error, 2 bad input: cli::ExitCodeOf).
#include "CLI/CLI.hpp"
#include "cli/commands.h"
#include "common/allocator.h"

int main(int argc, char** argv) {
  rpl::TuneAllocatorForLargeBatches();
  CLI::App app{"rpl-powertrain: residual policy learning for truck powertrain control"};
  app.require_subcommand(1);
  rpl::cli::Commands commands;
  rpl::cli::AddEvalCommands(app, &commands);
  rpl::cli::AddBenchCommands(app, &commands);
  rpl::cli::AddInspectCommand(app, &commands);
  rpl::cli::AddPolicyCommands(app, &commands);
  rpl::cli::AddOpsCommands(app, &commands);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int rc = app.exit(e);  // prints help or the error
    return rc == 0 ? 0 : 2;
  }
  return commands.RunParsed();
}
