#include "actor/policy_client.h"

#include <chrono>
#include <cmath>
#include <optional>

#include "absl/strings/cord.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/policy_manifest.h"
#include "common/sha256.h"
#include "common/status_macros.h"
#include "policy/weights.h"

namespace rpl::actor {
namespace {

std::string Join(const std::vector<int64_t>& v) {
  return absl::StrCat("[", absl::StrJoin(v, ", "), "]");
}

constexpr char kReasonPayload[] = "type.rpl-powertrain/policy-reject-reason";

absl::Status Reason(absl::Status s, absl::string_view reason) {
  return WithRejectReason(std::move(s), reason);
}

}  // namespace

std::string RejectReasonOf(const absl::Status& status) {
  auto r = status.GetPayload(kReasonPayload);
  return r ? std::string(*r) : std::string(kRejectMalformed);
}

absl::Status WithRejectReason(absl::Status status, absl::string_view reason) {
  status.SetPayload(kReasonPayload, absl::Cord(reason));
  return status;
}

absl::Status PolicyClientOptions::Validate() const {
  if (server_address.empty()) return absl::InvalidArgumentError("server_address is empty");
  if (vehicle_id.empty()) return absl::InvalidArgumentError("vehicle_id is empty");
  if (rpc_timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError(
        absl::StrCat("rpc_timeout (", absl::FormatDuration(rpc_timeout), ") has to be > 0"));
  }
  return absl::OkStatus();
}

absl::Status FromGrpc(const grpc::Status& s, absl::string_view what) {
  if (s.ok()) return absl::OkStatus();
  return absl::Status(static_cast<absl::StatusCode>(s.error_code()),
                      absl::StrCat(what, ": ", s.error_message()));
}

namespace {

// The manifest's signature under the vehicle's trusted keys: whether it verified (false for an
// unsigned version that the vehicle accepts); PermissionDenied naming the key otherwise.
absl::StatusOr<bool> CheckSignature(const rpl::v1::PolicyVersion& m, const PolicyTrust* trust,
                                    const std::string& where) {
  bool verified = false;
  if (trust != nullptr && !trust->keys.empty()) {
    PolicyManifest manifest;
    manifest.version = m.version();
    manifest.create_time_unix_ms = m.create_time_unix_ms();
    manifest.agent_kind = m.agent_kind() == rpl::v1::AGENT_KIND_RL    ? "rl"
                          : m.agent_kind() == rpl::v1::AGENT_KIND_RPL ? "rpl"
                                                                      : "unspecified";
    manifest.layer_sizes.assign(m.layer_sizes().begin(), m.layer_sizes().end());
    manifest.weights_sha256 = m.weights_sha256();
    manifest.weights_size_bytes = m.weights_size_bytes();
    manifest.residual_active = m.residual_active();
    manifest.rollback = m.rollback();
    manifest.rollback_to_version = m.rollback_to_version();
    manifest.key_id = m.signing_key_id();
    switch (CheckManifestSignature(trust->keys, manifest, m.signature())) {
      case SignatureCheck::kOk:
        verified = true;
        break;
      case SignatureCheck::kUnsigned:
        if (trust->require_signed) {
          return Reason(absl::PermissionDeniedError(
                            absl::StrCat(where,
                                         ": unsigned, and this vehicle requires signed "
                                         "policies")),
                        kRejectUnsigned);
        }
        break;
      case SignatureCheck::kUnknownKey:
        return Reason(
            absl::PermissionDeniedError(absl::StrCat(where, ": signed by key '", m.signing_key_id(),
                                                     "', which this vehicle does not trust")),
            kRejectUnknownKey);
      case SignatureCheck::kBadSignature:
        return Reason(absl::PermissionDeniedError(absl::StrCat(
                          where, ": the signature does not verify under key ", m.signing_key_id(),
                          " (altered manifest or forged signature)")),
                      kRejectBadSignature);
    }
  }
  return verified;
}

// The weight bytes: present, of the signed size, with the advertised sha256 (written to *sha),
// parsed, of the message's version.
absl::StatusOr<policy::WeightSet> CheckWeightBytes(const rpl::v1::PolicyVersion& m, bool verified,
                                                   const std::string& where, std::string* sha) {
  if (m.weights().empty()) {
    return Reason(absl::DataLossError(absl::StrCat(where, ": no weight bytes")), kRejectMalformed);
  }
  if ((verified || m.weights_size_bytes() != 0) && m.weights_size_bytes() != m.weights().size()) {
    return Reason(absl::DataLossError(absl::StrCat(where, ": weights_size_bytes says ",
                                                   m.weights_size_bytes(), ", received ",
                                                   m.weights().size(), " bytes")),
                  kRejectSha256);
  }
  *sha = Sha256Hex(m.weights());
  if (*sha != m.weights_sha256()) {
    return Reason(absl::DataLossError(absl::StrCat(where, ": sha256 mismatch: advertised '",
                                                   m.weights_sha256(), "', computed '", *sha, "'")),
                  kRejectSha256);
  }
  absl::StatusOr<policy::WeightSet> w = policy::ParseWeights(m.weights(), where);
  if (!w.ok()) {
    // The parser refuses a NaN or infinite parameter itself ("parameter N is not finite").
    const bool non_finite = absl::StrContains(w.status().message(), "is not finite");
    return Reason(w.status(), non_finite ? kRejectNonFinite : kRejectMalformed);
  }
  if (w->version != m.version()) {
    return Reason(absl::FailedPreconditionError(
                      absl::StrCat(where, ": the weights hold version ", w->version)),
                  kRejectMetadata);
  }
  return *std::move(w);
}

// The policy the weights hold against what the message says of it: rollback mark, agent kind,
// layer sizes, residual flag; and every parameter finite.
absl::StatusOr<policy::AgentPolicy> CheckPolicy(const rpl::v1::PolicyVersion& m,
                                                const policy::WeightSet& weights,
                                                const std::string& where) {
  // The rollback mark inside the weights (PolicyStore's "rollback_to_version") and the message's.
  uint64_t rollback_to = 0;
  if (auto r = weights.metadata.find("rollback_to_version"); r != weights.metadata.end()) {
    if (!absl::SimpleAtoi(r->second, &rollback_to)) rollback_to = 0;
  }
  if (m.rollback() != (rollback_to != 0) || m.rollback_to_version() != rollback_to) {
    return Reason(absl::FailedPreconditionError(absl::StrCat(
                      where, ": rollback says ", m.rollback(), " to ", m.rollback_to_version(),
                      ", the weights' metadata says ", rollback_to)),
                  kRejectMetadata);
  }
  absl::StatusOr<policy::AgentPolicy> p = policy::PolicyFromWeights(weights);
  if (!p.ok()) {
    return Reason(absl::FailedPreconditionError(absl::StrCat(where, ": ", p.status().message())),
                  kRejectMalformed);
  }
  const rpl::v1::AgentKind kind =
      p->kind == policy::AgentKind::kRl ? rpl::v1::AGENT_KIND_RL : rpl::v1::AGENT_KIND_RPL;
  if (kind != m.agent_kind()) {
    return Reason(absl::FailedPreconditionError(absl::StrCat(
                      where, ": agent_kind says ", rpl::v1::AgentKind_Name(m.agent_kind()),
                      ", the weights hold ", policy::AgentKindName(p->kind), " policy")),
                  kRejectMetadata);
  }
  const std::vector<int64_t> advertised(m.layer_sizes().begin(), m.layer_sizes().end());
  if (advertised != p->actor.layer_sizes()) {
    return Reason(absl::FailedPreconditionError(absl::StrCat(
                      where, ": network shape mismatch: layer_sizes says ", Join(advertised),
                      ", the actor is ", Join(p->actor.layer_sizes()))),
                  kRejectShape);
  }
  if (m.residual_active() != p->residual_active) {
    return Reason(absl::FailedPreconditionError(
                      absl::StrCat(where, ": residual_active says ", m.residual_active(),
                                   ", the weights' metadata says ", p->residual_active)),
                  kRejectMetadata);
  }
  for (int l = 0; l < p->actor.num_layers(); ++l) {
    if (!p->actor.weights(l).allFinite() || !p->actor.biases(l).allFinite()) {
      return Reason(
          absl::DataLossError(absl::StrCat(where, ": layer ", l, " has a non-finite parameter")),
          kRejectNonFinite);
    }
  }
  return *std::move(p);
}

}  // namespace

absl::StatusOr<FetchedPolicy> VerifyPolicyVersion(const rpl::v1::PolicyVersion& m,
                                                  const PolicyTrust* trust) {
  const std::string where = absl::StrCat("policy version ", m.version());
  if (m.version() == 0) {
    return Reason(absl::FailedPreconditionError("policy version 0 is not valid"), kRejectMalformed);
  }
  // The signature first: nothing of an unauthenticated message is looked at further.
  ASSIGN_OR_RETURN(const bool verified, CheckSignature(m, trust, where));
  std::string sha;
  ASSIGN_OR_RETURN(const policy::WeightSet w, CheckWeightBytes(m, verified, where, &sha));
  ASSIGN_OR_RETURN(policy::AgentPolicy p, CheckPolicy(m, w, where));
  FetchedPolicy out;
  out.version = m.version();
  out.create_time_unix_ms = m.create_time_unix_ms();
  out.weights = m.weights();
  out.weights_sha256 = sha;
  out.policy = std::move(p);
  out.rollback = m.rollback();
  out.rollback_to_version = m.rollback_to_version();
  out.signing_key_id = m.signing_key_id();
  out.signature_verified = verified;
  out.received = std::make_shared<const rpl::v1::PolicyVersion>(m);
  return out;
}

absl::StatusOr<std::unique_ptr<PolicyClient>> PolicyClient::Create(
    const PolicyClientOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  // Reconnect promptly to a server that comes back (gRPC's default backoff grows to 120 s).
  // GRPC_ARG_MIN_RECONNECT_BACKOFF_MS is not a backoff but the least time one connection attempt
  // (TCP, TLS handshake, the server's HTTP/2 SETTINGS) may take: at 100 ms a loaded machine or
  // a slow handshake failed attempts that would have succeeded. It keeps gRPC's 20 s.
  grpc::ChannelArguments args;
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, 100);
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, 2000);
  absl::StatusOr<std::shared_ptr<grpc::Channel>> channel =
      MakeChannel(options.server_address, options.tls, args);
  if (!channel.ok()) return channel.status();
  return std::make_unique<PolicyClient>(*std::move(channel), options);
}

PolicyClient::PolicyClient(std::shared_ptr<grpc::Channel> channel, PolicyClientOptions options)
    : options_(std::move(options)),
      channel_(std::move(channel)),
      stub_(rpl::v1::PolicyService::NewStub(channel_)) {}

std::unique_ptr<grpc::ClientContext> PolicyClient::NewContext(bool with_deadline) const {
  auto ctx = std::make_unique<grpc::ClientContext>();
  if (with_deadline) {
    ctx->set_deadline(std::chrono::system_clock::now() +
                      absl::ToChronoMilliseconds(options_.rpc_timeout));
  }
  return ctx;
}

absl::StatusOr<FetchedPolicy> PolicyClient::FetchLatest() {
  rpl::v1::GetLatestPolicyRequest req;
  req.set_vehicle_id(options_.vehicle_id);
  rpl::v1::PolicyVersion resp;
  auto ctx = NewContext(true);
  if (absl::Status s = FromGrpc(stub_->GetLatestPolicy(ctx.get(), req, &resp), "GetLatestPolicy");
      !s.ok()) {
    return s;
  }
  return VerifyPolicyVersion(resp, options_.trust.get());
}

absl::StatusOr<FetchedPolicy> PolicyClient::Fetch(uint64_t version) {
  rpl::v1::GetPolicyRequest req;
  req.set_version(version);
  req.set_vehicle_id(options_.vehicle_id);
  rpl::v1::PolicyVersion resp;
  auto ctx = NewContext(true);
  if (absl::Status s = FromGrpc(stub_->GetPolicy(ctx.get(), req, &resp), "GetPolicy"); !s.ok()) {
    return s;
  }
  return VerifyPolicyVersion(resp, options_.trust.get());
}

absl::StatusOr<uint64_t> PolicyClient::CheckForUpdate(uint64_t current_version) {
  rpl::v1::CheckForUpdateRequest req;
  req.set_vehicle_id(options_.vehicle_id);
  req.set_current_version(current_version);
  rpl::v1::CheckForUpdateResponse resp;
  auto ctx = NewContext(true);
  if (absl::Status s = FromGrpc(stub_->CheckForUpdate(ctx.get(), req, &resp), "CheckForUpdate");
      !s.ok()) {
    return s;
  }
  return resp.update_available() ? resp.latest_version() : 0;
}

absl::Status PolicyClient::Watch(
    uint64_t after_version, const std::function<bool(absl::StatusOr<FetchedPolicy>)>& on_policy) {
  auto ctx = NewContext(false);
  if (options_.watch_wait_for_ready) ctx->set_wait_for_ready(true);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (cancelled_) {
      cancelled_ = false;
      return absl::CancelledError("WatchPolicies: cancelled");
    }
    watch_context_ = ctx.get();
  }
  rpl::v1::WatchPoliciesRequest req;
  req.set_vehicle_id(options_.vehicle_id);
  req.set_after_version(after_version);
  auto reader = stub_->WatchPolicies(ctx.get(), req);
  rpl::v1::PolicyVersion msg;
  bool stopped = false;
  while (reader->Read(&msg)) {
    if (!on_policy(VerifyPolicyVersion(msg, options_.trust.get()))) {
      stopped = true;
      ctx->TryCancel();
      break;
    }
  }
  grpc::Status s = reader->Finish();
  bool cancelled;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    watch_context_ = nullptr;
    cancelled = cancelled_;
    cancelled_ = false;
  }
  if (stopped) return absl::OkStatus();
  if (cancelled) return absl::CancelledError("WatchPolicies: cancelled");
  return FromGrpc(s, "WatchPolicies");
}

void PolicyClient::Cancel() {
  std::lock_guard<std::mutex> lock(mutex_);
  cancelled_ = true;
  if (watch_context_ != nullptr) watch_context_->TryCancel();
}

}  // namespace rpl::actor
