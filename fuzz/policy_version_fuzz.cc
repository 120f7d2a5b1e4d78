// What a vehicle receives from the policy API: an rpl.v1.PolicyVersion message (protobuf
// bytes) checked by actor/policy_client.h VerifyPolicyVersion before a policy is applied.
// The first byte chooses whether the advertised SHA-256 is replaced by the true digest of the
// weight bytes, so that the checks behind the digest (format, version, kind, shape, residual
// flag, finiteness) are reached too.
#include <cstddef>
#include <cstdint>

#include "actor/policy_client.h"
#include "common/sha256.h"
#include "fuzz/fuzz_util.h"
#include "rpl/v1/policy.pb.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const bool fix_digest = data[0] & 1;
  rpl::v1::PolicyVersion message;
  if (!message.ParseFromArray(data + 1, static_cast<int>(size - 1))) return 0;
  if (fix_digest) message.set_weights_sha256(rpl::Sha256Hex(message.weights()));
  absl::StatusOr<rpl::actor::FetchedPolicy> got = rpl::actor::VerifyPolicyVersion(message);
  if (got.ok()) {
    rpl::fuzz::Check(got->version == message.version() && got->version != 0,
                     "an accepted policy with another version");
    rpl::fuzz::Check(got->weights == message.weights(), "accepted weights differ");
  } else {
    rpl::fuzz::Explain(got.status().ToString());
    rpl::fuzz::Check(!got.status().message().empty(), "an error without a message");
  }
  return 0;
}
