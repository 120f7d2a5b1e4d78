// The gRPC ReplayService (proto/rpl/v1/replay.proto) over a replay::Table, with gRPC health
// checking and server reflection, and ReplayServer: a server on one address that reports the
// port it bound and shuts down cleanly (open Sample streams end with UNAVAILABLE).
//
// This is the replay service's only code, with replay_client.h, that sees protobuf types.
#ifndef RPL_REPLAY_REPLAY_SERVICE_H_
#define RPL_REPLAY_REPLAY_SERVICE_H_

#include <array>
#include <atomic>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "common/tls.h"
#include "grpcpp/grpcpp.h"
#include "replay/dds_ingest.h"
#include "replay/table.h"
#include "rpl/v1/replay.grpc.pb.h"

namespace rpl::replay {

// The fully qualified service name, as health checks and reflection list it.
inline constexpr char kReplayServiceName[] = "rpl.v1.ReplayService";

// Most floats one SampleBatch may carry (64 MiB of sequence data): a larger request is
// INVALID_ARGUMENT, not a batch the server runs out of memory building.
inline constexpr uint64_t kMaxSampleBatchFloats = uint64_t{16} << 20;

// Fills `out` from the table's info and options and, when `ingest` is not null, its counters.
void ToProto(const Table& table, const ExperienceIngest* ingest, rpl::v1::ReplayInfo* out);

// The service. Thread-safe. `table` (and `ingest`, which may be null) must outlive it.
class ReplayServiceImpl : public rpl::v1::ReplayService::Service {
 public:
  // `poll_period`: how long one wait for the rate limiter lasts before a Sample stream
  // re-checks for cancellation and shutdown.
  ReplayServiceImpl(Table* table, const ExperienceIngest* ingest,
                    absl::Duration poll_period = absl::Milliseconds(100))
      : table_(table), ingest_(ingest), poll_period_(poll_period) {}

  grpc::Status Sample(grpc::ServerContext* context, const rpl::v1::SampleRequest* request,
                      grpc::ServerWriter<rpl::v1::SampleBatch>* writer) override;
  grpc::Status GetInfo(grpc::ServerContext* context, const rpl::v1::GetInfoRequest* request,
                       rpl::v1::ReplayInfo* response) override;

  // Makes open and future Sample calls end (UNAVAILABLE) within about a poll period.
  void BeginShutdown() { shutting_down_.store(true); }

  // Calls finished since the service started, by method and gRPC status code: malformed
  // requests show up as INVALID_ARGUMENT. Only non-zero counts.
  struct RequestCount {
    std::string method;  // "Sample" or "GetInfo"
    std::string code;    // "OK", "INVALID_ARGUMENT", ...
    int64_t calls = 0;
  };
  std::vector<RequestCount> request_counts() const;

 private:
  static constexpr int kNumCodes = 17;  // grpc::StatusCode 0..16
  grpc::Status DoSample(grpc::ServerContext* context, const rpl::v1::SampleRequest* request,
                        grpc::ServerWriter<rpl::v1::SampleBatch>* writer);
  void Count(int method, const grpc::Status& status);
  std::array<std::array<std::atomic<int64_t>, kNumCodes>, 2> calls_{};

  Table* const table_;
  const ExperienceIngest* const ingest_;
  const absl::Duration poll_period_;
  std::atomic<bool> shutting_down_{false};
};

struct ReplayServerOptions {
  // Where to listen, "host:port"; port 0 picks a free port (see ReplayServer::port()).
  // Default "127.0.0.1:0". Port reuse is off: binding a port in use fails.
  std::string listen_address = "127.0.0.1:0";
  // How often a Sample stream blocked by the rate limiter re-checks for cancellation and
  // shutdown. Default 100 ms.
  absl::Duration poll_period = absl::Milliseconds(100);
  // How long Shutdown() waits for calls in progress before cancelling them. Default 2 s.
  absl::Duration shutdown_grace = absl::Seconds(2);
  // Transport security (common/tls.h): with tls.enabled() the server presents tls.cert and
  // requires a client certificate signed by tls.ca (the learner's); otherwise plaintext.
  TlsConfig tls = {};
};

// A running replay server. Not copyable; Shutdown() (or the destructor) stops it.
class ReplayServer {
 public:
  // Starts serving `table` (and `ingest`'s counters; may be null); both must outlive the
  // server. InvalidArgument for an address that is not host:port; Unavailable naming the
  // address when it cannot be bound.
  static absl::StatusOr<std::unique_ptr<ReplayServer>> Start(Table* table,
                                                             const ExperienceIngest* ingest,
                                                             const ReplayServerOptions& options);
  ~ReplayServer();
  ReplayServer(const ReplayServer&) = delete;
  ReplayServer& operator=(const ReplayServer&) = delete;

  int port() const { return port_; }
  // The service, e.g. for its request counts.
  const ReplayServiceImpl& service() const { return *service_; }
  // "host:port" with the bound port.
  const std::string& address() const { return address_; }

  // Marks the health status NOT_SERVING, ends Sample streams, then stops the server (waiting
  // up to shutdown_grace). Does not close the table. Idempotent; thread-safe.
  void Shutdown();
  void Wait();

 private:
  ReplayServer() = default;

  ReplayServerOptions options_;
  std::unique_ptr<ReplayServiceImpl> service_;
  std::unique_ptr<grpc::Server> server_;
  int port_ = 0;
  std::string address_;
  std::once_flag shutdown_once_;
};

}  // namespace rpl::replay

#endif  // RPL_REPLAY_REPLAY_SERVICE_H_
