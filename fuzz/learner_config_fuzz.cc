// rpl-learner's config (learner/learner_service.h): the YAML text is written to a file and loaded with LoadLearnerConfig (strict keys, types, ranges;
// errors name file:line and the field). Any input gives a config or a clear error.
#include <cstddef>
#include <cstdint>

#include "learner/learner_service.h"
#include "fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = rpl::fuzz::WriteScratch(
      "learner_config.yaml", std::string_view(reinterpret_cast<const char*>(data), size));
  auto config = rpl::learner::LoadLearnerConfig(path);
  if (config.ok()) return 0;
  rpl::fuzz::Explain(config.status().ToString());
  rpl::fuzz::Check(!config.status().message().empty(), "an error without a message");
  return 0;
}
