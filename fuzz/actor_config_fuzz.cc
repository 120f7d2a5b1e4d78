// rpl-actor's config (actor/actor.h): the YAML text is written to a file and loaded with LoadActorConfig (strict keys, types, ranges;
// errors name file:line and the field). Any input gives a config or a clear error.
#include <cstddef>
#include <cstdint>

#include "actor/actor.h"
#include "fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = rpl::fuzz::WriteScratch(
      "actor_config.yaml", std::string_view(reinterpret_cast<const char*>(data), size));
  auto config = rpl::actor::LoadActorConfig(path);
  if (config.ok()) return 0;
  rpl::fuzz::Explain(config.status().ToString());
  rpl::fuzz::Check(!config.status().message().empty(), "an error without a message");
  return 0;
}
