// rpl-replay's config: the YAML text is written to a file and loaded with LoadReplayConfig.
// That parser lives in replay/replay_main.cc (file-local), so this target compiles that file
// with its main() renamed; once the parser moves into a library, link that instead.
#include <cstddef>
#include <cstdint>

#include "fuzz/fuzz_util.h"

#define main rpl_replay_main_unused
#include "replay/replay_main.cc"
#undef main

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = rpl::fuzz::WriteScratch(
      "replay_config.yaml", std::string_view(reinterpret_cast<const char*>(data), size));
  auto config = rpl::replay::LoadReplayConfig(path);
  if (config.ok()) return 0;
  rpl::fuzz::Explain(config.status().ToString());
  rpl::fuzz::Check(!config.status().message().empty(), "an error without a message");
  return 0;
}
