#include "learner/policy_store.h"

#include <filesystem>
#include <fstream>
#include <thread>

#include "common/sha256.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "policy/weights.h"

namespace rpl::learner {
namespace {

using ::testing::HasSubstr;
namespace fs = std::filesystem;

AgentPolicy SmallPolicy(uint64_t seed = 1, policy::AgentKind kind = policy::AgentKind::kRpl) {
  AgentPolicy p;
  p.kind = kind;
  p.actor =
      *policy::Mlp::Create({policy::ObservationSize(kind), 8, policy::kHeadSize}, {.seed = seed});
  return p;
}

std::string TempDir() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  auto dir = fs::path(::testing::TempDir()) / (std::string("policy_store_") + info->name());
  fs::remove_all(dir);
  return dir.string();
}

TEST(PolicyStoreTest, PublishNumbersVersionsFromOneAndHashesTheBytes) {
  auto store = PolicyStore::Open({});
  ASSERT_TRUE(store.ok()) << store.status();
  EXPECT_EQ((*store)->Latest(), nullptr);
  EXPECT_EQ((*store)->latest_version(), 0u);
  auto v1 = (*store)->Publish(SmallPolicy(1));
  ASSERT_TRUE(v1.ok()) << v1.status();
  auto v2 = (*store)->Publish(SmallPolicy(2));
  ASSERT_TRUE(v2.ok()) << v2.status();
  EXPECT_EQ((*v1)->version, 1u);
  EXPECT_EQ((*v2)->version, 2u);
  EXPECT_EQ((*store)->Latest(), *v2);
  EXPECT_EQ((*v2)->weights_sha256, Sha256Hex((*v2)->weights));
  EXPECT_EQ((*v2)->weights_sha256.size(), 64u);
  EXPECT_EQ((*v2)->layer_sizes, (std::vector<int64_t>{6, 8, 5}));
  EXPECT_GT((*v2)->create_time_unix_ms, 0);
  // The bytes are a policy file holding its own version number.
  auto w = policy::ParseWeights((*v2)->weights);
  ASSERT_TRUE(w.ok()) << w.status();
  EXPECT_EQ(w->version, 2u);
  auto back = PolicyFromWeights(*w);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->actor.layer_sizes(), (std::vector<int64_t>{6, 8, 5}));
  EXPECT_EQ((*store)->List().size(), 2u);
  EXPECT_THAT((*store)->Get(3).status().message(), HasSubstr("version 3 is not published"));
}

TEST(PolicyStoreTest, PublishBytesRejectsWhatIsNotAPolicyFile) {
  auto store = *PolicyStore::Open({});
  auto bad = store->PublishBytes("not a policy", "upload");
  EXPECT_FALSE(bad.ok());
  EXPECT_THAT(bad.status().message(), HasSubstr("upload"));
  auto good = store->PublishBytes(*policy::SerializeWeights(PolicyToWeights(SmallPolicy(), 77)));
  ASSERT_TRUE(good.ok()) << good.status();
  EXPECT_EQ((*good)->version, 1u);  // the store's number, not the file's
  EXPECT_EQ(policy::ParseWeights((*good)->weights)->version, 1u);
}

TEST(PolicyStoreTest, VersionsContinueAfterARestartFromDisk) {
  const std::string dir = TempDir();
  {
    auto store = *PolicyStore::Open({.directory = dir});
    ASSERT_TRUE(store->Publish(SmallPolicy(1)).ok());
    ASSERT_TRUE(store->Publish(SmallPolicy(2)).ok());
  }
  EXPECT_TRUE(fs::exists(fs::path(dir) / "policy_v00000002.rplw"));
  std::string v2_bytes;
  {
    auto store = *PolicyStore::Open({.directory = dir});
    EXPECT_TRUE(store->load_errors().empty());
    ASSERT_EQ(store->List().size(), 2u);
    v2_bytes = store->Latest()->weights;
    auto v3 = store->Publish(SmallPolicy(3));
    ASSERT_TRUE(v3.ok()) << v3.status();
    EXPECT_EQ((*v3)->version, 3u);
  }
  auto store = *PolicyStore::Open({.directory = dir});
  EXPECT_EQ(store->latest_version(), 3u);
  EXPECT_EQ((*store->Get(2))->weights, v2_bytes);
  EXPECT_EQ((*store->Get(2))->weights_sha256, Sha256Hex(v2_bytes));
}

TEST(PolicyStoreTest, ACorruptFileIsSkippedWithAnErrorNamingItAndItsNumberIsNotReused) {
  const std::string dir = TempDir();
  {
    auto store = *PolicyStore::Open({.directory = dir});
    ASSERT_TRUE(store->Publish(SmallPolicy(1)).ok());
    ASSERT_TRUE(store->Publish(SmallPolicy(2)).ok());
  }
  const std::string bad = (fs::path(dir) / "policy_v00000002.rplw").string();
  {
    std::fstream f(bad, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(40);
    f.put('\x7f');
  }
  auto store = PolicyStore::Open({.directory = dir});
  ASSERT_TRUE(store.ok()) << store.status();
  ASSERT_EQ((*store)->load_errors().size(), 1u);
  EXPECT_THAT((*store)->load_errors()[0], HasSubstr(bad));
  EXPECT_EQ((*store)->latest_version(), 1u);
  auto v3 = (*store)->Publish(SmallPolicy(3));
  ASSERT_TRUE(v3.ok());
  EXPECT_EQ((*v3)->version, 3u);
}

TEST(PolicyStoreTest, WaitForNewerWakesOnPublishAndReturnsOnTimeout) {
  auto store = *PolicyStore::Open({});
  EXPECT_TRUE(store->WaitForNewer(0, absl::Now() + absl::Milliseconds(20)).empty());
  std::thread publisher([&] {
    absl::SleepFor(absl::Milliseconds(50));
    ASSERT_TRUE(store->Publish(SmallPolicy()).ok());
  });
  const absl::Time start = absl::Now();
  auto got = store->WaitForNewer(0, absl::Now() + absl::Seconds(5));
  publisher.join();
  ASSERT_EQ(got.size(), 1u);
  EXPECT_EQ(got[0]->version, 1u);
  EXPECT_LT(absl::Now() - start, absl::Seconds(2));
}

TEST(PolicyStoreTest, CloseWakesWaitersAndStopsPublishing) {
  auto store = *PolicyStore::Open({});
  std::thread closer([&] {
    absl::SleepFor(absl::Milliseconds(50));
    store->Close();
  });
  const absl::Time start = absl::Now();
  EXPECT_TRUE(store->WaitForNewer(0, absl::Now() + absl::Seconds(5)).empty());
  closer.join();
  EXPECT_LT(absl::Now() - start, absl::Seconds(2));
  EXPECT_TRUE(absl::IsFailedPrecondition(store->Publish(SmallPolicy()).status()));
}

}  // namespace
}  // namespace rpl::learner
