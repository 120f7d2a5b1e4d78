// The actor's policy state file (actor/policy_state.h LoadPolicyState): STATE_DIR/
// applied_policy.state as a restarted rpl-actor reads it. The first input byte picks the mode:
// even, the rest is the file as it is (the header, its digests and the message all fuzzed);
// odd, the rest is 8 bytes of version and then the message bytes, written under a header whose
// digests are right, so that the message parse and its agreement with the header are reached.
// Invariants: an intact state has an intact header, no problem, and a message whose version
// and weights digest are the header's; a damaged one has a problem with a message and no
// message; a header's version is kept only when the header is intact.
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "actor/policy_state.h"
#include "common/sha256.h"
#include "fuzz/fuzz_util.h"
#include "rpl/v1/policy.pb.h"

namespace {

std::string WithRightDigests(uint64_t version, absl::string_view body) {
  rpl::v1::PolicyVersion parsed;
  std::string weights_sha(64, 'a');
  if (parsed.ParseFromArray(body.data(), static_cast<int>(body.size())) &&
      parsed.weights_sha256().size() == 64) {
    weights_sha = parsed.weights_sha256();
  }
  const std::string header = absl::StrCat(
      "rpl-actor-policy-state 1\nversion ", version, "\nweights_sha256 ", weights_sha,
      "\nmessage_bytes ", body.size(), "\nmessage_sha256 ", rpl::Sha256Hex(body), "\n");
  return absl::StrCat(header, "header_sha256 ", rpl::Sha256Hex(header), "\n", body);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const std::string_view rest(reinterpret_cast<const char*>(data + 1), size - 1);
  std::string file;
  if ((data[0] & 1) == 0) {
    file = std::string(rest);
  } else {
    if (rest.size() < 8) return 0;
    uint64_t version;
    std::memcpy(&version, rest.data(), 8);
    file = WithRightDigests(version, absl::string_view(rest.data() + 8, rest.size() - 8));
  }
  const std::string dir = rpl::fuzz::ScratchDir() + "/state";
  std::filesystem::create_directories(dir);
  rpl::fuzz::WriteScratch(std::string("state/") + rpl::actor::kPolicyStateFileName, file);
  const rpl::actor::StoredPolicyState s = rpl::actor::LoadPolicyState(dir);
  rpl::fuzz::Check(s.found, "an existing state file not found");
  if (s.message.has_value()) {
    rpl::fuzz::Check(s.header_ok && s.problem.ok(), "a message from a damaged state");
    rpl::fuzz::Check(s.message->version() == s.version, "the message's version is not the header's");
    rpl::fuzz::Check(s.message->weights_sha256() == s.weights_sha256,
                     "the message's weights digest is not the header's");
  } else {
    rpl::fuzz::Check(!s.problem.ok(), "no message and no problem");
    rpl::fuzz::Explain(s.problem.ToString());
    rpl::fuzz::Check(!s.problem.message().empty(), "a problem without a message");
  }
  if (!s.header_ok) {
    rpl::fuzz::Check(s.version == 0 && s.weights_sha256.empty(), "a version from a damaged header");
  }
  return 0;
}
