// The actor's non-volatile policy state: the last policy version it applied, kept in its
// state_dir so that a restarted actor neither forgets how far it got (a learner, or an attacker
// replaying an old, validly signed version, could otherwise move the vehicles back) nor drives
// the source policy alone until the learner answers.
//
// One file, STATE_DIR/applied_policy.state (kPolicyStateFileName), replaced as a whole
// (common/atomic_file.h: a temporary file beside it, fsync, rename, then an fsync of the
// directory), so that a SIGKILL or a power cut at any moment leaves the old state or the new one.
// Its layout is a text header of six lines, then the message:
//
//   rpl-actor-policy-state 1
//   version N
//   weights_sha256 HEX            (64 lowercase hex digits)
//   message_bytes LEN
//   message_sha256 HEX            (of the LEN bytes below)
//   header_sha256 HEX             (of the five lines above, their '\n' included)
//   <LEN bytes: the rpl.v1.PolicyVersion exactly as received, weights and signature included>
//
// The header's own digest makes the version number readable on its own: a damaged message
// (a flipped byte, a truncated file) still tells which version was applied, so that the actor
// keeps refusing older ones; a damaged header tells nothing.
//
// The functions check the file's structure only. The stored message is verified by its reader
// exactly as a downloaded version is (signature, digest, shape, finiteness: actor/policy_client.h
// VerifyPolicyVersion, and the actor's agent kind, gearbox and age checks).
//
// Thread-compatible: one writer per directory (one actor).
#ifndef RPL_ACTOR_POLICY_STATE_H_
#define RPL_ACTOR_POLICY_STATE_H_

#include <cstdint>
#include <optional>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "rpl/v1/policy.pb.h"

namespace rpl::actor {

inline constexpr char kPolicyStateFileName[] = "applied_policy.state";

// The path of the state file in `state_dir`.
std::string PolicyStatePath(const std::string& state_dir);

// Creates `state_dir` (and its parents) when missing, and removes temporary files a killed
// writer left there. Errors (FailedPrecondition) name the directory and the reason (not a
// directory, not writable).
absl::Status PrepareStateDir(const std::string& state_dir);

// Records `message` (a version as received, weights included) as the applied one, replacing
// the previous state atomically. Errors (Internal, InvalidArgument for a message without a
// version or weights) name the file; on error the previous state is unchanged.
absl::Status SavePolicyState(const std::string& state_dir, const rpl::v1::PolicyVersion& message);

// What the state file holds.
struct StoredPolicyState {
  // The file exists.
  bool found = false;
  // The header is intact: `version` and `weights_sha256` are what was recorded (else 0, "").
  bool header_ok = false;
  uint64_t version = 0;
  std::string weights_sha256;
  // The whole file is intact: the message as it was recorded (its version and weights_sha256
  // equal the header's).
  std::optional<rpl::v1::PolicyVersion> message;
  // When found but not intact: what is wrong (DataLoss naming the file, e.g. "truncated: the
  // header says 1234 message bytes, the file holds 1000"). OK otherwise.
  absl::Status problem;
};

// Reads the state file of `state_dir`. Never fails: a missing file is found = false, a damaged
// one is described in `problem`, an unreadable one too.
StoredPolicyState LoadPolicyState(const std::string& state_dir);

}  // namespace rpl::actor

#endif  // RPL_ACTOR_POLICY_STATE_H_
