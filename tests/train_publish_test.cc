// `rpl train`'s publishing at the library level: the training loop publishes the current actor
// as policy versions while it trains, a PolicyServer over the same store serves them, and the
// vehicle's verified client (actor/policy_client) accepts every one; numbering continues
// across resume.
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "actor/policy_client.h"
#include "gtest/gtest.h"
#include "learner/agent_eval.h"
#include "learner/policy_service.h"
#include "learner/policy_store.h"
#include "learner/train.h"
#include "policy/weights.h"

namespace rpl::learner {
namespace {

// As learner/train_test.cc's Tiny(), publishing every 2 updates.
TrainConfig Tiny(int cycles) {
  TrainConfig c;
  c.agent = policy::AgentKind::kRpl;
  c.train_cycle = "artemis_urban";
  c.eval_cycle = "artemis_urban";
  c.cycles = cycles;
  c.learn_every_steps = 250;
  c.batch_transitions = 60;
  c.min_replay_sequences = 10;
  c.checkpoint_every = 1;
  c.final_eval_runs = 1;
  c.final_eval_cycles = {"artemis_urban"};
  c.gate.critic_loss_threshold = 1e9;
  c.gate.min_updates = 0;  // switch the residual on at the first update
  c.mpo.hidden_sizes = {16};
  c.mpo.num_samples = 4;
  c.seed = 5;
  c.publish_every_updates = 2;
  return c;
}

std::string OutDir() {
  auto d =
      std::filesystem::path(::testing::TempDir()) /
      (std::string("publish_") + ::testing::UnitTest::GetInstance()->current_test_info()->name() +
       "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(d);
  return d.string();
}

std::unique_ptr<actor::PolicyClient> Client(const PolicyServer& server) {
  auto c =
      actor::PolicyClient::Create({.server_address = server.address(), .vehicle_id = "truck-1"});
  EXPECT_TRUE(c.ok()) << c.status();
  return c.ok() ? std::move(*c) : nullptr;
}

// Versions 1..n are held, in order, and the client fetches and verifies each one.
void ExpectVerifiedVersions(PolicyStore& store, actor::PolicyClient& client, uint64_t n) {
  auto list = store.List();
  ASSERT_EQ(list.size(), n);
  for (uint64_t v = 1; v <= n; ++v) {
    EXPECT_EQ(list[v - 1]->version, v);
    auto got = client.Fetch(v);
    ASSERT_TRUE(got.ok()) << "version " << v << ": " << got.status();
    EXPECT_EQ(got->version, v);
    EXPECT_EQ(got->policy.kind, policy::AgentKind::kRpl);
    EXPECT_EQ(got->weights_sha256, list[v - 1]->weights_sha256);
  }
}

TEST(TrainPublishTest, PublishesVersionsWhileTrainingAndContinuesAfterResume) {
  const std::string out = OutDir();
  uint64_t after_first = 0;
  {
    auto store = PolicyStore::Open({.directory = PolicyVersionsDir(out)});
    ASSERT_TRUE(store.ok()) << store.status();
    auto server = PolicyServer::Start(store->get(), {});
    ASSERT_TRUE(server.ok()) << server.status();
    auto client = Client(**server);
    ASSERT_NE(client, nullptr);
    int64_t updates = 0;
    uint64_t seen = 0;
    ASSERT_TRUE(RunTraining(Tiny(1), out, false,
                            [&](const CurveRow& r) {
                              updates = r.updates;
                              // While training: the vehicle sees a newer version.
                              auto u = client->CheckForUpdate(seen);
                              ASSERT_TRUE(u.ok()) << u.status();
                              EXPECT_GT(*u, seen);
                              seen = *u;
                            },
                            {.store = store->get()})
                    .ok());
    ASSERT_GT(updates, 0);
    // Every 2 updates, and once after the cycle's evaluation.
    after_first = static_cast<uint64_t>(updates / 2 + 1);
    EXPECT_EQ((*store)->latest_version(), after_first);
    EXPECT_EQ(seen, after_first);
    ExpectVerifiedVersions(**store, *client, after_first);
    // The last version is the evaluated policy that policy.rplw holds.
    auto latest = client->FetchLatest();
    ASSERT_TRUE(latest.ok()) << latest.status();
    auto file = LoadAgentPolicy(out + "/policy.rplw");
    ASSERT_TRUE(file.ok()) << file.status();
    EXPECT_EQ(latest->policy.residual_active, file->residual_active);
    EXPECT_EQ(latest->policy.actor.layer_sizes(), file->actor.layer_sizes());
    (*server)->Shutdown();
  }
  ASSERT_TRUE(std::filesystem::exists(out + "/policy_versions/" + PolicyVersionFileName(1)));

  // Resume with one more cycle; the loop opens the store itself and numbers on.
  int64_t updates = 0;
  ASSERT_TRUE(
      RunTraining(Tiny(2), out, true, [&](const CurveRow& r) { updates = r.updates; }).ok());
  auto store = PolicyStore::Open({.directory = PolicyVersionsDir(out)});
  ASSERT_TRUE(store.ok()) << store.status();
  EXPECT_EQ((*store)->latest_version(), static_cast<uint64_t>(updates / 2 + 2));
  EXPECT_GT((*store)->latest_version(), after_first);
  auto server = PolicyServer::Start(store->get(), {});
  ASSERT_TRUE(server.ok()) << server.status();
  auto client = Client(**server);
  ASSERT_NE(client, nullptr);
  ExpectVerifiedVersions(**store, *client, (*store)->latest_version());
  (*server)->Shutdown();
}

TEST(TrainPublishTest, BurnInVersionsCarryTheResidualOff) {
  const std::string out = OutDir();
  TrainConfig c = Tiny(1);
  c.gate.critic_loss_threshold = 1e-30;  // never reached: the source alone
  c.publish_every_updates = 1;
  ASSERT_TRUE(RunTraining(c, out, false, nullptr).ok());
  auto store = PolicyStore::Open({.directory = PolicyVersionsDir(out)});
  ASSERT_TRUE(store.ok()) << store.status();
  ASSERT_GE((*store)->latest_version(), 2u);
  for (const auto& p : (*store)->List()) {
    auto verified = actor::VerifyPolicyVersion([&] {
      rpl::v1::PolicyVersion m;
      ToProto(*p, true, &m);
      return m;
    }());
    ASSERT_TRUE(verified.ok()) << verified.status();
    EXPECT_FALSE(verified->policy.residual_active) << "version " << p->version;
  }
}

TEST(TrainPublishTest, OffByDefaultWritesNoVersions) {
  const std::string out = OutDir();
  TrainConfig c = Tiny(1);
  c.publish_every_updates = 0;
  ASSERT_TRUE(RunTraining(c, out, false, nullptr).ok());
  EXPECT_FALSE(std::filesystem::exists(PolicyVersionsDir(out)));
}

TEST(TrainPublishTest, NegativePublishPeriodIsAnError) {
  TrainConfig c = Tiny(1);
  c.publish_every_updates = -1;
  absl::Status s = c.Validate();
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("publish_every_updates"), std::string::npos) << s;
}

TEST(TrainPublishTest, ConfigFileSetsThePublishPeriod) {
  const std::string dir = OutDir();
  std::filesystem::create_directories(dir);
  const std::string path = dir + "/train.yaml";
  {
    std::ofstream f(path);
    f << "cycles: 3\npublish_every_updates: 7\n";
  }
  auto c = LoadTrainConfig(path);
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->publish_every_updates, 7);
  EXPECT_EQ(TrainConfig().publish_every_updates, 0);
}

}  // namespace
}  // namespace rpl::learner
