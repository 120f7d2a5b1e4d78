// The policy API end to end: the learner's PolicyServer on 127.0.0.1:0 and the vehicle's
// PolicyClient against it, over real gRPC.
#include <atomic>
#include <condition_variable>
#include <cstring>
#include <filesystem>
#include <map>
#include <mutex>
#include <thread>
#include <vector>

#include "actor/policy_client.h"
#include "common/metrics.h"
#include "common/sha256.h"
#include "gmock/gmock.h"
#include "google/protobuf/descriptor.h"
#include "google/protobuf/dynamic_message.h"
#include "google/protobuf/message.h"
#include "grpcpp/grpcpp.h"
#include "grpcpp/impl/client_unary_call.h"
#include "grpcpp/impl/rpc_method.h"
#include "gtest/gtest.h"
#include "learner/policy_service.h"
#include "learner/policy_store.h"
#include "policy/weights.h"
#include "prometheus/text_serializer.h"

namespace rpl::actor {
namespace {

using learner::AgentPolicy;
using learner::PolicyServer;
using learner::PolicyStore;
using ::testing::HasSubstr;
namespace fs = std::filesystem;

AgentPolicy SmallPolicy(uint64_t seed = 1) {
  AgentPolicy p;
  p.kind = policy::AgentKind::kRpl;
  p.actor = *policy::Mlp::Create(
      {policy::ObservationSize(p.kind, policy::ObservationMode::kEcoAssist), 8, policy::kHeadSize},
      {.seed = seed});
  return p;
}

std::string TempDir() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  auto dir = fs::path(::testing::TempDir()) / (std::string("policy_api_") + info->name());
  fs::remove_all(dir);
  return dir.string();
}

grpc::ByteBuffer ToBuffer(const std::string& s) {
  grpc::Slice slice(s);
  return grpc::ByteBuffer(&slice, 1);
}

std::string FromBuffer(const grpc::ByteBuffer& b) {
  std::vector<grpc::Slice> slices;
  EXPECT_TRUE(b.Dump(&slices).ok());
  std::string out;
  for (const auto& s : slices) out.append(reinterpret_cast<const char*>(s.begin()), s.size());
  return out;
}

class PolicyApiTest : public ::testing::Test {
 protected:
  void SetUp() override {
    store_ = *PolicyStore::Open({});
    StartServer();
  }
  void StartServer() {
    auto server = PolicyServer::Start(store_.get(), {.listen_address = "127.0.0.1:0"});
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = *std::move(server);
    ASSERT_GT(server_->port(), 0);
    channel_ = grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials());
    client_ =
        *PolicyClient::Create({.server_address = server_->address(), .vehicle_id = "truck-1"});
    stub_ = rpl::v1::PolicyService::NewStub(channel_);
  }

  std::unique_ptr<PolicyStore> store_;
  std::unique_ptr<PolicyServer> server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<PolicyClient> client_;
  std::unique_ptr<rpl::v1::PolicyService::Stub> stub_;
};

TEST_F(PolicyApiTest, GetLatestReturnsThePublishedBytesAndDigest) {
  ASSERT_TRUE(store_->Publish(SmallPolicy(1)).ok());
  auto published = store_->Publish(SmallPolicy(2));
  ASSERT_TRUE(published.ok());
  auto got = client_->FetchLatest();
  ASSERT_TRUE(got.ok()) << got.status();
  EXPECT_EQ(got->version, 2u);
  EXPECT_EQ(got->weights, (*published)->weights);
  EXPECT_EQ(got->weights_sha256, (*published)->weights_sha256);
  EXPECT_EQ(got->weights_sha256, Sha256Hex(got->weights));
  EXPECT_EQ(got->create_time_unix_ms, (*published)->create_time_unix_ms);
  const AgentPolicy want = SmallPolicy(2);
  EXPECT_EQ(got->policy.actor.layer_sizes(), want.actor.layer_sizes());
  EXPECT_TRUE(got->policy.actor.weights(0).isApprox(want.actor.weights(0)));
  EXPECT_EQ(got->policy.kind, policy::AgentKind::kRpl);

  auto v1 = client_->Fetch(1);
  ASSERT_TRUE(v1.ok()) << v1.status();
  EXPECT_EQ(v1->version, 1u);
  auto v9 = client_->Fetch(9);
  EXPECT_TRUE(absl::IsNotFound(v9.status())) << v9.status();
  EXPECT_THAT(v9.status().message(), HasSubstr("version 9"));
}

TEST_F(PolicyApiTest, BadRequestsGetStatusCodesNamingTheField) {
  auto nothing = client_->FetchLatest();
  EXPECT_TRUE(absl::IsNotFound(nothing.status())) << nothing.status();

  grpc::ClientContext ctx;
  rpl::v1::GetLatestPolicyRequest req;  // no vehicle id
  rpl::v1::PolicyVersion resp;
  grpc::Status s = stub_->GetLatestPolicy(&ctx, req, &resp);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("vehicle_id"));

  grpc::ClientContext ctx2;
  rpl::v1::GetPolicyRequest get;  // version 0
  s = stub_->GetPolicy(&ctx2, get, &resp);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_THAT(s.error_message(), HasSubstr("version"));

  auto bad_client = PolicyClient::Create({.server_address = server_->address(), .vehicle_id = ""});
  EXPECT_THAT(bad_client.status().message(), HasSubstr("vehicle_id"));
}

TEST_F(PolicyApiTest, CheckForUpdateSaysWhetherANewerVersionExists) {
  EXPECT_EQ(*client_->CheckForUpdate(0), 0u);
  ASSERT_TRUE(store_->Publish(SmallPolicy(1)).ok());
  ASSERT_TRUE(store_->Publish(SmallPolicy(2)).ok());
  EXPECT_EQ(*client_->CheckForUpdate(0), 2u);
  EXPECT_EQ(*client_->CheckForUpdate(1), 2u);
  EXPECT_EQ(*client_->CheckForUpdate(2), 0u);
}

TEST_F(PolicyApiTest, ListVersionsGivesMetadataOnly) {
  for (uint64_t i = 1; i <= 3; ++i) ASSERT_TRUE(store_->Publish(SmallPolicy(i)).ok());
  grpc::ClientContext ctx;
  rpl::v1::ListVersionsRequest req;
  rpl::v1::ListVersionsResponse resp;
  ASSERT_TRUE(stub_->ListVersions(&ctx, req, &resp).ok());
  ASSERT_EQ(resp.versions_size(), 3);
  for (int i = 0; i < 3; ++i) {
    const auto& v = resp.versions(i);
    EXPECT_EQ(v.version(), static_cast<uint64_t>(i + 1));
    EXPECT_TRUE(v.weights().empty());
    EXPECT_EQ(v.weights_sha256(), (*store_->Get(i + 1))->weights_sha256);
    EXPECT_EQ(v.weights_size_bytes(), (*store_->Get(i + 1))->weights.size());
    EXPECT_EQ(v.agent_kind(), rpl::v1::AGENT_KIND_RPL);
    EXPECT_THAT(std::vector<int64_t>(v.layer_sizes().begin(), v.layer_sizes().end()),
                ::testing::ElementsAre(9, 8, 5));  // eco_assist state
  }
  grpc::ClientContext ctx2;
  req.set_max_versions(2);
  ASSERT_TRUE(stub_->ListVersions(&ctx2, req, &resp).ok());
  ASSERT_EQ(resp.versions_size(), 2);
  EXPECT_EQ(resp.versions(0).version(), 2u);
}

// Collects what a Watch() delivers, on another thread.
struct Watcher {
  std::mutex mu;
  std::condition_variable cv;
  std::vector<uint64_t> versions;
  absl::Status result;
  bool done = false;

  bool WaitFor(size_t n) {
    std::unique_lock<std::mutex> lock(mu);
    return cv.wait_for(lock, std::chrono::seconds(10), [&] {
      return versions.size() >= n || done;
    }) && versions.size() >= n;
  }
  bool WaitDone() {
    std::unique_lock<std::mutex> lock(mu);
    return cv.wait_for(lock, std::chrono::seconds(10), [&] { return done; });
  }
};

TEST_F(PolicyApiTest, WatchStartsWithTheCurrentVersionThenGetsEachNewOne) {
  ASSERT_TRUE(store_->Publish(SmallPolicy(1)).ok());
  ASSERT_TRUE(store_->Publish(SmallPolicy(2)).ok());
  Watcher w;
  std::thread t([&] {
    absl::Status s = client_->Watch(0, [&](absl::StatusOr<FetchedPolicy> p) {
      EXPECT_TRUE(p.ok()) << p.status();
      std::lock_guard<std::mutex> lock(w.mu);
      w.versions.push_back(p.ok() ? p->version : 0);
      w.cv.notify_all();
      return !p.ok() || p->version < 4;
    });
    std::lock_guard<std::mutex> lock(w.mu);
    w.result = s;
    w.done = true;
    w.cv.notify_all();
  });
  ASSERT_TRUE(w.WaitFor(1));
  ASSERT_TRUE(store_->Publish(SmallPolicy(3)).ok());
  ASSERT_TRUE(store_->Publish(SmallPolicy(4)).ok());
  ASSERT_TRUE(w.WaitDone());
  t.join();
  EXPECT_TRUE(w.result.ok()) << w.result;
  EXPECT_THAT(w.versions, ::testing::ElementsAre(2, 3, 4));
}

TEST_F(PolicyApiTest, WatchEndsWhenTheServerShutsDown) {
  Watcher w;
  std::thread t([&] {
    absl::Status s = client_->Watch(0, [&](absl::StatusOr<FetchedPolicy> p) {
      std::lock_guard<std::mutex> lock(w.mu);
      w.versions.push_back(p.ok() ? p->version : 0);
      w.cv.notify_all();
      return true;
    });
    std::lock_guard<std::mutex> lock(w.mu);
    w.result = s;
    w.done = true;
    w.cv.notify_all();
  });
  ASSERT_TRUE(store_->Publish(SmallPolicy(1)).ok());
  ASSERT_TRUE(w.WaitFor(1));
  const absl::Time start = absl::Now();
  server_->Shutdown();
  ASSERT_TRUE(w.WaitDone());
  t.join();
  EXPECT_LT(absl::Now() - start, absl::Seconds(2));
  EXPECT_TRUE(absl::IsUnavailable(w.result)) << w.result;
}

// Found by fuzz/policy_requests_fuzz.cc: a WatchPolicies request refused at its start (no
// vehicle id) that the client then cancels (here: a deadline of about the refusal's own time)
// made the server call Finish twice, and gRPC aborted the whole server process. Every such
// stream must end with one status and the server keep serving.
TEST_F(PolicyApiTest, CancellingARefusedWatchLeavesTheServerRunning) {
  for (int i = 0; i < 200; ++i) {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::microseconds(50 * (i % 20)));
    rpl::v1::WatchPoliciesRequest req;  // no vehicle id: INVALID_ARGUMENT
    auto reader = stub_->WatchPolicies(&ctx, req);
    if (i % 2 == 0) ctx.TryCancel();
    rpl::v1::PolicyVersion v;
    EXPECT_FALSE(reader->Read(&v));
    grpc::Status s = reader->Finish();
    EXPECT_FALSE(s.ok());
  }
  ASSERT_TRUE(store_->Publish(SmallPolicy(1)).ok());
  auto got = client_->FetchLatest();
  EXPECT_TRUE(got.ok()) << got.status();
}

TEST_F(PolicyApiTest, ClientCancelEndsAWatch) {
  absl::Status result;
  std::thread t(
      [&] { result = client_->Watch(0, [](absl::StatusOr<FetchedPolicy>) { return true; }); });
  absl::SleepFor(absl::Milliseconds(100));
  client_->Cancel();
  t.join();
  EXPECT_TRUE(absl::IsCancelled(result)) << result;
}

// The policy API's metrics, read back through the text exposition format.
std::vector<MetricSample> Scrape(prometheus::Registry& registry) {
  return ParseMetrics(prometheus::TextSerializer().Serialize(registry.Collect()));
}

TEST(PolicyApiMetricsTest, CountsRequestsByCodeBytesDurationsAndWatchers) {
  prometheus::Registry registry;
  auto store = *PolicyStore::Open({});
  auto server = PolicyServer::Start(
      store.get(), {.listen_address = "127.0.0.1:0", .metrics_registry = &registry});
  ASSERT_TRUE(server.ok()) << server.status();
  auto client = *PolicyClient::Create({.server_address = (*server)->address(), .vehicle_id = "t"});
  EXPECT_TRUE(absl::IsNotFound(client->FetchLatest().status()));
  ASSERT_TRUE(store->Publish(SmallPolicy(1)).ok());
  auto got = client->FetchLatest();
  ASSERT_TRUE(got.ok()) << got.status();
  ASSERT_TRUE(client->CheckForUpdate(0).ok());

  auto samples = Scrape(registry);
  auto value = [&](const std::string& name, const std::map<std::string, std::string>& labels) {
    return FindMetric(samples, name, labels).value_or(-1);
  };
  EXPECT_EQ(value("rpl_policy_api_requests_total", {{"method", "GetLatestPolicy"}, {"code", "OK"}}),
            1);
  EXPECT_EQ(value("rpl_policy_api_requests_total",
                  {{"method", "GetLatestPolicy"}, {"code", "NOT_FOUND"}}),
            1);
  EXPECT_EQ(value("rpl_policy_api_requests_total", {{"method", "CheckForUpdate"}, {"code", "OK"}}),
            1);
  EXPECT_GT(value("rpl_policy_api_response_bytes_total", {{"method", "GetLatestPolicy"}}),
            static_cast<double>(got->weights.size()));
  EXPECT_EQ(value("rpl_policy_api_request_duration_seconds_count", {{"method", "GetLatestPolicy"}}),
            2);
  EXPECT_EQ(value("rpl_policy_api_watchers", {}), 0);

  // An open WatchPolicies stream is a watcher until it ends.
  std::atomic<bool> got_one{false};
  std::thread t([&] {
    client->Watch(0, [&](absl::StatusOr<FetchedPolicy>) {
      got_one = true;
      return true;
    }).IgnoreError();
  });
  const absl::Time deadline = absl::Now() + absl::Seconds(3);
  while (!got_one && absl::Now() < deadline) absl::SleepFor(absl::Milliseconds(5));
  ASSERT_TRUE(got_one);
  EXPECT_EQ(FindMetric(Scrape(registry), "rpl_policy_api_watchers").value_or(-1), 1);
  client->Cancel();
  t.join();
  double watchers = -1;
  for (int i = 0; i < 100 && watchers != 0; ++i) {
    absl::SleepFor(absl::Milliseconds(20));
    watchers = FindMetric(Scrape(registry), "rpl_policy_api_watchers").value_or(-1);
  }
  EXPECT_EQ(watchers, 0);
  samples = Scrape(registry);
  EXPECT_EQ(value("rpl_policy_api_requests_total",
                  {{"method", "WatchPolicies"}, {"code", "CANCELLED"}}),
            1);
  EXPECT_GT(value("rpl_policy_api_response_bytes_total", {{"method", "WatchPolicies"}}), 0);
  (*server)->Shutdown();
}

TEST_F(PolicyApiTest, VersionsStayMonotonicAcrossAStoreRestart) {
  const std::string dir = TempDir();
  server_.reset();
  store_ = *PolicyStore::Open({.directory = dir});
  ASSERT_TRUE(store_->Publish(SmallPolicy(1)).ok());
  ASSERT_TRUE(store_->Publish(SmallPolicy(2)).ok());
  server_.reset();
  store_.reset();
  store_ = *PolicyStore::Open({.directory = dir});
  StartServer();
  EXPECT_EQ(client_->FetchLatest()->version, 2u);
  ASSERT_TRUE(store_->Publish(SmallPolicy(3)).ok());
  auto got = client_->FetchLatest();
  ASSERT_TRUE(got.ok()) << got.status();
  EXPECT_EQ(got->version, 3u);
}

// A server that alters what the real service answers, to show what the client refuses.
class TamperingService : public learner::PolicyServiceImpl {
 public:
  TamperingService(PolicyStore* store, std::function<void(rpl::v1::PolicyVersion*)> tamper)
      : PolicyServiceImpl(store), tamper_(std::move(tamper)) {}
  grpc::Status GetLatestPolicy(grpc::ServerContext* context,
                               const rpl::v1::GetLatestPolicyRequest* request,
                               rpl::v1::PolicyVersion* response) override {
    grpc::Status s = PolicyServiceImpl::GetLatestPolicy(context, request, response);
    tamper_(response);
    return s;
  }

 private:
  std::function<void(rpl::v1::PolicyVersion*)> tamper_;
};

absl::Status FetchThroughTamperingServer(PolicyStore* store,
                                         std::function<void(rpl::v1::PolicyVersion*)> tamper) {
  TamperingService service(store, std::move(tamper));
  grpc::ServerBuilder builder;
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  int port = 0;
  builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
  builder.RegisterService(&service);
  auto server = builder.BuildAndStart();
  if (server == nullptr || port == 0) return absl::InternalError("no server");
  auto client = *PolicyClient::Create(
      {.server_address = absl::StrCat("127.0.0.1:", port), .vehicle_id = "t"});
  absl::Status s = client->FetchLatest().status();
  server->Shutdown();
  return s;
}

// Re-seals RPLW bytes after an edit: the last 8 bytes are the FNV-1a of the rest.
void Reseal(std::string* bytes) {
  const uint64_t sum = policy::Fnv1a64(absl::string_view(*bytes).substr(0, bytes->size() - 8));
  for (int i = 0; i < 8; ++i) (*bytes)[bytes->size() - 8 + i] = static_cast<char>(sum >> (8 * i));
}

class PolicyClientRejectsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    store_ = *PolicyStore::Open({});
    ASSERT_TRUE(store_->Publish(SmallPolicy()).ok());
    ASSERT_TRUE(FetchThroughTamperingServer(store_.get(), [](rpl::v1::PolicyVersion*) {}).ok());
  }
  std::unique_ptr<PolicyStore> store_;
};

TEST_F(PolicyClientRejectsTest, AWrongDigest) {
  absl::Status s = FetchThroughTamperingServer(
      store_.get(), [](rpl::v1::PolicyVersion* m) { m->set_weights_sha256(std::string(64, '0')); });
  EXPECT_TRUE(absl::IsDataLoss(s)) << s;
  EXPECT_THAT(s.message(), HasSubstr("sha256 mismatch"));
}

TEST_F(PolicyClientRejectsTest, CorruptWeightBytesEvenWithAMatchingDigest) {
  absl::Status s = FetchThroughTamperingServer(store_.get(), [](rpl::v1::PolicyVersion* m) {
    std::string w = m->weights();
    w[w.size() / 2] ^= 0x40;
    m->set_weights(w);
    m->set_weights_sha256(Sha256Hex(w));
  });
  EXPECT_TRUE(absl::IsDataLoss(s)) << s;
  EXPECT_THAT(s.message(), HasSubstr("checksum mismatch"));
}

TEST_F(PolicyClientRejectsTest, TruncatedWeightBytes) {
  absl::Status s = FetchThroughTamperingServer(store_.get(), [](rpl::v1::PolicyVersion* m) {
    std::string w = m->weights().substr(0, 100);
    m->set_weights(w);
    m->set_weights_size_bytes(w.size());
    m->set_weights_sha256(Sha256Hex(w));
  });
  EXPECT_TRUE(absl::IsDataLoss(s)) << s;
  EXPECT_THAT(s.message(), HasSubstr("truncated"));
}

TEST_F(PolicyClientRejectsTest, ANonFiniteParameter) {
  absl::Status s = FetchThroughTamperingServer(store_.get(), [](rpl::v1::PolicyVersion* m) {
    std::string w = m->weights();
    const float nan = std::numeric_limits<float>::quiet_NaN();
    std::memcpy(&w[w.size() - 12], &nan, 4);  // the last parameter
    Reseal(&w);
    m->set_weights(w);
    m->set_weights_sha256(Sha256Hex(w));
  });
  EXPECT_FALSE(s.ok());
  EXPECT_THAT(s.message(), HasSubstr("not finite"));
}

TEST_F(PolicyClientRejectsTest, ANetworkShapeThatDiffersFromTheMetadata) {
  absl::Status s = FetchThroughTamperingServer(
      store_.get(), [](rpl::v1::PolicyVersion* m) { m->set_layer_sizes(1, 16); });
  EXPECT_TRUE(absl::IsFailedPrecondition(s)) << s;
  EXPECT_THAT(s.message(), HasSubstr("network shape mismatch"));
}

TEST_F(PolicyClientRejectsTest, AVersionOrKindThatDiffersFromTheWeights) {
  absl::Status s = FetchThroughTamperingServer(
      store_.get(), [](rpl::v1::PolicyVersion* m) { m->set_version(7); });
  EXPECT_TRUE(absl::IsFailedPrecondition(s)) << s;
  EXPECT_THAT(s.message(), HasSubstr("the weights hold version 1"));
  s = FetchThroughTamperingServer(
      store_.get(), [](rpl::v1::PolicyVersion* m) { m->set_agent_kind(rpl::v1::AGENT_KIND_RL); });
  EXPECT_TRUE(absl::IsFailedPrecondition(s)) << s;
  EXPECT_THAT(s.message(), HasSubstr("agent_kind"));
}

TEST_F(PolicyApiTest, HealthCheckReportsServing) {
  auto check = [&](const std::string& service) {
    grpc::ClientContext ctx;
    grpc::ByteBuffer resp;
    // grpc.health.v1.HealthCheckRequest { string service = 1; }
    const std::string req = std::string("\x0a", 1) + static_cast<char>(service.size()) + service;
    grpc::internal::RpcMethod method("/grpc.health.v1.Health/Check",
                                     grpc::internal::RpcMethod::NORMAL_RPC);
    grpc::Status s = grpc::internal::BlockingUnaryCall<grpc::ByteBuffer, grpc::ByteBuffer>(
        channel_.get(), method, &ctx, ToBuffer(req), &resp);
    EXPECT_TRUE(s.ok()) << s.error_message();
    return FromBuffer(resp);
  };
  // HealthCheckResponse { ServingStatus status = 1; }, SERVING = 1.
  EXPECT_EQ(check(learner::kPolicyServiceName), std::string("\x08\x01", 2));
  EXPECT_EQ(check(""), std::string("\x08\x01", 2));
}

TEST_F(PolicyApiTest, ReflectionListsThePolicyService) {
  grpc::ClientContext ctx;
  grpc::internal::RpcMethod method("/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo",
                                   grpc::internal::RpcMethod::BIDI_STREAMING);
  std::unique_ptr<grpc::ClientReaderWriter<grpc::ByteBuffer, grpc::ByteBuffer>> stream(
      grpc::internal::ClientReaderWriterFactory<grpc::ByteBuffer, grpc::ByteBuffer>::Create(
          channel_.get(), method, &ctx));
  // ServerReflectionRequest { string list_services = 7; }
  ASSERT_TRUE(stream->Write(ToBuffer(std::string("\x3a\x00", 2))));
  stream->WritesDone();
  grpc::ByteBuffer resp;
  ASSERT_TRUE(stream->Read(&resp));
  EXPECT_TRUE(stream->Finish().ok());
  // Decode with the reflection descriptors that the reflection library registers.
  const auto* desc = google::protobuf::DescriptorPool::generated_pool()->FindMessageTypeByName(
      "grpc.reflection.v1alpha.ServerReflectionResponse");
  ASSERT_NE(desc, nullptr);
  std::unique_ptr<google::protobuf::Message> msg(
      google::protobuf::MessageFactory::generated_factory()->GetPrototype(desc)->New());
  ASSERT_TRUE(msg->ParseFromString(FromBuffer(resp)));
  const std::string text = msg->DebugString();
  EXPECT_THAT(text, HasSubstr("name: \"rpl.v1.PolicyService\""));
  EXPECT_THAT(text, HasSubstr("name: \"grpc.health.v1.Health\""));
}

TEST_F(PolicyApiTest, SignedVersionsVerifyUnderTheTrustedKeyOnly) {
  auto key = std::make_shared<const SigningKey>(*SigningKey::Generate());
  auto other = *SigningKey::Generate();
  server_.reset();
  store_ = *PolicyStore::Open({.signing_key = key});
  StartServer();
  ASSERT_TRUE(store_->Publish(SmallPolicy(1)).ok());

  auto trusted = std::make_shared<PolicyTrust>();
  trusted->keys.Add(key->public_key());
  trusted->require_signed = true;
  auto client = *PolicyClient::Create(
      {.server_address = server_->address(), .vehicle_id = "truck-1", .trust = trusted});
  auto got = client->FetchLatest();
  ASSERT_TRUE(got.ok()) << got.status();
  EXPECT_TRUE(got->signature_verified);
  EXPECT_EQ(got->signing_key_id, key->key_id());

  // Another vehicle trusts another key only.
  auto wrong = std::make_shared<PolicyTrust>();
  wrong->keys.Add(other.public_key());
  wrong->require_signed = true;
  auto stranger = *PolicyClient::Create(
      {.server_address = server_->address(), .vehicle_id = "truck-2", .trust = wrong});
  auto refused = stranger->FetchLatest();
  ASSERT_FALSE(refused.ok());
  EXPECT_TRUE(absl::IsPermissionDenied(refused.status())) << refused.status();
  EXPECT_EQ(RejectReasonOf(refused.status()), kRejectUnknownKey);
  EXPECT_THAT(refused.status().message(), HasSubstr("policy version 1"));

  // An unsigned server, to a vehicle that requires signatures.
  server_.reset();
  store_ = *PolicyStore::Open({});
  StartServer();
  ASSERT_TRUE(store_->Publish(SmallPolicy(2)).ok());
  auto strict = *PolicyClient::Create(
      {.server_address = server_->address(), .vehicle_id = "truck-1", .trust = trusted});
  auto unsigned_version = strict->FetchLatest();
  ASSERT_FALSE(unsigned_version.ok());
  EXPECT_EQ(RejectReasonOf(unsigned_version.status()), kRejectUnsigned);
  // Without a requirement it passes, unverified.
  auto lenient_trust = std::make_shared<PolicyTrust>();
  lenient_trust->keys.Add(key->public_key());
  auto lenient = *PolicyClient::Create(
      {.server_address = server_->address(), .vehicle_id = "truck-1", .trust = lenient_trust});
  auto passed = lenient->FetchLatest();
  ASSERT_TRUE(passed.ok()) << passed.status();
  EXPECT_FALSE(passed->signature_verified);
}

TEST(VerifyPolicyVersionTest, TamperingIsRejectedWithItsReason) {
  auto key = std::make_shared<const SigningKey>(*SigningKey::Generate());
  auto store = *PolicyStore::Open({.signing_key = key});
  auto p = store->Publish(SmallPolicy(1));
  ASSERT_TRUE(p.ok());
  rpl::v1::PolicyVersion m;
  learner::ToProto(**p, true, &m);
  PolicyTrust trust;
  trust.keys.Add(key->public_key());
  trust.require_signed = true;
  ASSERT_TRUE(VerifyPolicyVersion(m, &trust).ok());

  // One byte of the weights (and the digest to match): the signed digest differs.
  rpl::v1::PolicyVersion a = m;
  std::string w = a.weights();
  w[w.size() / 3] ^= 0x10;
  a.set_weights(w);
  a.set_weights_sha256(Sha256Hex(w));
  EXPECT_EQ(RejectReasonOf(VerifyPolicyVersion(a, &trust).status()), kRejectBadSignature);
  // One byte of the weights alone: the digest check (after the signature) catches it.
  rpl::v1::PolicyVersion b = m;
  b.set_weights(w);
  EXPECT_EQ(RejectReasonOf(VerifyPolicyVersion(b, &trust).status()), kRejectSha256);
  // The manifest: version, creation time, shape, rollback flag, one signature byte.
  rpl::v1::PolicyVersion c = m;
  c.set_create_time_unix_ms(c.create_time_unix_ms() + 1);
  EXPECT_EQ(RejectReasonOf(VerifyPolicyVersion(c, &trust).status()), kRejectBadSignature);
  rpl::v1::PolicyVersion d = m;
  d.set_layer_sizes(1, 9);
  EXPECT_EQ(RejectReasonOf(VerifyPolicyVersion(d, &trust).status()), kRejectBadSignature);
  rpl::v1::PolicyVersion e = m;
  e.set_rollback(true);
  e.set_rollback_to_version(1);
  EXPECT_EQ(RejectReasonOf(VerifyPolicyVersion(e, &trust).status()), kRejectBadSignature);
  rpl::v1::PolicyVersion f = m;
  std::string sig = f.signature();
  sig[0] ^= 1;
  f.set_signature(sig);
  EXPECT_EQ(RejectReasonOf(VerifyPolicyVersion(f, &trust).status()), kRejectBadSignature);
  // Without trust settings the old checks still hold: the digest
  EXPECT_EQ(RejectReasonOf(VerifyPolicyVersion(b).status()), kRejectSha256);
  // (and the file checksum below the digest).
  EXPECT_EQ(RejectReasonOf(VerifyPolicyVersion(a).status()), kRejectMalformed);
}

}  // namespace
}  // namespace rpl::actor
