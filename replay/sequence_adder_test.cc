#include "replay/sequence_adder.h"

#include <vector>

#include "gtest/gtest.h"
#include "replay/step_layout.h"

namespace rpl::replay {
namespace {

TEST(SequenceAdderTest, ConsecutiveSequencesShareOneStep) {
  SequenceAdder adder(3, 2);
  Sequence out;
  std::vector<std::vector<float>> got;
  for (int t = 0; t < 7; ++t) {
    float step[2] = {static_cast<float>(t), 10.0f + t};
    if (adder.Add(step, &out)) {
      EXPECT_EQ(out.length, 3);
      EXPECT_EQ(out.width, 2);
      got.push_back(out.data);
    }
  }
  ASSERT_EQ(got.size(), 3u);  // steps 0-2, 2-4, 4-6
  EXPECT_EQ(got[0], (std::vector<float>{0, 10, 1, 11, 2, 12}));
  EXPECT_EQ(got[1], (std::vector<float>{2, 12, 3, 13, 4, 14}));
  EXPECT_EQ(got[2], (std::vector<float>{4, 14, 5, 15, 6, 16}));
  EXPECT_EQ(adder.pending_steps(), 1);
}

TEST(SequenceAdderTest, ClearStartsAfresh) {
  SequenceAdder adder(2, 1);
  Sequence out;
  float a = 1, b = 2, c = 3;
  EXPECT_FALSE(adder.Add(&a, &out));
  adder.Clear();
  EXPECT_FALSE(adder.Add(&b, &out));
  ASSERT_TRUE(adder.Add(&c, &out));
  EXPECT_EQ(out.data, (std::vector<float>{2, 3}));
}

TEST(StepLayoutTest, EncodesTheColumnsInOrder) {
  StepLayout layout{2};
  const double obs[2] = {0.5, -0.25};
  float row[7];
  EncodeStep(layout, obs, 0.3, 2, -1.5, 0.99, -0.7, row);
  EXPECT_EQ(layout.width(), 7);
  EXPECT_FLOAT_EQ(row[0], 0.5f);
  EXPECT_FLOAT_EQ(row[1], -0.25f);
  EXPECT_FLOAT_EQ(row[layout.torque()], 0.3f);
  EXPECT_FLOAT_EQ(row[layout.gear()], 2.0f);
  EXPECT_FLOAT_EQ(row[layout.reward()], -1.5f);
  EXPECT_FLOAT_EQ(row[layout.discount()], 0.99f);
  EXPECT_FLOAT_EQ(row[layout.log_prob()], -0.7f);
  EncodeFinalStep(layout, obs, 0.99, row);
  EXPECT_FLOAT_EQ(row[layout.torque()], 0.0f);
  EXPECT_FLOAT_EQ(row[layout.gear()], 1.0f);
  EXPECT_FLOAT_EQ(row[layout.reward()], 0.0f);
  EXPECT_FLOAT_EQ(row[layout.log_prob()], 0.0f);
}

}  // namespace
}  // namespace rpl::replay
