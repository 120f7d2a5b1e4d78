#include "learner/policy_service.h"

#include <array>
#include <chrono>
#include <cstdio>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/metrics.h"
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
  out->set_signature(p.signature);
  out->set_signing_key_id(p.signing_key_id);
  out->set_rollback(p.rollback);
  out->set_rollback_to_version(p.rollback_to_version);
}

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

PolicyServiceImpl::PolicyServiceImpl(PolicyStore* store, absl::Duration watch_poll_period,
                                     prometheus::Registry* metrics_registry, std::string fleet)
    : store_(store), watch_poll_period_(watch_poll_period), fleet_(std::move(fleet)) {
  if (metrics_registry == nullptr) return;
  try {
    metrics_ = std::make_unique<PolicyApiMetrics>(*metrics_registry);
  } catch (const std::exception& e) {  // a name taken by another metric type
    std::fprintf(stderr, "policy service: no metrics: %s\n", e.what());
  }
}

grpc::Status PolicyServiceImpl::GetLatestPolicy(grpc::ServerContext* context,
                                                const rpl::v1::GetLatestPolicyRequest* request,
                                                rpl::v1::PolicyVersion* response) {
  const auto start = std::chrono::steady_clock::now();
  grpc::Status s = Authorize(*context, &request->vehicle_id());
  if (s.ok()) s = DoGetLatestPolicy(request, response);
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
  grpc::Status s = Authorize(*context, &request->vehicle_id());
  if (s.ok()) s = DoGetPolicy(request, response);
  if (metrics_) {
    metrics_->Record(PolicyApiMetrics::kGetPolicy, start, s, s.ok() ? response->ByteSizeLong() : 0);
  }
  return s;
}

grpc::Status PolicyServiceImpl::CheckForUpdate(grpc::ServerContext* context,
                                               const rpl::v1::CheckForUpdateRequest* request,
                                               rpl::v1::CheckForUpdateResponse* response) {
  const auto start = std::chrono::steady_clock::now();
  grpc::Status s = Authorize(*context, &request->vehicle_id());
  if (s.ok()) s = DoCheckForUpdate(request, response);
  if (metrics_) {
    metrics_->Record(PolicyApiMetrics::kCheckForUpdate, start, s,
                     s.ok() ? response->ByteSizeLong() : 0);
  }
  return s;
}

grpc::Status PolicyServiceImpl::ListVersions(grpc::ServerContext* context,
                                             const rpl::v1::ListVersionsRequest* request,
                                             rpl::v1::ListVersionsResponse* response) {
  const auto start = std::chrono::steady_clock::now();
  grpc::Status s = Authorize(*context, nullptr);
  if (s.ok()) s = DoListVersions(request, response);
  if (metrics_) {
    metrics_->Record(PolicyApiMetrics::kListVersions, start, s,
                     s.ok() ? response->ByteSizeLong() : 0);
  }
  return s;
}

grpc::Status PolicyServiceImpl::Authorize(const grpc::ServerContextBase& context,
                                          const std::string* vehicle_id) const {
  if (fleet_.empty()) return grpc::Status::OK;
  const auto denied = [](const std::string& why) {
    return grpc::Status(grpc::StatusCode::PERMISSION_DENIED, why);
  };
  std::shared_ptr<const grpc::AuthContext> auth = context.auth_context();
  if (auth == nullptr) return denied("the call has no authentication context");
  absl::StatusOr<PeerIdentity> peer = PeerIdentityOf(*auth);
  if (!peer.ok()) return denied(std::string(peer.status().message()));
  const std::string who = IdentityUri(*peer);
  if (peer->fleet != fleet_) {
    return denied(absl::StrCat("the client certificate (", who, ") is for fleet '", peer->fleet,
                               "'; this learner serves fleet '", fleet_, "'"));
  }
  if (peer->role == "learner" || peer->role == "operator") return grpc::Status::OK;
  if (peer->role != "actor") {
    return denied(absl::StrCat("the client certificate (", who, ") has role '", peer->role,
                               "'; the policy API serves roles actor, learner and operator"));
  }
  if (vehicle_id == nullptr) return grpc::Status::OK;
  if (*vehicle_id != peer->id && vehicle_id->rfind(peer->id + "-", 0) != 0) {
    return denied(absl::StrCat("vehicle_id '", *vehicle_id, "' is not covered by the client "
                               "certificate of actor '", peer->id, "' (", who, "): it covers '",
                               peer->id, "' and '", peer->id, "-*'"));
  }
  return grpc::Status::OK;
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


// One open WatchPolicies stream: sends the current version first (when newer than the
// request's after_version), then every newer version, oldest first, one write at a time.
// Poke() (from the dispatcher or after a write) writes the next version if there is one and no
// write is in flight, or finishes the stream at shutdown. gRPC calls (StartWrite, Finish) are
// made outside the reactor's lock, since a reaction may run inline. Reference-counted: OnDone
// drops gRPC's reference, the dispatcher holds one while it pokes; the last one deletes it.
class PolicyServiceImpl::WatchReactor : public grpc::ServerWriteReactor<rpl::v1::PolicyVersion> {
 public:
  WatchReactor(PolicyServiceImpl* service, uint64_t after_version)
      : service_(service), sent_(after_version), start_(std::chrono::steady_clock::now()) {
    if (service_->metrics_) service_->metrics_->watchers().Increment();
  }

  // Finish(status), remembering the status for the metrics.
  // At most once: a stream finished at its start (a bad request) can still see OnCancel, and
  // a second Finish aborts the process (gRPC asserts).
  void FinishWith(const grpc::Status& status) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      finished_ = true;
    }
    {
      std::lock_guard<std::mutex> lock(status_mu_);
      if (finish_called_) return;
      finish_called_ = true;
      final_status_ = status;
    }
    Finish(status);
  }

  // Called once, after construction: registration for new versions, then the first write.
  void Start() {
    Ref();
    service_->Register(this);
    bool write = false;
    {
      std::lock_guard<std::mutex> lock(mu_);
      started_ = true;
      // A cancellation may already have finished the stream (OnCancel can run before Start):
      // then nothing more may be written or finished.
      if (finished_) {
      } else if (auto latest = service_->store_->Latest();
                 latest != nullptr && latest->version > sent_) {
        PrepareWriteLocked(latest);
        write = true;
      }
    }
    if (write) {
      StartWrite(message_.get());
    } else {
      Poke();
    }
    Unref();
  }

  void Poke() {
    bool write = false;
    grpc::Status finish;
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (!started_ || finished_) return;
      if (service_->shutting_down_.load()) {
        if (writing_) {
          if (!pending_finish_) pending_finish_ = std::make_unique<grpc::Status>(kShuttingDown);
          return;
        }
        finished_ = true;
        finish = kShuttingDown;
      } else {
        if (writing_) return;
        auto newer = service_->store_->WaitForNewer(sent_, absl::InfinitePast());
        if (newer.empty()) return;
        PrepareWriteLocked(newer.front());
        write = true;
      }
    }
    if (write) {
      StartWrite(message_.get());
    } else {
      FinishWith(finish);
    }
  }

  void OnWriteDone(bool ok) override {
    grpc::Status finish;
    bool finish_now = false;
    {
      std::lock_guard<std::mutex> lock(mu_);
      writing_ = false;
      message_.reset();
      if (finished_) return;  // finished already (OnCancel before this write was started)
      if (!ok || pending_finish_) {
        finished_ = true;
        finish_now = true;
        finish = pending_finish_ ? *pending_finish_
                                 : grpc::Status(grpc::StatusCode::CANCELLED, "client left");
      }
    }
    if (finish_now) {
      FinishWith(finish);
    } else {
      Poke();
    }
  }

  void OnCancel() override {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (finished_) return;
      const grpc::Status cancelled(grpc::StatusCode::CANCELLED, "cancelled");
      if (writing_) {  // the write fails; OnWriteDone finishes
        if (!pending_finish_) pending_finish_ = std::make_unique<grpc::Status>(cancelled);
        return;
      }
      finished_ = true;
    }
    FinishWith(grpc::Status(grpc::StatusCode::CANCELLED, "cancelled"));
  }

  void OnDone() override {
    if (service_->metrics_) {
      service_->metrics_->watchers().Decrement();
      std::lock_guard<std::mutex> lock(status_mu_);
      service_->metrics_->Record(PolicyApiMetrics::kWatchPolicies, start_, final_status_,
                                 bytes_sent_);
    }
    service_->Unregister(this);
    Unref();
  }

  void Ref() { refs_.fetch_add(1); }
  void Unref() {
    if (refs_.fetch_sub(1) == 1) delete this;
  }

 private:
  void PrepareWriteLocked(const std::shared_ptr<const PublishedPolicy>& p) {
    message_ = service_->MessageFor(p);
    bytes_sent_ += message_->ByteSizeLong();
    sent_ = p->version;
    writing_ = true;
  }

  PolicyServiceImpl* const service_;
  std::atomic<int> refs_{1};
  std::mutex mu_;
  uint64_t sent_;                                 // guarded by mu_
  bool started_ = false;                          // guarded by mu_
  bool writing_ = false;                          // guarded by mu_
  bool finished_ = false;                         // guarded by mu_
  bool finish_called_ = false;                    // guarded by status_mu_
  std::unique_ptr<grpc::Status> pending_finish_;  // guarded by mu_
  // The write in flight (shared by every stream: protobuf messages may be serialised from
  // several threads at once); written under mu_ while !writing_.
  std::shared_ptr<const rpl::v1::PolicyVersion> message_;
  const std::chrono::steady_clock::time_point start_;
  uint64_t bytes_sent_ = 0;  // guarded by mu_ (read in OnDone, after the last write)
  std::mutex status_mu_;
  grpc::Status final_status_;  // guarded by status_mu_
};

grpc::ServerWriteReactor<rpl::v1::PolicyVersion>* PolicyServiceImpl::WatchPolicies(
    grpc::CallbackServerContext* context, const rpl::v1::WatchPoliciesRequest* request) {
  auto* reactor = new WatchReactor(this, request->after_version());
  if (grpc::Status s = Authorize(*context, &request->vehicle_id()); !s.ok()) {
    reactor->FinishWith(s);
    return reactor;
  }
  if (grpc::Status s = NeedVehicleId(request->vehicle_id()); !s.ok()) {
    reactor->FinishWith(s);  // OnDone unregisters (a no-op) and deletes it
    return reactor;
  }
  if (shutting_down_.load()) {
    reactor->FinishWith(kShuttingDown);
    return reactor;
  }
  reactor->Start();
  return reactor;
}

std::shared_ptr<const rpl::v1::PolicyVersion> PolicyServiceImpl::MessageFor(
    const std::shared_ptr<const PublishedPolicy>& p) {
  std::lock_guard<std::mutex> lock(messages_mu_);
  for (const auto& [version, m] : messages_) {
    if (version == p->version) return m;
  }
  auto m = std::make_shared<rpl::v1::PolicyVersion>();
  ToProto(*p, true, m.get());
  messages_.emplace_back(p->version, m);
  if (messages_.size() > 4) messages_.erase(messages_.begin());  // a stream holds its own
  return m;
}

void PolicyServiceImpl::Register(WatchReactor* r) {
  // The dispatcher starts from the newest version at registration, read here and not on its
  // own thread: a thread that starts late would take versions published meanwhile as seen and
  // never wake the stream for them (the stream sends the newest at its start, then relies on
  // the dispatcher for anything published after).
  std::call_once(dispatcher_once_, [this] {
    const uint64_t seen = store_->latest_version();
    dispatcher_ = std::thread([this, seen] { Dispatch(seen); });
  });
  std::lock_guard<std::mutex> lock(watch_mu_);
  watchers_.insert(r);
}

void PolicyServiceImpl::Unregister(WatchReactor* r) {
  std::lock_guard<std::mutex> lock(watch_mu_);
  watchers_.erase(r);
}

void PolicyServiceImpl::Dispatch(uint64_t seen) {
  while (!stop_dispatcher_.load()) {
    auto newer = store_->WaitForNewer(seen, absl::Now() + watch_poll_period_);
    const bool shutting_down = shutting_down_.load();
    if (!newer.empty()) seen = newer.back()->version;
    if (!newer.empty() || shutting_down) {
      // Wake every stream: a new version, or shutdown.
      std::vector<WatchReactor*> open;
      {
        std::lock_guard<std::mutex> lock(watch_mu_);
        for (WatchReactor* r : watchers_) {
          r->Ref();
          open.push_back(r);
        }
      }
      for (WatchReactor* r : open) {
        r->Poke();
        r->Unref();
      }
    }
    if (shutting_down) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    } else if (newer.empty() && store_->closed()) {
      std::this_thread::sleep_for(absl::ToChronoMilliseconds(watch_poll_period_));
    }
  }
}

PolicyServiceImpl::~PolicyServiceImpl() {
  stop_dispatcher_.store(true);
  if (dispatcher_.joinable()) {
    store_->Interrupt();
    dispatcher_.join();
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
  if (options.tls.enabled() && options.fleet.empty()) {
    return absl::InvalidArgumentError(
        "fleet is required with TLS (the fleet whose certificates the policy API serves)");
  }
  absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> creds =
      MakeServerCredentials(options.tls);
  if (!creds.ok()) {
    return absl::Status(creds.status().code(),
                        absl::StrCat("policy server: ", creds.status().message()));
  }
  s->service_ = std::make_unique<PolicyServiceImpl>(
      store, options.watch_poll_period, options.metrics_registry,
      options.tls.enabled() ? options.fleet : std::string());

  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  // Without this gRPC lets a second server bind a port in use and splits traffic between them.
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  builder.AddListeningPort(options.listen_address, *creds, &s->port_);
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
