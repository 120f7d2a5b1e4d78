#include "learner/policy_service.h"

#include "absl/strings/str_cat.h"
#include "grpcpp/ext/proto_server_reflection_plugin.h"
#include "grpcpp/health_check_service_interface.h"

namespace rpl::learner {
namespace {

rpl::v1::AgentKind ToProtoKind(policy::AgentKind k) {
  return k == policy::AgentKind::kRl ? rpl::v1::AGENT_KIND_RL : rpl::v1::AGENT_KIND_RPL;
}

grpc::Status ToGrpc(const absl::Status& s) {
  return grpc::Status(static_cast<grpc::StatusCode>(s.code()), std::string(s.message()));
}

grpc::Status NeedVehicleId(const std::string& vehicle_id) {
  if (vehicle_id.empty()) {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "vehicle_id is empty");
  }
  return grpc::Status::OK;
}

const grpc::Status kNothingPublished(grpc::StatusCode::NOT_FOUND,
                                     "no policy version has been published yet");
const grpc::Status kShuttingDown(grpc::StatusCode::UNAVAILABLE,
                                 "the policy server is shutting down");

}  // namespace

void ToProto(const PublishedPolicy& p, bool with_weights, rpl::v1::PolicyVersion* out) {
  out->Clear();
  out->set_version(p.version);
  out->set_create_time_unix_ms(p.create_time_unix_ms);
  out->set_agent_kind(ToProtoKind(p.kind));
  for (int64_t n : p.layer_sizes) out->add_layer_sizes(n);
  out->set_weights_sha256(p.weights_sha256);
  if (with_weights) out->set_weights(p.weights);
  out->set_residual_active(p.residual_active);
  out->set_weights_size_bytes(p.weights.size());
}

grpc::Status PolicyServiceImpl::GetLatestPolicy(grpc::ServerContext* context,
                                                const rpl::v1::GetLatestPolicyRequest* request,
                                                rpl::v1::PolicyVersion* response) {
  if (grpc::Status s = NeedVehicleId(request->vehicle_id()); !s.ok()) return s;
  auto latest = store_->Latest();
  if (latest == nullptr) return kNothingPublished;
  ToProto(*latest, true, response);
  return grpc::Status::OK;
}

grpc::Status PolicyServiceImpl::GetPolicy(grpc::ServerContext* context,
                                          const rpl::v1::GetPolicyRequest* request,
                                          rpl::v1::PolicyVersion* response) {
  if (request->version() == 0) {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "version is 0 (versions start at 1)");
  }
  auto p = store_->Get(request->version());
  if (!p.ok()) return ToGrpc(p.status());
  ToProto(**p, true, response);
  return grpc::Status::OK;
}

grpc::Status PolicyServiceImpl::CheckForUpdate(grpc::ServerContext* context,
                                               const rpl::v1::CheckForUpdateRequest* request,
                                               rpl::v1::CheckForUpdateResponse* response) {
  if (grpc::Status s = NeedVehicleId(request->vehicle_id()); !s.ok()) return s;
  const uint64_t latest = store_->latest_version();
  response->set_latest_version(latest);
  response->set_update_available(latest > request->current_version());
  return grpc::Status::OK;
}

grpc::Status PolicyServiceImpl::WatchPolicies(grpc::ServerContext* context,
                                              const rpl::v1::WatchPoliciesRequest* request,
                                              grpc::ServerWriter<rpl::v1::PolicyVersion>* writer) {
  if (grpc::Status s = NeedVehicleId(request->vehicle_id()); !s.ok()) return s;
  uint64_t sent = request->after_version();
  rpl::v1::PolicyVersion msg;
  // The current version first, then each new one.
  if (auto latest = store_->Latest(); latest != nullptr && latest->version > sent) {
    ToProto(*latest, true, &msg);
    if (!writer->Write(msg)) return grpc::Status(grpc::StatusCode::CANCELLED, "client left");
    sent = latest->version;
  }
  while (true) {
    if (shutting_down_.load()) return kShuttingDown;
    if (context->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "cancelled");
    for (const auto& p : store_->WaitForNewer(sent, absl::Now() + watch_poll_period_)) {
      if (shutting_down_.load()) return kShuttingDown;
      ToProto(*p, true, &msg);
      if (!writer->Write(msg)) return grpc::Status(grpc::StatusCode::CANCELLED, "client left");
      sent = p->version;
    }
  }
}

grpc::Status PolicyServiceImpl::ListVersions(grpc::ServerContext* context,
                                             const rpl::v1::ListVersionsRequest* request,
                                             rpl::v1::ListVersionsResponse* response) {
  auto all = store_->List();
  size_t first = 0;
  if (request->max_versions() > 0 && all.size() > request->max_versions()) {
    first = all.size() - request->max_versions();
  }
  for (size_t i = first; i < all.size(); ++i) ToProto(*all[i], false, response->add_versions());
  return grpc::Status::OK;
}

void PolicyServiceImpl::BeginShutdown() { shutting_down_.store(true); }

absl::StatusOr<std::unique_ptr<PolicyServer>> PolicyServer::Start(
    PolicyStore* store, const PolicyServerOptions& options) {
  const size_t colon = options.listen_address.rfind(':');
  if (colon == std::string::npos) {
    return absl::InvalidArgumentError(
        absl::StrCat("listen_address '", options.listen_address, "' is not host:port"));
  }
  std::unique_ptr<PolicyServer> s(new PolicyServer());
  s->store_ = store;
  s->options_ = options;
  s->service_ = std::make_unique<PolicyServiceImpl>(store, options.watch_poll_period);

  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  // Without this gRPC lets a second server bind a port in use and splits traffic between them.
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  builder.AddListeningPort(options.listen_address, grpc::InsecureServerCredentials(), &s->port_);
  builder.RegisterService(s->service_.get());
  s->server_ = builder.BuildAndStart();
  if (s->server_ == nullptr || s->port_ == 0) {
    return absl::UnavailableError(
        absl::StrCat("policy server: cannot listen on ", options.listen_address));
  }
  s->address_ = absl::StrCat(options.listen_address.substr(0, colon), ":", s->port_);
  if (auto* health = s->server_->GetHealthCheckService()) {
    health->SetServingStatus(kPolicyServiceName, true);
    health->SetServingStatus("", true);
  }
  return s;
}

PolicyServer::~PolicyServer() { Shutdown(); }

void PolicyServer::Shutdown() {
  std::call_once(shutdown_once_, [this] {
    if (server_ == nullptr) return;
    if (auto* health = server_->GetHealthCheckService()) health->SetServingStatus(false);
    service_->BeginShutdown();
    store_->Interrupt();
    server_->Shutdown(std::chrono::system_clock::now() +
                      absl::ToChronoMilliseconds(options_.shutdown_grace));
  });
}

void PolicyServer::Wait() {
  if (server_ != nullptr) server_->Wait();
}

}  // namespace rpl::learner
