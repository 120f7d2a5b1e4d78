#include "replay/replay_service.h"

#include "absl/strings/str_cat.h"
#include "grpcpp/ext/proto_server_reflection_plugin.h"
#include "grpcpp/health_check_service_interface.h"

namespace rpl::replay {
namespace {

grpc::Status ToGrpc(const absl::Status& s) {
  return grpc::Status(static_cast<grpc::StatusCode>(s.code()), std::string(s.message()));
}

grpc::Status Invalid(const std::string& message) {
  return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, message);
}

const grpc::Status kShuttingDown(grpc::StatusCode::UNAVAILABLE,
                                 "the replay server is shutting down");

}  // namespace

void ToProto(const Table& table, const ExperienceIngest* ingest, rpl::v1::ReplayInfo* out) {
  out->Clear();
  const TableInfo info = table.Info();
  const TableOptions& o = table.options();
  out->set_size(info.size);
  out->set_max_size(info.max_size);
  out->set_inserts(info.inserts);
  out->set_samples(info.samples);
  out->set_evictions(info.evictions);
  out->set_sequence_length(o.spec.length);
  out->set_sequence_width(o.spec.width);
  out->set_closed(info.closed);
  auto* rl = out->mutable_rate_limiter();
  rl->set_samples_per_insert(
      o.rate_limiter.samples_per_insert > 0 ? o.rate_limiter.samples_per_insert : 0.0);
  rl->set_min_size_to_sample(o.rate_limiter.min_size_to_sample);
  rl->set_error_buffer(o.rate_limiter.error_buffer);
  rl->set_waiting_inserters(info.waiting_inserters);
  rl->set_waiting_samplers(info.waiting_samplers);
  if (ingest == nullptr) return;
  const IngestCounters c = ingest->counters();
  auto* in = out->mutable_ingest();
  in->set_chunks_received(c.chunks_received);
  in->set_chunks_accepted(c.chunks_accepted);
  in->set_chunks_rejected(c.chunks_rejected);
  for (int r = 0; r < kNumRejectReasons; ++r) {
    auto* rc = in->add_rejected_by_reason();
    rc->set_reason(RejectReasonName(static_cast<RejectReason>(r)));
    rc->set_chunks(c.rejected_by_reason[r]);
  }
  in->set_steps_accepted(c.steps_accepted);
  in->set_sequences_inserted(c.sequences_inserted);
  in->set_insert_failures(c.insert_failures);
  in->set_gaps(c.gaps);
  in->set_missing_steps(c.missing_steps);
  in->set_duplicate_chunks(c.duplicate_chunks);
  in->set_duplicate_steps(c.duplicate_steps);
  in->set_vehicles(c.vehicles);
}

grpc::Status ReplayServiceImpl::Sample(grpc::ServerContext* context,
                                       const rpl::v1::SampleRequest* request,
                                       grpc::ServerWriter<rpl::v1::SampleBatch>* writer) {
  grpc::Status status = DoSample(context, request, writer);
  Count(0, status);
  return status;
}

void ReplayServiceImpl::Count(int method, const grpc::Status& status) {
  const int code = static_cast<int>(status.error_code());
  if (code >= 0 && code < kNumCodes) calls_[method][code].fetch_add(1, std::memory_order_relaxed);
}

std::vector<ReplayServiceImpl::RequestCount> ReplayServiceImpl::request_counts() const {
  static constexpr const char* kCodes[kNumCodes] = {
      "OK", "CANCELLED", "UNKNOWN", "INVALID_ARGUMENT", "DEADLINE_EXCEEDED", "NOT_FOUND",
      "ALREADY_EXISTS", "PERMISSION_DENIED", "RESOURCE_EXHAUSTED", "FAILED_PRECONDITION",
      "ABORTED", "OUT_OF_RANGE", "UNIMPLEMENTED", "INTERNAL", "UNAVAILABLE", "DATA_LOSS",
      "UNAUTHENTICATED"};
  std::vector<RequestCount> out;
  for (int m = 0; m < 2; ++m) {
    for (int c = 0; c < kNumCodes; ++c) {
      const int64_t n = calls_[m][c].load(std::memory_order_relaxed);
      if (n > 0) out.push_back({m == 0 ? "Sample" : "GetInfo", kCodes[c], n});
    }
  }
  return out;
}

grpc::Status ReplayServiceImpl::DoSample(grpc::ServerContext* context,
                                         const rpl::v1::SampleRequest* request,
                                         grpc::ServerWriter<rpl::v1::SampleBatch>* writer) {
  const SequenceSpec spec = table_->options().spec;
  const uint32_t length = request->sequence_length();
  if (length != static_cast<uint32_t>(spec.length)) {
    return Invalid(absl::StrCat("sequence_length (", length, ") differs from the table's (",
                                spec.length, ")"));
  }
  if (request->sequence_width() != 0 &&
      request->sequence_width() != static_cast<uint32_t>(spec.width)) {
    return Invalid(absl::StrCat("sequence_width (", request->sequence_width(),
                                ") differs from the table's (", spec.width, ")"));
  }
  const uint32_t transitions = request->batch_size_transitions();
  if (transitions == 0 || transitions % length != 0) {
    return Invalid(absl::StrCat("batch_size_transitions (", transitions,
                                ") is not a positive multiple of sequence_length (", length, ")"));
  }
  const uint64_t n64 = transitions / length;
  if (n64 > (1u << 20)) {
    return Invalid(absl::StrCat("batch_size_transitions (", transitions,
                                ") gives more than 2^20 sequences per batch"));
  }
  const uint64_t floats = n64 * static_cast<uint64_t>(spec.length) * spec.width;
  if (floats > kMaxSampleBatchFloats) {
    return Invalid(absl::StrCat("batch_size_transitions (", transitions, ") asks for ", floats,
                                " floats per batch (", n64, " sequences of ", spec.length, " x ",
                                spec.width, "); at most ", kMaxSampleBatchFloats));
  }
  const int n = static_cast<int>(n64);
  rpl::v1::SampleBatch batch;
  uint32_t sent = 0;
  while (request->max_batches() == 0 || sent < request->max_batches()) {
    absl::StatusOr<std::vector<Sequence>> got;
    while (true) {
      if (shutting_down_.load()) return kShuttingDown;
      if (context->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "cancelled");
      got = table_->Sample(n, poll_period_);
      if (got.ok() || !absl::IsDeadlineExceeded(got.status())) break;
    }
    if (!got.ok()) {
      if (absl::IsInvalidArgument(got.status())) {
        return Invalid(
            absl::StrCat("batch_size_transitions (", transitions, "): ", got.status().message()));
      }
      if (absl::IsCancelled(got.status()) || absl::IsFailedPrecondition(got.status())) {
        return kShuttingDown;
      }
      return ToGrpc(got.status());
    }
    batch.Clear();
    auto* t = batch.mutable_sequences();
    t->add_shape(n);
    t->add_shape(spec.length);
    t->add_shape(spec.width);
    t->mutable_data()->Reserve(n * spec.length * spec.width);
    for (const Sequence& s : *got) {
      t->mutable_data()->Add(s.data.begin(), s.data.end());
      batch.add_keys(s.key);
      batch.add_sources(s.source);
    }
    if (!writer->Write(batch)) return grpc::Status(grpc::StatusCode::CANCELLED, "client left");
    ++sent;
  }
  return grpc::Status::OK;
}

grpc::Status ReplayServiceImpl::GetInfo(grpc::ServerContext* context,
                                        const rpl::v1::GetInfoRequest* request,
                                        rpl::v1::ReplayInfo* response) {
  ToProto(*table_, ingest_, response);
  Count(1, grpc::Status::OK);
  return grpc::Status::OK;
}

absl::StatusOr<std::unique_ptr<ReplayServer>> ReplayServer::Start(
    Table* table, const ExperienceIngest* ingest, const ReplayServerOptions& options) {
  const size_t colon = options.listen_address.rfind(':');
  if (colon == std::string::npos) {
    return absl::InvalidArgumentError(
        absl::StrCat("listen_address '", options.listen_address, "' is not host:port"));
  }
  std::unique_ptr<ReplayServer> s(new ReplayServer());
  s->options_ = options;
  absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> creds =
      MakeServerCredentials(options.tls);
  if (!creds.ok()) {
    return absl::Status(creds.status().code(),
                        absl::StrCat("replay server: ", creds.status().message()));
  }
  s->service_ = std::make_unique<ReplayServiceImpl>(table, ingest, options.poll_period);

  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  // Without this gRPC lets a second server bind a port in use and splits traffic between them.
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  // Batches are big (3072 transitions x 11 floats is 135 kB; allow much larger ones).
  builder.SetMaxSendMessageSize(-1);
  builder.AddListeningPort(options.listen_address, *creds, &s->port_);
  builder.RegisterService(s->service_.get());
  s->server_ = builder.BuildAndStart();
  if (s->server_ == nullptr || s->port_ == 0) {
    return absl::UnavailableError(
        absl::StrCat("replay server: cannot listen on ", options.listen_address));
  }
  s->address_ = absl::StrCat(options.listen_address.substr(0, colon), ":", s->port_);
  if (auto* health = s->server_->GetHealthCheckService()) {
    health->SetServingStatus(kReplayServiceName, true);
    health->SetServingStatus("", true);
  }
  return s;
}

ReplayServer::~ReplayServer() { Shutdown(); }

void ReplayServer::Shutdown() {
  std::call_once(shutdown_once_, [this] {
    if (server_ == nullptr) return;
    if (auto* health = server_->GetHealthCheckService()) health->SetServingStatus(false);
    service_->BeginShutdown();
    server_->Shutdown(std::chrono::system_clock::now() +
                      absl::ToChronoMilliseconds(options_.shutdown_grace));
  });
}

void ReplayServer::Wait() {
  if (server_ != nullptr) server_->Wait();
}

}  // namespace rpl::replay
