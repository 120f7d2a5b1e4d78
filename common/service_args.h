// The command line of the service binaries (rpl-replay, rpl-learner, rpl-actor):
//   --config FILE (required), --check-config, --help, and the binary's own `--NAME VALUE`
//   (or `--NAME=VALUE`) options.
#ifndef RPL_COMMON_SERVICE_ARGS_H_
#define RPL_COMMON_SERVICE_ARGS_H_

#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace rpl {

struct ServiceArgs {
  std::string config;
  bool check_only = false;                    // --check-config: load, validate, exit
  std::map<std::string, std::string> values;  // the binary's own options, by name ("actor-id")
};

// Parses argv into *out. Returns the exit code when the binary should exit now (0 after
// printing `usage` for --help; 2 after naming a bad or missing argument on stderr), or nullopt
// to go on. `options`: the names (without "--") of the binary's own options that take a
// non-empty value.
inline std::optional<int> ParseServiceArgs(int argc, char** argv, const char* program,
                                           const char* usage,
                                           const std::vector<std::string>& options,
                                           ServiceArgs* out) {
  auto fail = [&](const std::string& what) {
    std::cerr << program << ": " << what << "\n" << usage;
    return 2;
  };
  std::vector<std::string> names = options;
  names.push_back("config");
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--help" || a == "-h") {
      std::cout << usage;
      return 0;
    }
    if (a == "--check-config") {
      out->check_only = true;
      continue;
    }
    bool matched = false;
    for (const std::string& name : names) {
      const std::string flag = "--" + name;
      std::string value;
      if (a == flag && i + 1 < argc) {
        value = argv[++i];
      } else if (a.rfind(flag + "=", 0) == 0) {
        value = a.substr(flag.size() + 1);
      } else {
        continue;
      }
      if (value.empty()) return fail(flag + " is empty");
      (name == "config" ? out->config : out->values[name]) = value;
      matched = true;
      break;
    }
    if (!matched) return fail("unexpected argument '" + a + "'");
  }
  if (out->config.empty()) return fail("--config FILE is required");
  return std::nullopt;
}

// Ends the process with `exit_code` once everything it owns is stopped and written: flushes
// stdio and exits without running library teardown, since gRPC's at-exit shutdown can wait
// up to ~10 s for its executor's poll timeout when a client connection is still open.
[[noreturn]] inline void ExitNow(int exit_code) {
  std::fflush(nullptr);
  std::_Exit(exit_code);
}

}  // namespace rpl

#endif  // RPL_COMMON_SERVICE_ARGS_H_
