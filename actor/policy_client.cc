#include "actor/policy_client.h"

#include <chrono>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/sha256.h"
#include "policy/weights.h"

namespace rpl::actor {
namespace {

std::string Join(const std::vector<int64_t>& v) {
  return absl::StrCat("[", absl::StrJoin(v, ", "), "]");
}

}  // namespace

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

absl::StatusOr<FetchedPolicy> VerifyPolicyVersion(const rpl::v1::PolicyVersion& m) {
  const std::string where = absl::StrCat("policy version ", m.version());
  if (m.version() == 0) return absl::FailedPreconditionError("policy version 0 is not valid");
  if (m.weights().empty()) return absl::DataLossError(absl::StrCat(where, ": no weight bytes"));
  if (m.weights_size_bytes() != 0 && m.weights_size_bytes() != m.weights().size()) {
    return absl::DataLossError(absl::StrCat(where, ": weights_size_bytes says ",
                                            m.weights_size_bytes(), ", received ",
                                            m.weights().size(), " bytes"));
  }
  const std::string sha = Sha256Hex(m.weights());
  if (sha != m.weights_sha256()) {
    return absl::DataLossError(absl::StrCat(where, ": sha256 mismatch: advertised '",
                                            m.weights_sha256(), "', computed '", sha, "'"));
  }
  absl::StatusOr<policy::WeightSet> w = policy::ParseWeights(m.weights(), where);
  if (!w.ok()) return w.status();
  if (w->version != m.version()) {
    return absl::FailedPreconditionError(
        absl::StrCat(where, ": the weights hold version ", w->version));
  }
  absl::StatusOr<policy::AgentPolicy> p = policy::PolicyFromWeights(*w);
  if (!p.ok())
    return absl::FailedPreconditionError(absl::StrCat(where, ": ", p.status().message()));
  const rpl::v1::AgentKind kind =
      p->kind == policy::AgentKind::kRl ? rpl::v1::AGENT_KIND_RL : rpl::v1::AGENT_KIND_RPL;
  if (kind != m.agent_kind()) {
    return absl::FailedPreconditionError(
        absl::StrCat(where, ": agent_kind says ", rpl::v1::AgentKind_Name(m.agent_kind()),
                     ", the weights hold ", policy::AgentKindName(p->kind), " policy"));
  }
  const std::vector<int64_t> advertised(m.layer_sizes().begin(), m.layer_sizes().end());
  if (advertised != p->actor.layer_sizes()) {
    return absl::FailedPreconditionError(
        absl::StrCat(where, ": network shape mismatch: layer_sizes says ", Join(advertised),
                     ", the actor is ", Join(p->actor.layer_sizes())));
  }
  if (m.residual_active() != p->residual_active) {
    return absl::FailedPreconditionError(
        absl::StrCat(where, ": residual_active says ", m.residual_active(),
                     ", the weights' metadata says ", p->residual_active));
  }
  for (int l = 0; l < p->actor.num_layers(); ++l) {
    if (!p->actor.weights(l).allFinite() || !p->actor.biases(l).allFinite()) {
      return absl::DataLossError(absl::StrCat(where, ": layer ", l, " has a non-finite parameter"));
    }
  }
  FetchedPolicy out;
  out.version = m.version();
  out.create_time_unix_ms = m.create_time_unix_ms();
  out.weights = m.weights();
  out.weights_sha256 = sha;
  out.policy = *std::move(p);
  return out;
}

absl::StatusOr<std::unique_ptr<PolicyClient>> PolicyClient::Create(
    const PolicyClientOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  absl::StatusOr<std::shared_ptr<grpc::Channel>> channel =
      MakeChannel(options.server_address, options.tls);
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
  return VerifyPolicyVersion(resp);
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
  return VerifyPolicyVersion(resp);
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
    if (!on_policy(VerifyPolicyVersion(msg))) {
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
