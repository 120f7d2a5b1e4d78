// The gRPC PolicyService (proto/rpl/v1/policy.proto) over a PolicyStore, with gRPC health
// checking and server reflection, and PolicyServer: a server on one address that reports the
// port it bound and shuts down cleanly (open WatchPolicies streams end with UNAVAILABLE).
//
// This is the learner's only code that sees protobuf types.
#ifndef RPL_LEARNER_POLICY_SERVICE_H_
#define RPL_LEARNER_POLICY_SERVICE_H_

#include <atomic>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "common/tls.h"
#include "grpcpp/grpcpp.h"
#include "learner/policy_store.h"
#include "prometheus/registry.h"
#include "rpl/v1/policy.grpc.pb.h"

namespace rpl::learner {

// The fully qualified service name, as health checks and reflection list it.
inline constexpr char kPolicyServiceName[] = "rpl.v1.PolicyService";

// Fills `out` from `p`; with `with_weights` false the weight bytes are left out (the digest
// and size are still set).
void ToProto(const PublishedPolicy& p, bool with_weights, rpl::v1::PolicyVersion* out);

// The policy API's Prometheus metrics (see PolicyServerOptions::metrics_registry).
class PolicyApiMetrics;

// The service. Thread-safe (gRPC calls it from many threads). `store` must outlive it.
//
// WatchPolicies is served by gRPC's callback API: an open stream holds no thread. One
// dispatcher thread (started with the first stream) waits for new versions in the store and
// wakes every open stream, which then writes what it has not sent yet. The unary methods are
// synchronous.
class PolicyServiceImpl : public rpl::v1::PolicyService::WithCallbackMethod_WatchPolicies<
                              rpl::v1::PolicyService::Service> {
 public:
  // `watch_poll_period`: how often a WatchPolicies stream re-checks for cancellation and
  // shutdown while no new version arrives. `metrics_registry`: where the API's metrics are
  // registered (see PolicyServerOptions); null: none. It must outlive the service. `fleet`:
  // non-empty: every call is authorised against the peer's certificate identity (see
  // PolicyServerOptions::fleet); empty: no checks (a plaintext server).
  explicit PolicyServiceImpl(PolicyStore* store,
                             absl::Duration watch_poll_period = absl::Milliseconds(100),
                             prometheus::Registry* metrics_registry = nullptr,
                             std::string fleet = "");
  ~PolicyServiceImpl() override;

  grpc::Status GetLatestPolicy(grpc::ServerContext* context,
                               const rpl::v1::GetLatestPolicyRequest* request,
                               rpl::v1::PolicyVersion* response) override;
  grpc::Status GetPolicy(grpc::ServerContext* context, const rpl::v1::GetPolicyRequest* request,
                         rpl::v1::PolicyVersion* response) override;
  grpc::Status CheckForUpdate(grpc::ServerContext* context,
                              const rpl::v1::CheckForUpdateRequest* request,
                              rpl::v1::CheckForUpdateResponse* response) override;
  grpc::ServerWriteReactor<rpl::v1::PolicyVersion>* WatchPolicies(
      grpc::CallbackServerContext* context, const rpl::v1::WatchPoliciesRequest* request) override;
  grpc::Status ListVersions(grpc::ServerContext* context,
                            const rpl::v1::ListVersionsRequest* request,
                            rpl::v1::ListVersionsResponse* response) override;

  // Makes open and future WatchPolicies calls end (UNAVAILABLE) within about a poll period.
  void BeginShutdown();

  class WatchReactor;

 private:
  friend class WatchReactor;
  // OK when fleet_ is empty or the peer's identity may make this call: PERMISSION_DENIED
  // saying why otherwise. `vehicle_id`: the request's, null for calls without one.
  grpc::Status Authorize(const grpc::ServerContextBase& context,
                         const std::string* vehicle_id) const;
  grpc::Status DoGetLatestPolicy(const rpl::v1::GetLatestPolicyRequest* request,
                                 rpl::v1::PolicyVersion* response);
  grpc::Status DoGetPolicy(const rpl::v1::GetPolicyRequest* request,
                           rpl::v1::PolicyVersion* response);
  grpc::Status DoCheckForUpdate(const rpl::v1::CheckForUpdateRequest* request,
                                rpl::v1::CheckForUpdateResponse* response);
  grpc::Status DoListVersions(const rpl::v1::ListVersionsRequest* request,
                              rpl::v1::ListVersionsResponse* response);
  // Registers an open stream with the dispatcher (starting it on first use); Unregister is
  // called from the stream's OnDone, before it is deleted.
  void Register(WatchReactor* r);
  void Unregister(WatchReactor* r);
  void Dispatch(uint64_t seen);
  // The message of version `p`, weights included, built once and shared by every stream.
  std::shared_ptr<const rpl::v1::PolicyVersion> MessageFor(
      const std::shared_ptr<const PublishedPolicy>& p);

  PolicyStore* const store_;
  const absl::Duration watch_poll_period_;
  const std::string fleet_;
  std::atomic<bool> shutting_down_{false};
  std::unique_ptr<PolicyApiMetrics> metrics_;  // null: no metrics
  std::atomic<bool> stop_dispatcher_{false};

  std::mutex watch_mu_;
  std::set<WatchReactor*> watchers_;  // guarded by watch_mu_
  // The last few versions' messages, oldest first; guarded by messages_mu_.
  std::mutex messages_mu_;
  std::vector<std::pair<uint64_t, std::shared_ptr<const rpl::v1::PolicyVersion>>> messages_;
  std::once_flag dispatcher_once_;
  std::thread dispatcher_;
};

struct PolicyServerOptions {
  // Where to listen, "host:port"; port 0 picks a free port (see PolicyServer::port()).
  // Default "127.0.0.1:0". Port reuse is off: binding a port in use fails.
  std::string listen_address = "127.0.0.1:0";
  // How often a WatchPolicies stream re-checks for cancellation and shutdown while no new
  // version arrives. Default 100 ms.
  absl::Duration watch_poll_period = absl::Milliseconds(100);
  // How long Shutdown() waits for calls in progress before cancelling them. Default 2 s.
  absl::Duration shutdown_grace = absl::Seconds(2);
  // Where the policy API's metrics are registered (e.g. MetricsServer::registry()); null (the
  // default): no metrics. It must outlive the server. Series, per RPC method ("GetLatestPolicy",
  // "GetPolicy", "CheckForUpdate", "WatchPolicies", "ListVersions"):
  //   rpl_policy_api_requests_total{method,code}       calls finished, by gRPC code ("OK", ...)
  //   rpl_policy_api_response_bytes_total{method}      serialised response bytes sent
  //   rpl_policy_api_request_duration_seconds{method}  histogram of call durations (a
  //                                                    WatchPolicies call: the stream's life)
  //   rpl_policy_api_watchers                          WatchPolicies streams open now
  // Calls refused by the fleet scoping below count with code "PERMISSION_DENIED".
  prometheus::Registry* metrics_registry = nullptr;
  // Transport security (common/tls.h): with tls.enabled() the server presents tls.cert and
  // requires a client certificate signed by tls.ca; otherwise plaintext.
  TlsConfig tls = {};
  // The fleet this learner serves; required with TLS, ignored without. Every call's peer must
  // carry the identity spiffe://rpl/<fleet>/<role>/<id> of this fleet, else PERMISSION_DENIED.
  // Role "actor" (a vehicle group) may only name vehicles it owns: a request's vehicle_id must
  // be <id> or start with "<id>-" (rpl-actor names its vehicles <actor_id>-v<i> and sends its
  // actor id); roles "learner" and "operator" are fleet-wide; any other role is refused.
  std::string fleet = "";
};

// A running policy server. Not copyable; Shutdown() (or the destructor) stops it.
class PolicyServer {
 public:
  // Starts serving `store` (which must outlive the server). Unavailable naming the address
  // when it cannot be bound.
  static absl::StatusOr<std::unique_ptr<PolicyServer>> Start(PolicyStore* store,
                                                             const PolicyServerOptions& options);
  ~PolicyServer();
  PolicyServer(const PolicyServer&) = delete;
  PolicyServer& operator=(const PolicyServer&) = delete;

  // The bound port, and "host:port" with it (the host of listen_address).
  int port() const { return port_; }
  const std::string& address() const { return address_; }

  // Marks the health status NOT_SERVING, ends Watch streams, then stops the server (waiting
  // up to shutdown_grace for calls in progress). Idempotent; thread-safe.
  void Shutdown();
  // Blocks until the server has shut down.
  void Wait();

 private:
  PolicyServer() = default;

  PolicyStore* store_ = nullptr;
  PolicyServerOptions options_;
  std::unique_ptr<PolicyServiceImpl> service_;
  std::unique_ptr<grpc::Server> server_;
  int port_ = 0;
  std::string address_;
  std::once_flag shutdown_once_;
};

}  // namespace rpl::learner

#endif  // RPL_LEARNER_POLICY_SERVICE_H_
