#include "cli/fleet_config.h"

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl::cli {
namespace {

using ::testing::HasSubstr;

std::string Write(const std::string& text) {
  const std::string path = (std::filesystem::path(::testing::TempDir()) /
                            ("fleet_config_" + std::to_string(::getpid()) + ".yaml"))
                               .string();
  std::ofstream(path, std::ios::trunc) << text;
  return path;
}

TEST(FleetConfigTest, ReadsTheFleetKeysAndKeepsTheSections) {
  auto c = LoadFleetConfig(Write("agent: rl\nobservation: paper\ndds:\n  domain_id: 7\n"
                                 "learner:\n  mpo:\n    num_critics: 2\nactor:\n  sim:\n"
                                 "    noise: true\nprometheus:\n  enabled: true\n"));
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->agent, "rl");
  EXPECT_EQ(c->observation, "paper");
  EXPECT_EQ(c->domain_id, 7);
  EXPECT_EQ(c->learner["mpo"]["num_critics"].as<int>(), 2);
  EXPECT_TRUE(c->actor["sim"]["noise"].as<bool>());
  EXPECT_TRUE(c->prometheus);
  auto defaults = LoadFleetConfig("");
  ASSERT_TRUE(defaults.ok());
  EXPECT_EQ(defaults->agent, "rpl");
  EXPECT_EQ(defaults->observation, "eco_assist");
}

TEST(FleetConfigTest, BadKeysAreNamedWithTheirLine) {
  for (auto [text, what] : std::vector<std::pair<std::string, std::string>>{
           {"agent: ppo\n", ":1: agent: 'ppo' is neither rpl nor rl"},
           {"agent: rpl\nlearner:\n  listen_address: x\n",
            ":3: learner.listen_address: is set by the fleet; remove it"},
           {"actor:\n  sim:\n    observation: paper\n", ":3: actor.sim.observation"},
           {"dds:\n  domain: 3\n", ":2: dds.domain: unknown key"},
           {"replay: 3\n", "replay: expected a mapping"}}) {
    auto c = LoadFleetConfig(Write(text));
    ASSERT_FALSE(c.ok()) << text;
    EXPECT_EQ(c.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(std::string(c.status().message()), HasSubstr(what)) << text;
  }
}

}  // namespace
}  // namespace rpl::cli
