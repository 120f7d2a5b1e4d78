#include "replay/selectors.h"

#include <random>
#include <set>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl::replay {
namespace {

TEST(UniformIndexTest, StaysInRangeAndHitsEveryValue) {
  std::mt19937_64 rng(1);
  std::vector<int> counts(7, 0);
  for (int i = 0; i < 7000; ++i) {
    const uint64_t x = UniformIndex(&rng, 7);
    ASSERT_LT(x, 7u);
    ++counts[x];
  }
  for (int c : counts) EXPECT_GT(c, 800);
  EXPECT_EQ(UniformIndex(&rng, 1), 0u);
}

TEST(UniformSelectorTest, RejectsDuplicateInsertAndUnknownDelete) {
  UniformSelector selector;
  ASSERT_TRUE(selector.Insert(5).ok());
  EXPECT_EQ(selector.Insert(5).code(), absl::StatusCode::kAlreadyExists);
  EXPECT_EQ(selector.Delete(6).code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(selector.size(), 1);
}

TEST(UniformSelectorTest, SampleFromEmptyIsFailedPrecondition) {
  UniformSelector selector;
  std::mt19937_64 rng(0);
  EXPECT_EQ(selector.Sample(&rng).status().code(), absl::StatusCode::kFailedPrecondition);
}

TEST(UniformSelectorTest, NeverSamplesDeletedKeysAndCoversTheRest) {
  UniformSelector selector;
  for (uint64_t k = 1; k <= 10; ++k) ASSERT_TRUE(selector.Insert(k).ok());
  ASSERT_TRUE(selector.Delete(1).ok());
  ASSERT_TRUE(selector.Delete(5).ok());
  ASSERT_TRUE(selector.Delete(10).ok());
  std::mt19937_64 rng(3);
  std::set<uint64_t> seen;
  for (int i = 0; i < 1000; ++i) {
    absl::StatusOr<uint64_t> key = selector.Sample(&rng);
    ASSERT_TRUE(key.ok());
    seen.insert(*key);
  }
  EXPECT_EQ(seen, (std::set<uint64_t>{2, 3, 4, 6, 7, 8, 9}));
}

TEST(FifoSelectorTest, SamplesTheOldestKeyFirst) {
  FifoSelector selector;
  std::mt19937_64 rng(0);
  for (uint64_t k : {30, 10, 20}) ASSERT_TRUE(selector.Insert(k).ok());
  EXPECT_EQ(*selector.Sample(&rng), 30u);
  EXPECT_EQ(*selector.Sample(&rng), 30u);  // sampling does not remove
  ASSERT_TRUE(selector.Delete(30).ok());
  EXPECT_EQ(*selector.Sample(&rng), 10u);
  ASSERT_TRUE(selector.Delete(20).ok());  // deleting from the middle keeps the order
  EXPECT_EQ(*selector.Sample(&rng), 10u);
  ASSERT_TRUE(selector.Delete(10).ok());
  EXPECT_EQ(selector.Sample(&rng).status().code(), absl::StatusCode::kFailedPrecondition);
}

TEST(FifoSelectorTest, ReinsertedKeyBecomesTheNewest) {
  FifoSelector selector;
  std::mt19937_64 rng(0);
  ASSERT_TRUE(selector.Insert(1).ok());
  ASSERT_TRUE(selector.Insert(2).ok());
  EXPECT_EQ(selector.Insert(1).code(), absl::StatusCode::kAlreadyExists);
  ASSERT_TRUE(selector.Delete(1).ok());
  ASSERT_TRUE(selector.Insert(1).ok());
  EXPECT_EQ(*selector.Sample(&rng), 2u);
  selector.Clear();
  EXPECT_EQ(selector.size(), 0);
}

TEST(ItemSelectorTest, BothStrategiesWorkBehindTheInterface) {
  std::vector<std::unique_ptr<ItemSelector>> selectors;
  selectors.push_back(std::make_unique<UniformSelector>());
  selectors.push_back(std::make_unique<FifoSelector>());
  std::mt19937_64 rng(0);
  for (auto& selector : selectors) {
    ASSERT_TRUE(selector->Insert(42).ok());
    EXPECT_EQ(*selector->Sample(&rng), 42u);
    EXPECT_EQ(selector->size(), 1);
  }
}

}  // namespace
}  // namespace rpl::replay
