// LearnerConfig: the shipped deploy/config/learner.yaml loads and states the defaults; the
// process-level tests (strictness through the binary, end to end) are in
// tests/learner_service_test.cc.
#include <filesystem>
#include <fstream>

#include "gtest/gtest.h"
#include "learner/learner_service.h"

namespace rpl::learner {
namespace {

TEST(LearnerConfigTest, DeployConfigLoadsAndStatesTheDefaults) {
  auto c = LoadLearnerConfig(std::string(RPL_SOURCE_DIR) + "/deploy/config/learner.yaml");
  ASSERT_TRUE(c.ok()) << c.status();
  LearnerConfig d;
  EXPECT_EQ(c->replay_address, "127.0.0.1:50051");
  EXPECT_EQ(c->agent, d.agent);
  EXPECT_EQ(c->listen_address, d.listen_address);
  EXPECT_EQ(c->metrics_address, d.metrics_address);
  EXPECT_EQ(c->out_dir, d.out_dir);
  EXPECT_EQ(c->batch_transitions, d.batch_transitions);
  EXPECT_EQ(c->sequence_length, d.sequence_length);
  EXPECT_EQ(c->publish_every_updates, d.publish_every_updates);
  EXPECT_EQ(c->checkpoint_every_updates, d.checkpoint_every_updates);
  EXPECT_EQ(c->max_updates, d.max_updates);
  EXPECT_EQ(c->gate.critic_loss_threshold, d.gate.critic_loss_threshold);
  EXPECT_EQ(c->gate.critic_loss_ema_rate, d.gate.critic_loss_ema_rate);
  EXPECT_EQ(c->seed, d.seed);
  EXPECT_EQ(c->mpo.hidden_sizes, d.mpo.hidden_sizes);
  EXPECT_EQ(c->mpo.num_samples, d.mpo.num_samples);
  EXPECT_EQ(c->mpo.policy.min_std, d.mpo.policy.min_std);
  EXPECT_EQ(c->controller.rpl_torque_scale_nm, d.controller.rpl_torque_scale_nm);
  // As rpl train draws them: 3072 transitions in sequences of 15.
  EXPECT_EQ(c->sequences_per_batch(), 205);
}

TEST(LearnerConfigTest, ValidateNamesTheField) {
  LearnerConfig c;
  EXPECT_NE(c.Validate().message().find("replay_address"), std::string::npos);
  c.replay_address = "127.0.0.1:1";
  EXPECT_TRUE(c.Validate().ok()) << c.Validate();
  c.sequence_length = 1;
  EXPECT_NE(c.Validate().message().find("sequence_length: 1 has to be >= 2"), std::string::npos)
      << c.Validate();
  c.sequence_length = 16;
  c.checkpoint_every_updates = 0;
  EXPECT_NE(c.Validate().message().find("checkpoint_every_updates"), std::string::npos);
  c.checkpoint_every_updates = 1;
  c.mpo.num_samples = 0;
  EXPECT_NE(c.Validate().message().find("mpo.num_samples"), std::string::npos) << c.Validate();
}

}  // namespace
}  // namespace rpl::learner
