#include "common/logged_process.h"

#include <signal.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl {
namespace {

using ::testing::HasSubstr;

std::filesystem::path LogDir() {
  const auto d = std::filesystem::path(::testing::TempDir()) /
                 (std::string("logged_process_") +
                  ::testing::UnitTest::GetInstance()->current_test_info()->name() + "_" +
                  std::to_string(::getpid()));
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

// A child announces its address on stdout, runs until stopped, and its stderr lands in its log.
TEST(LoggedProcessTest, ReadsTheAnnouncementAndStopsTheChild) {
  const auto dir = LogDir();
  LoggedProcess p("svc", dir);
  ASSERT_TRUE(p.Spawn({"/bin/sh", "-c",
                       "echo starting; echo 'listening on 127.0.0.1:4711'; echo oops >&2; "
                       "exec sleep 60"})
                  .ok());
  auto address = p.WaitForLine("listening on ", absl::Seconds(60));
  ASSERT_TRUE(address.ok()) << address.status();
  EXPECT_EQ(*address, "127.0.0.1:4711");
  EXPECT_TRUE(p.Alive());
  EXPECT_EQ(p.ExitCode(), -1);
  EXPECT_EQ(p.DescribeExit(), "running");
  EXPECT_EQ(p.Stop(SIGTERM, absl::Seconds(60)), 128 + SIGTERM);
  EXPECT_FALSE(p.Alive());
  EXPECT_EQ(p.DescribeExit(), "signal 15");
  std::ifstream err(p.err_path());
  std::string line;
  ASSERT_TRUE(std::getline(err, line));
  EXPECT_EQ(line, "oops");
}

// A child that exits before it announces: the error names the exit and its last stderr lines.
TEST(LoggedProcessTest, AnExitBeforeTheLineNamesTheExitAndTheLog) {
  const auto dir = LogDir();
  LoggedProcess p("broken", dir);
  ASSERT_TRUE(p.Spawn({"/bin/sh", "-c", "echo 'config.yaml:3: bad key' >&2; exit 2"}).ok());
  auto line = p.WaitForLine("listening on ", absl::Seconds(60));
  ASSERT_FALSE(line.ok());
  EXPECT_EQ(line.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_THAT(std::string(line.status().message()),
              HasSubstr("broken exited (exit code 2) before printing 'listening on '"));
  EXPECT_THAT(std::string(line.status().message()), HasSubstr("config.yaml:3: bad key"));
  EXPECT_EQ(p.ExitCode(), 2);
}

// A program that cannot be executed exits 127; a child that ignores the polite signal is killed
// at the deadline; a line that is not printed in time is DeadlineExceeded.
TEST(LoggedProcessTest, AMissingBinaryExits127AndAStubbornChildIsKilled) {
  const auto dir = LogDir();
  LoggedProcess missing("missing", dir);
  ASSERT_TRUE(missing.Spawn({(dir / "no-such-binary").string()}).ok());
  EXPECT_FALSE(missing.WaitForLine("x", absl::Seconds(60)).ok());
  EXPECT_EQ(missing.ExitCode(), 127);

  LoggedProcess stubborn("stubborn", dir);
  ASSERT_TRUE(
      stubborn.Spawn({"/bin/sh", "-c", "trap '' TERM; echo up; while :; do sleep 1; done"}).ok());
  ASSERT_TRUE(stubborn.WaitForLine("up", absl::Seconds(60)).ok());
  auto never = stubborn.WaitForLine("ready", absl::Milliseconds(200));
  EXPECT_EQ(never.status().code(), absl::StatusCode::kDeadlineExceeded);
  EXPECT_EQ(stubborn.Stop(SIGTERM, absl::Milliseconds(300)), 128 + SIGKILL);
  EXPECT_FALSE(stubborn.Alive());
}

}  // namespace
}  // namespace rpl
