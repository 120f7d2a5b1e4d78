// The replay service's gRPC handlers (replay/replay_service.h ReplayServiceImpl) on requests
// decoded from the fuzz bytes: the first byte picks the method (even: Sample, odd: GetInfo),
// the rest is the request's protobuf encoding. The calls go through a real gRPC server over
// its in-process channel (no network), to a table of spec {16, 11} holding a few sequences.
// A Sample request's max_batches is capped at 2 (0 would stream for ever).
#include <cstddef>
#include <cstdint>
#include <memory>

#include "fuzz/fuzz_util.h"
#include "grpcpp/grpcpp.h"
#include "replay/replay_service.h"
#include "replay/table.h"
#include "rpl/v1/replay.grpc.pb.h"

namespace {

struct Fixture {
  std::unique_ptr<rpl::replay::Table> table;
  std::unique_ptr<rpl::replay::ReplayServiceImpl> service;
  std::unique_ptr<grpc::Server> server;
  std::unique_ptr<rpl::v1::ReplayService::Stub> stub;

  Fixture() {
    rpl::replay::TableOptions options;
    options.max_size = 16;
    options.spec = {16, 11};
    table = *rpl::replay::Table::Create(options);
    for (int i = 0; i < 4; ++i) {
      rpl::replay::Sequence s;
      s.length = 16;
      s.width = 11;
      s.data.assign(16 * 11, 0.25f * i);
      s.source = "truck-" + std::to_string(i);
      rpl::fuzz::Check(table->Insert(std::move(s), absl::ZeroDuration()).ok(), "insert");
    }
    service = std::make_unique<rpl::replay::ReplayServiceImpl>(table.get(), nullptr,
                                                               absl::Milliseconds(10));
    grpc::ServerBuilder builder;
    builder.RegisterService(service.get());
    server = builder.BuildAndStart();
    rpl::fuzz::Check(server != nullptr, "server start");
    stub = rpl::v1::ReplayService::NewStub(server->InProcessChannel(grpc::ChannelArguments()));
  }
};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static Fixture* f = new Fixture();  // lives for the process, as a server does
  if (size < 1) return 0;
  const int size_left = static_cast<int>(size - 1);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
  if (data[0] % 2 == 0) {
    rpl::v1::SampleRequest request;
    if (!request.ParseFromArray(data + 1, size_left)) return 0;
    if (request.max_batches() == 0 || request.max_batches() > 2) request.set_max_batches(2);
    auto reader = f->stub->Sample(&context, request);
    rpl::v1::SampleBatch batch;
    while (reader->Read(&batch)) {
      const auto& t = batch.sequences();
      rpl::fuzz::Check(t.shape_size() == 3 && t.shape(1) == 16 && t.shape(2) == 11,
                       "batch shape");
      rpl::fuzz::Check(static_cast<int64_t>(t.data_size()) == t.shape(0) * 16 * 11,
                       "batch data size");
    }
    grpc::Status s = reader->Finish();
    rpl::fuzz::Check(s.ok() || s.error_code() == grpc::StatusCode::INVALID_ARGUMENT ||
                         s.error_code() == grpc::StatusCode::RESOURCE_EXHAUSTED,
                     "Sample: an unexpected status code");
    rpl::fuzz::Check(s.ok() || !s.error_message().empty(), "Sample: an error without a message");
  } else {
    rpl::v1::GetInfoRequest request;
    if (!request.ParseFromArray(data + 1, size_left)) return 0;
    rpl::v1::ReplayInfo info;
    grpc::Status s = f->stub->GetInfo(&context, request, &info);
    rpl::fuzz::Check(s.ok() && info.size() == 4, "GetInfo");
  }
  return 0;
}
