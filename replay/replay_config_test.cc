#include "replay/replay_config.h"

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl::replay {
namespace {

using ::testing::HasSubstr;

std::string WriteConfig(const std::string& name, const std::string& text) {
  const std::string path = (std::filesystem::path(::testing::TempDir()) /
                            (name + "_" + std::to_string(::getpid()) + ".yaml"))
                               .string();
  std::ofstream(path) << text;
  return path;
}

TEST(ReplayConfigTest, TheShippedConfigLoads) {
  auto c = LoadReplayConfig(RPL_SOURCE_DIR "/deploy/config/replay.yaml");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_TRUE(c->Validate().ok());
  EXPECT_THAT(ReplayConfigSummary(*c), HasSubstr("DDS domain"));
}

TEST(ReplayConfigTest, ValidateNamesTheDottedField) {
  ReplayConfig c;
  EXPECT_TRUE(c.Validate().ok());
  c.domain_id = 231;
  EXPECT_EQ(c.Validate().message(), "dds.domain_id: 231 is outside 0..230");
  c = ReplayConfig();
  c.fsync = "sometimes";
  EXPECT_THAT(std::string(c.Validate().message()), HasSubstr("durability.fsync: 'sometimes'"));
  c = ReplayConfig();
  c.samples_per_insert = 4;
  c.error_buffer = 1;
  EXPECT_THAT(std::string(c.Validate().message()), HasSubstr("rate_limiter.error_buffer: 1"));
}

TEST(ReplayConfigTest, TheLoaderPointsAtTheFileAndLine) {
  const std::string path =
      WriteConfig("replay_bad", "listen_address: 127.0.0.1:0\ndds:\n  domain_id: 300\n");
  auto c = LoadReplayConfig(path);
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(c.status().message(), path + ":3: dds.domain_id: 300 is outside 0..230");
  const std::string typo = WriteConfig("replay_typo", "table:\n  max_sise: 10\n");
  c = LoadReplayConfig(typo);
  ASSERT_FALSE(c.ok());
  EXPECT_THAT(std::string(c.status().message()), HasSubstr("table.max_sise"));
  EXPECT_EQ(LoadReplayConfig("/nonexistent/replay.yaml").status().code(),
            absl::StatusCode::kNotFound);
  std::filesystem::remove(path);
  std::filesystem::remove(typo);
}

}  // namespace
}  // namespace rpl::replay
