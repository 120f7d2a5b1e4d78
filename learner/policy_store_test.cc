#include "learner/policy_store.h"

#include <filesystem>
#include <fstream>
#include <thread>

#include "common/policy_manifest.h"
#include "common/sha256.h"
#include "common/signing.h"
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
  p.actor = *policy::Mlp::Create(
      {policy::ObservationSize(kind, policy::ObservationMode::kPaper), 8, policy::kHeadSize},
      {.seed = seed});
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

std::shared_ptr<const SigningKey> NewKey() {
  return std::make_shared<const SigningKey>(*SigningKey::Generate());
}

bool Verifies(const SigningKey& key, const PublishedPolicy& p) {
  return key.public_key().Verify(CanonicalManifestBytes(p.manifest()), p.signature);
}

TEST(PolicyStoreTest, SignsEveryVersionAndReloadsOnlyThoseThatVerify) {
  const std::string dir = TempDir();
  auto key = NewKey();
  {
    auto store = *PolicyStore::Open({.directory = dir, .signing_key = key});
    for (uint64_t v = 1; v <= 4; ++v) {
      auto p = store->Publish(SmallPolicy(v));
      ASSERT_TRUE(p.ok()) << p.status();
      EXPECT_EQ((*p)->signing_key_id, key->key_id());
      EXPECT_EQ((*p)->signature.size(), kSignatureBytes);
      EXPECT_TRUE(Verifies(*key, **p));
    }
  }
  // The store reloads what it stored, signatures included.
  {
    auto store = *PolicyStore::Open({.directory = dir, .signing_key = key});
    EXPECT_TRUE(store->load_errors().empty()) << store->load_errors()[0];
    ASSERT_EQ(store->latest_version(), 4u);
    for (const auto& p : store->List()) EXPECT_TRUE(Verifies(*key, *p)) << p->version;
  }
  // Version 2's weights are replaced by another valid policy file of that number (a forgery
  // that parses), version 3's signature file is garbage, version 4's signature is of another
  // key.
  const std::string v2 = (fs::path(dir) / PolicyVersionFileName(2)).string();
  std::ofstream(v2, std::ios::binary | std::ios::trunc)
      << *policy::SerializeWeights(PolicyToWeights(SmallPolicy(7), 2));
  const std::string sig3 = (fs::path(dir) / PolicySignatureFileName(3)).string();
  std::ofstream(sig3) << "key_id abc\nsignature 00\n";
  auto other = NewKey();
  const std::string other_dir = dir + "_other";
  fs::remove_all(other_dir);
  {
    auto store = *PolicyStore::Open({.directory = other_dir, .signing_key = other});
    auto p = store->Publish(SmallPolicy(9));
    ASSERT_TRUE(p.ok());
  }
  fs::copy_file(fs::path(other_dir) / PolicySignatureFileName(1),
                fs::path(dir) / PolicySignatureFileName(4), fs::copy_options::overwrite_existing);
  auto store = *PolicyStore::Open({.directory = dir, .signing_key = key});
  ASSERT_EQ(store->load_errors().size(), 3u);
  EXPECT_THAT(store->load_errors()[0], HasSubstr(v2));
  EXPECT_THAT(store->load_errors()[0], HasSubstr("does not verify"));
  EXPECT_THAT(store->load_errors()[1], HasSubstr(sig3));
  EXPECT_THAT(store->load_errors()[2], HasSubstr(PolicyVersionFileName(4)));
  EXPECT_THAT(store->load_errors()[2], HasSubstr("signed by key " + other->key_id()));
  EXPECT_EQ(store->latest_version(), 1u);
  // The numbers are never handed out again, and nothing on disk was removed.
  auto v5 = store->Publish(SmallPolicy(5));
  ASSERT_TRUE(v5.ok());
  EXPECT_EQ((*v5)->version, 5u);
  EXPECT_TRUE(fs::exists(v2));
  // A store without a key keeps unsigned versions; a key then refuses them.
  const std::string plain = dir + "_plain";
  fs::remove_all(plain);
  { ASSERT_TRUE((*PolicyStore::Open({.directory = plain}))->Publish(SmallPolicy()).ok()); }
  auto signing = *PolicyStore::Open({.directory = plain, .signing_key = key});
  ASSERT_EQ(signing->load_errors().size(), 1u);
  EXPECT_THAT(signing->load_errors()[0], HasSubstr("unsigned"));
}

TEST(PolicyStoreTest, RollbackRepublishesOldWeightsUnderANewSignedNumber) {
  const std::string dir = TempDir();
  auto key = NewKey();
  std::string v1_sha;
  {
    auto store = *PolicyStore::Open({.directory = dir, .signing_key = key});
    auto v1 = store->Publish(SmallPolicy(1));
    ASSERT_TRUE(store->Publish(SmallPolicy(2)).ok());
    auto r = store->PublishRollback(1);
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_EQ((*r)->version, 3u);
    EXPECT_TRUE((*r)->rollback);
    EXPECT_EQ((*r)->rollback_to_version, 1u);
    EXPECT_TRUE(Verifies(*key, **r));
    // The same network as version 1.
    auto a = PolicyFromWeights(*policy::ParseWeights((*v1)->weights));
    auto b = PolicyFromWeights(*policy::ParseWeights((*r)->weights));
    ASSERT_TRUE(a.ok() && b.ok());
    EXPECT_EQ(a->actor.weights(0), b->actor.weights(0));
    // A rollback of the rollback names the original.
    auto rr = store->PublishRollback(3);
    ASSERT_TRUE(rr.ok());
    EXPECT_EQ((*rr)->rollback_to_version, 1u);
    EXPECT_TRUE(absl::IsNotFound(store->PublishRollback(9).status()));
    // Publishing a file never makes a rollback.
    auto plain = store->PublishBytes((*r)->weights);
    ASSERT_TRUE(plain.ok());
    EXPECT_FALSE((*plain)->rollback);
  }
  auto store = *PolicyStore::Open({.directory = dir, .signing_key = key});
  EXPECT_TRUE(store->load_errors().empty());
  auto r = store->Get(3);
  ASSERT_TRUE(r.ok());
  EXPECT_TRUE((*r)->rollback);
  EXPECT_EQ((*r)->rollback_to_version, 1u);
  EXPECT_TRUE(Verifies(*key, **r));
}

TEST(PolicyStoreTest, ADirectoryIsHeldByOneStoreAtATime) {
  const std::string dir = TempDir();
  auto first = PolicyStore::Open({.directory = dir});
  ASSERT_TRUE(first.ok());
  auto second = PolicyStore::Open({.directory = dir});
  EXPECT_TRUE(absl::IsFailedPrecondition(second.status())) << second.status();
  EXPECT_THAT(second.status().message(), HasSubstr("in use by another process"));
  first->reset();
  EXPECT_TRUE(PolicyStore::Open({.directory = dir}).ok());
}

}  // namespace
}  // namespace rpl::learner
