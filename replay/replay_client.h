// The learner's side of the ReplayService: a client that opens a Sample stream and hands out
// batches in the learner's SequenceBatch layout (learner/mpo_learner.h: a flat float vector,
// num_sequences and length), and reads the service's info. Keeps protobuf types out of its
// interface.
#ifndef RPL_REPLAY_REPLAY_CLIENT_H_
#define RPL_REPLAY_REPLAY_CLIENT_H_

#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "common/tls.h"
#include "grpcpp/grpcpp.h"
#include "rpl/v1/replay.grpc.pb.h"

namespace rpl::replay {

// One sampled batch: sequence i, step t, column c is data[(i * length + t) * width + c].
// The first three fields are those of learner::SequenceBatch.
struct ReplayBatch {
  int num_sequences = 0;
  int length = 0;
  std::vector<float> data;
  int width = 0;
  std::vector<uint64_t> keys;        // the table's key of each sequence
  std::vector<std::string> sources;  // provenance (vehicle id) of each sequence
};

struct ReplayClientOptions {
  // "host:port" of the replay service.
  std::string server_address;
  // Deadline of a GetInfo call. Default 5 s.
  absl::Duration rpc_timeout = absl::Seconds(5);
  // Transport security (common/tls.h): with tls.enabled() the channel verifies the server
  // against tls.ca and presents tls.client_cert (else tls.cert); otherwise plaintext.
  TlsConfig tls = {};
};

class ReplayClient {
 public:
  // Creates the channel (it connects lazily). InvalidArgument for an empty address; a TLS file
  // that is missing or bad: its error (naming the file).
  static absl::StatusOr<std::unique_ptr<ReplayClient>> Create(const ReplayClientOptions& options);
  ~ReplayClient();

  // The service's ReplayInfo; the gRPC status as an absl::Status on failure.
  absl::StatusOr<rpl::v1::ReplayInfo> GetInfo();

  // Opens a Sample stream of batches of batch_size_transitions / sequence_length sequences
  // (sequence_width 0: any). max_batches 0: until Cancel() or the server ends it. Ends any
  // stream already open.
  absl::Status StartSampling(uint32_t batch_size_transitions, uint32_t sequence_length,
                             uint32_t sequence_width = 0, uint32_t max_batches = 0);
  // The next batch of the open stream, waiting for it. OutOfRange when the stream ended
  // normally (max_batches sent); otherwise the stream's error status (e.g. INVALID_ARGUMENT
  // naming the field, UNAVAILABLE at server shutdown). FailedPrecondition with no stream.
  absl::StatusOr<ReplayBatch> Next();
  // Cancels the open stream (if any) and waits for it to end. Thread-safe with Next().
  void Cancel();
  // Cancels the open stream (if any) without waiting, from any thread, e.g. to wake a Next()
  // blocked in another thread (that Next() then returns Cancelled). A stream started later is
  // not affected.
  void Interrupt();

 private:
  explicit ReplayClient(std::shared_ptr<grpc::Channel> channel, const ReplayClientOptions& o);
  absl::Status Finish();

  const ReplayClientOptions options_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<rpl::v1::ReplayService::Stub> stub_;
  std::mutex context_mutex_;  // guards context_ against Interrupt()
  std::unique_ptr<grpc::ClientContext> context_;
  std::unique_ptr<grpc::ClientReader<rpl::v1::SampleBatch>> reader_;
};

}  // namespace rpl::replay

#endif  // RPL_REPLAY_REPLAY_CLIENT_H_
