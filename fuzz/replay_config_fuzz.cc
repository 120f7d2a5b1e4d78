// rpl-replay's config: the YAML text is written to a file and loaded with LoadReplayConfig
// (replay/replay_config.h).
#include <cstddef>
#include <cstdint>
#include <string>

#include "fuzz/fuzz_util.h"
#include "replay/replay_config.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = rpl::fuzz::WriteScratch(
      "replay_config.yaml", std::string_view(reinterpret_cast<const char*>(data), size));
  auto config = rpl::replay::LoadReplayConfig(path);
  if (config.ok()) return 0;
  rpl::fuzz::Explain(config.status().ToString());
  rpl::fuzz::Check(!config.status().message().empty(), "an error without a message");
  return 0;
}
