// The learner's PolicyService handlers (learner/policy_service.h PolicyServiceImpl) on
// requests decoded from the fuzz bytes: the first byte picks the method (0 GetLatestPolicy,
// 1 GetPolicy, 2 CheckForUpdate, 3 ListVersions, 4 WatchPolicies), the rest is the request's
// protobuf encoding. The calls go through a real gRPC server over its in-process channel (no
// network) to an in-memory store holding versions 1..3. A WatchPolicies call is read for
// 20 ms (an open stream waits for versions that never come).
#include <cstddef>
#include <cstdint>
#include <memory>

#include "fuzz/fuzz_util.h"
#include "grpcpp/grpcpp.h"
#include "learner/policy_service.h"
#include "learner/policy_store.h"
#include "policy/agent_policy.h"
#include "rpl/v1/policy.grpc.pb.h"

namespace {

struct Fixture {
  std::unique_ptr<rpl::learner::PolicyStore> store;
  std::unique_ptr<rpl::learner::PolicyServiceImpl> service;
  std::unique_ptr<grpc::Server> server;
  std::unique_ptr<rpl::v1::PolicyService::Stub> stub;

  Fixture() {
    store = *rpl::learner::PolicyStore::Open({});
    for (uint64_t seed = 1; seed <= 3; ++seed) {
      rpl::policy::AgentPolicy p;
      p.kind = rpl::policy::AgentKind::kRpl;
      p.actor = *rpl::policy::Mlp::Create(
          {rpl::policy::ObservationSize(p.kind, rpl::policy::ObservationMode::kEcoAssist), 4,
           rpl::policy::kHeadSize},
          {.seed = seed});
      rpl::fuzz::Check(store->Publish(p).ok(), "publish");
    }
    service = std::make_unique<rpl::learner::PolicyServiceImpl>(store.get(),
                                                                absl::Milliseconds(5));
    grpc::ServerBuilder builder;
    builder.RegisterService(service.get());
    server = builder.BuildAndStart();
    rpl::fuzz::Check(server != nullptr, "server start");
    stub = rpl::v1::PolicyService::NewStub(server->InProcessChannel(grpc::ChannelArguments()));
  }
};

void CheckStatus(const grpc::Status& s) {
  rpl::fuzz::Check(s.ok() || !s.error_message().empty(), "an error without a message");
  rpl::fuzz::Check(s.error_code() != grpc::StatusCode::UNKNOWN &&
                       s.error_code() != grpc::StatusCode::INTERNAL,
                   "UNKNOWN or INTERNAL (an exception or a crash in the handler)");
}

void CheckPolicy(const rpl::v1::PolicyVersion& v) {
  rpl::fuzz::Check(v.version() >= 1 && v.version() <= 3 && !v.weights().empty(),
                   "a served policy out of the store");
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static Fixture* f = new Fixture();  // lives for the process, as a server does
  if (size < 1) return 0;
  const uint8_t* body = data + 1;
  const int n = static_cast<int>(size - 1);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
  switch (data[0] % 5) {
    case 0: {
      rpl::v1::GetLatestPolicyRequest request;
      if (!request.ParseFromArray(body, n)) return 0;
      rpl::v1::PolicyVersion response;
      grpc::Status s = f->stub->GetLatestPolicy(&context, request, &response);
      CheckStatus(s);
      if (s.ok()) CheckPolicy(response);
      break;
    }
    case 1: {
      rpl::v1::GetPolicyRequest request;
      if (!request.ParseFromArray(body, n)) return 0;
      rpl::v1::PolicyVersion response;
      grpc::Status s = f->stub->GetPolicy(&context, request, &response);
      CheckStatus(s);
      if (s.ok()) {
        CheckPolicy(response);
        rpl::fuzz::Check(response.version() == request.version(), "GetPolicy: another version");
      }
      break;
    }
    case 2: {
      rpl::v1::CheckForUpdateRequest request;
      if (!request.ParseFromArray(body, n)) return 0;
      rpl::v1::CheckForUpdateResponse response;
      CheckStatus(f->stub->CheckForUpdate(&context, request, &response));
      break;
    }
    case 3: {
      rpl::v1::ListVersionsRequest request;
      if (!request.ParseFromArray(body, n)) return 0;
      rpl::v1::ListVersionsResponse response;
      grpc::Status s = f->stub->ListVersions(&context, request, &response);
      CheckStatus(s);
      if (s.ok()) rpl::fuzz::Check(response.versions_size() <= 3, "ListVersions: too many");
      break;
    }
    default: {
      rpl::v1::WatchPoliciesRequest request;
      if (!request.ParseFromArray(body, n)) return 0;
      grpc::ClientContext watch;
      watch.set_deadline(std::chrono::system_clock::now() + std::chrono::milliseconds(20));
      auto reader = f->stub->WatchPolicies(&watch, request);
      rpl::v1::PolicyVersion v;
      while (reader->Read(&v)) CheckPolicy(v);
      grpc::Status s = reader->Finish();
      rpl::fuzz::Check(s.ok() || !s.error_message().empty(), "Watch: an error without a message");
      break;
    }
  }
  return 0;
}
