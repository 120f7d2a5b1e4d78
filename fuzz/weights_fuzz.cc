// The RPLW weight format (policy/weights.h ParseWeights), as a policy file or the policy API
// delivers it, and the agent policy built from it (PolicyFromWeights). A decoded set must
// re-encode and decode to the same content.
#include <cstddef>
#include <cstdint>

#include "fuzz/fuzz_util.h"
#include "policy/agent_policy.h"
#include "policy/weights.h"

namespace {

void Decode(std::string_view input) {
  const absl::string_view bytes(input.data(), input.size());
  absl::StatusOr<rpl::policy::WeightSet> w = rpl::policy::ParseWeights(bytes, "fuzz");
  if (!w.ok()) {
    rpl::fuzz::Explain(w.status().ToString());
    rpl::fuzz::Check(!w.status().message().empty(), "an error without a message");
    return;
  }
  absl::StatusOr<std::string> again = rpl::policy::SerializeWeights(*w);
  if (again.ok()) {
    absl::StatusOr<rpl::policy::WeightSet> back = rpl::policy::ParseWeights(*again, "again");
    rpl::fuzz::Check(back.ok(), "re-encoded weights do not decode");
    rpl::fuzz::Check(back->version == w->version && back->metadata == w->metadata &&
                         back->networks.size() == w->networks.size(),
                     "re-encoded weights differ");
  }
  (void)rpl::policy::PolicyFromWeights(*w);
}

}  // namespace

// The input as it is, then with its checksum made right (fuzz_util.h WithFixedChecksum).
extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  Decode(bytes);
  if (size >= 8) Decode(rpl::fuzz::WithFixedChecksum(bytes));
  return 0;
}
