#include "replay/replay_client.h"

#include "absl/strings/str_cat.h"

namespace rpl::replay {
namespace {

absl::Status FromGrpc(const grpc::Status& s) {
  return absl::Status(static_cast<absl::StatusCode>(s.error_code()), s.error_message());
}

}  // namespace

absl::StatusOr<std::unique_ptr<ReplayClient>> ReplayClient::Create(
    const ReplayClientOptions& options) {
  if (options.server_address.empty()) {
    return absl::InvalidArgumentError("server_address is empty");
  }
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(-1);  // batches may be large
  absl::StatusOr<std::shared_ptr<grpc::Channel>> channel =
      MakeChannel(options.server_address, options.tls, args);
  if (!channel.ok()) return channel.status();
  return std::unique_ptr<ReplayClient>(new ReplayClient(*std::move(channel), options));
}

ReplayClient::ReplayClient(std::shared_ptr<grpc::Channel> channel, const ReplayClientOptions& o)
    : options_(o), channel_(std::move(channel)), stub_(rpl::v1::ReplayService::NewStub(channel_)) {}

ReplayClient::~ReplayClient() { Cancel(); }

absl::StatusOr<rpl::v1::ReplayInfo> ReplayClient::GetInfo() {
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() +
                   absl::ToChronoMilliseconds(options_.rpc_timeout));
  rpl::v1::ReplayInfo info;
  grpc::Status s = stub_->GetInfo(&ctx, rpl::v1::GetInfoRequest(), &info);
  if (!s.ok()) return FromGrpc(s);
  return info;
}

absl::Status ReplayClient::StartSampling(uint32_t batch_size_transitions, uint32_t sequence_length,
                                         uint32_t sequence_width, uint32_t max_batches) {
  Cancel();
  rpl::v1::SampleRequest req;
  req.set_batch_size_transitions(batch_size_transitions);
  req.set_sequence_length(sequence_length);
  req.set_sequence_width(sequence_width);
  req.set_max_batches(max_batches);
  {
    std::lock_guard<std::mutex> lock(context_mutex_);
    context_ = std::make_unique<grpc::ClientContext>();
  }
  reader_ = stub_->Sample(context_.get(), req);
  return absl::OkStatus();
}

absl::Status ReplayClient::Finish() {
  grpc::Status s = reader_->Finish();
  reader_.reset();
  {
    std::lock_guard<std::mutex> lock(context_mutex_);
    context_.reset();
  }
  if (s.ok()) return absl::OutOfRangeError("the sample stream ended (max_batches sent)");
  return FromGrpc(s);
}

absl::StatusOr<ReplayBatch> ReplayClient::Next() {
  if (reader_ == nullptr) return absl::FailedPreconditionError("no sample stream is open");
  rpl::v1::SampleBatch msg;
  if (!reader_->Read(&msg)) return Finish();
  const auto& t = msg.sequences();
  if (t.shape_size() != 3 || t.shape(0) < 0 || t.shape(1) <= 0 || t.shape(2) <= 0 ||
      t.shape(0) * t.shape(1) * t.shape(2) != t.data_size() || msg.keys_size() != t.shape(0) ||
      msg.sources_size() != t.shape(0)) {
    Cancel();
    return absl::DataLossError("replay batch: shape does not match data, keys or sources");
  }
  ReplayBatch b;
  b.num_sequences = static_cast<int>(t.shape(0));
  b.length = static_cast<int>(t.shape(1));
  b.width = static_cast<int>(t.shape(2));
  b.data.assign(t.data().begin(), t.data().end());
  b.keys.assign(msg.keys().begin(), msg.keys().end());
  b.sources.assign(msg.sources().begin(), msg.sources().end());
  return b;
}

void ReplayClient::Cancel() {
  if (reader_ == nullptr) return;
  context_->TryCancel();
  rpl::v1::SampleBatch drain;
  while (reader_->Read(&drain)) {
  }
  reader_->Finish();
  reader_.reset();
  std::lock_guard<std::mutex> lock(context_mutex_);
  context_.reset();
}

void ReplayClient::Interrupt() {
  std::lock_guard<std::mutex> lock(context_mutex_);
  if (context_ != nullptr) context_->TryCancel();
}

}  // namespace rpl::replay
