#include "learner/policy_service.h"

#include <array>
#include <chrono>
#include <cstdio>

#include "absl/strings/str_cat.h"
#include "common/metrics.h"
#include "grpcpp/ext/proto_server_reflection_plugin.h"
#include "grpcpp/health_check_service_interface.h"

namespace rpl::learner {

// The series of one registry; thread-safe (prometheus-cpp metrics are).
class PolicyApiMetrics {
 public:
  enum Method { kGetLatestPolicy, kGetPolicy, kCheckForUpdate, kWatchPolicies, kListVersions };
  static constexpr int kNumMethods = 5;

  explicit PolicyApiMetrics(prometheus::Registry& registry)
      : requests_(CounterFamily(registry, "rpl_policy_api_requests_total",
                                "Policy API calls finished, by method and gRPC status code")),
        watchers_(GaugeFamily(registry, "rpl_policy_api_watchers",
                              "WatchPolicies streams open now")
                      .Add({})) {
    auto& bytes = CounterFamily(registry, "rpl_policy_api_response_bytes_total",
                                "Serialised policy API response bytes sent, by method");
    auto& duration = HistogramFamily(registry, "rpl_policy_api_request_duration_seconds",
                                     "Policy API call durations (WatchPolicies: the stream's)");
    for (int m = 0; m < kNumMethods; ++m) {
      bytes_[m] = &bytes.Add({{"method", kNames[m]}});
      duration_[m] = &duration.Add({{"method", kNames[m]}}, LatencyBucketsS());
    }
  }

  void Record(Method m, std::chrono::steady_clock::time_point start, const grpc::Status& status,
              uint64_t response_bytes) {
    duration_[m]->Observe(
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
    requests_.Add({{"method", kNames[m]}, {"code", CodeName(status.error_code())}}).Increment();
    if (response_bytes > 0) bytes_[m]->Increment(static_cast<double>(response_bytes));
  }
  prometheus::Gauge& watchers() { return watchers_; }

 private:
  static constexpr const char* kNames[kNumMethods] = {"GetLatestPolicy", "GetPolicy",
                                                      "CheckForUpdate", "WatchPolicies",
                                                      "ListVersions"};
  static std::string CodeName(grpc::StatusCode c) {
    // grpc::StatusCode 0..16, in order.
    static constexpr std::array<const char*, 17> kCodes = {
        "OK", "CANCELLED", "UNKNOWN", "INVALID_ARGUMENT", "DEADLINE_EXCEEDED", "NOT_FOUND",
        "ALREADY_EXISTS", "PERMISSION_DENIED", "RESOURCE_EXHAUSTED", "FAILED_PRECONDITION",
        "ABORTED", "OUT_OF_RANGE", "UNIMPLEMENTED", "INTERNAL", "UNAVAILABLE", "DATA_LOSS",
        "UNAUTHENTICATED"};
    const int i = static_cast<int>(c);
    return i >= 0 && i < static_cast<int>(kCodes.size()) ? kCodes[i] : absl::StrCat(i);
  }

  prometheus::Family<prometheus::Counter>& requests_;
  prometheus::Gauge& watchers_;
  std::array<prometheus::Counter*, kNumMethods> bytes_{};
  std::array<prometheus::Histogram*, kNumMethods> duration_{};
};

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

PolicyServiceImpl::PolicyServiceImpl(PolicyStore* store, absl::Duration watch_poll_period,
                                     prometheus::Registry* metrics_registry)
    : store_(store), watch_poll_period_(watch_poll_period) {
  if (metrics_registry == nullptr) return;
  try {
    metrics_ = std::make_unique<PolicyApiMetrics>(*metrics_registry);
  } catch (const std::exception& e) {  // a name taken by another metric type
    std::fprintf(stderr, "policy service: no metrics: %s\n", e.what());
  }
}

PolicyServiceImpl::~PolicyServiceImpl() = default;

grpc::Status PolicyServiceImpl::GetLatestPolicy(grpc::ServerContext* context,
                                                const rpl::v1::GetLatestPolicyRequest* request,
                                                rpl::v1::PolicyVersion* response) {
  const auto start = std::chrono::steady_clock::now();
  grpc::Status s = DoGetLatestPolicy(request, response);
  if (metrics_) {
    metrics_->Record(PolicyApiMetrics::kGetLatestPolicy, start, s,
                     s.ok() ? response->ByteSizeLong() : 0);
  }
  return s;
}

grpc::Status PolicyServiceImpl::GetPolicy(grpc::ServerContext* context,
                                          const rpl::v1::GetPolicyRequest* request,
                                          rpl::v1::PolicyVersion* response) {
  const auto start = std::chrono::steady_clock::now();
  grpc::Status s = DoGetPolicy(request, response);
  if (metrics_) {
    metrics_->Record(PolicyApiMetrics::kGetPolicy, start, s, s.ok() ? response->ByteSizeLong() : 0);
  }
  return s;
}

grpc::Status PolicyServiceImpl::CheckForUpdate(grpc::ServerContext* context,
                                               const rpl::v1::CheckForUpdateRequest* request,
                                               rpl::v1::CheckForUpdateResponse* response) {
  const auto start = std::chrono::steady_clock::now();
  grpc::Status s = DoCheckForUpdate(request, response);
  if (metrics_) {
    metrics_->Record(PolicyApiMetrics::kCheckForUpdate, start, s,
                     s.ok() ? response->ByteSizeLong() : 0);
  }
  return s;
}

grpc::Status PolicyServiceImpl::WatchPolicies(grpc::ServerContext* context,
                                              const rpl::v1::WatchPoliciesRequest* request,
                                              grpc::ServerWriter<rpl::v1::PolicyVersion>* writer) {
  const auto start = std::chrono::steady_clock::now();
  uint64_t bytes = 0;
  if (metrics_) metrics_->watchers().Increment();
  grpc::Status s = DoWatchPolicies(context, request, writer, &bytes);
  if (metrics_) {
    metrics_->watchers().Decrement();
    metrics_->Record(PolicyApiMetrics::kWatchPolicies, start, s, bytes);
  }
  return s;
}

grpc::Status PolicyServiceImpl::ListVersions(grpc::ServerContext* context,
                                             const rpl::v1::ListVersionsRequest* request,
                                             rpl::v1::ListVersionsResponse* response) {
  const auto start = std::chrono::steady_clock::now();
  grpc::Status s = DoListVersions(request, response);
  if (metrics_) {
    metrics_->Record(PolicyApiMetrics::kListVersions, start, s,
                     s.ok() ? response->ByteSizeLong() : 0);
  }
  return s;
}

grpc::Status PolicyServiceImpl::DoGetLatestPolicy(const rpl::v1::GetLatestPolicyRequest* request,
                                                  rpl::v1::PolicyVersion* response) {
  if (grpc::Status s = NeedVehicleId(request->vehicle_id()); !s.ok()) return s;
  auto latest = store_->Latest();
  if (latest == nullptr) return kNothingPublished;
  ToProto(*latest, true, response);
  return grpc::Status::OK;
}

grpc::Status PolicyServiceImpl::DoGetPolicy(const rpl::v1::GetPolicyRequest* request,
                                            rpl::v1::PolicyVersion* response) {
  if (request->version() == 0) {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "version is 0 (versions start at 1)");
  }
  auto p = store_->Get(request->version());
  if (!p.ok()) return ToGrpc(p.status());
  ToProto(**p, true, response);
  return grpc::Status::OK;
}

grpc::Status PolicyServiceImpl::DoCheckForUpdate(const rpl::v1::CheckForUpdateRequest* request,
                                                 rpl::v1::CheckForUpdateResponse* response) {
  if (grpc::Status s = NeedVehicleId(request->vehicle_id()); !s.ok()) return s;
  const uint64_t latest = store_->latest_version();
  response->set_latest_version(latest);
  response->set_update_available(latest > request->current_version());
  return grpc::Status::OK;
}

grpc::Status PolicyServiceImpl::DoWatchPolicies(grpc::ServerContext* context,
                                                const rpl::v1::WatchPoliciesRequest* request,
                                                grpc::ServerWriter<rpl::v1::PolicyVersion>* writer,
                                                uint64_t* bytes_sent) {
  if (grpc::Status s = NeedVehicleId(request->vehicle_id()); !s.ok()) return s;
  uint64_t sent = request->after_version();
  rpl::v1::PolicyVersion msg;
  // The current version first, then each new one.
  if (auto latest = store_->Latest(); latest != nullptr && latest->version > sent) {
    ToProto(*latest, true, &msg);
    if (!writer->Write(msg)) return grpc::Status(grpc::StatusCode::CANCELLED, "client left");
    *bytes_sent += msg.ByteSizeLong();
    sent = latest->version;
  }
  while (true) {
    if (shutting_down_.load()) return kShuttingDown;
    if (context->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "cancelled");
    for (const auto& p : store_->WaitForNewer(sent, absl::Now() + watch_poll_period_)) {
      if (shutting_down_.load()) return kShuttingDown;
      ToProto(*p, true, &msg);
      if (!writer->Write(msg)) return grpc::Status(grpc::StatusCode::CANCELLED, "client left");
      *bytes_sent += msg.ByteSizeLong();
      sent = p->version;
    }
  }
}

grpc::Status PolicyServiceImpl::DoListVersions(const rpl::v1::ListVersionsRequest* request,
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
  s->service_ = std::make_unique<PolicyServiceImpl>(store, options.watch_poll_period,
                                                    options.metrics_registry);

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
