// ReplaceDirectoryAtomically under a crash after each of its steps: a child process is killed
// (SIGKILL, no cleanup) right after the step, and the directory must then hold the old complete
// set or the new complete set, and RecoverDirectory must leave only that set.
#include "common/atomic_dir.h"

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>
#include <string>

#include "absl/strings/str_cat.h"
#include "common/atomic_file.h"
#include "gtest/gtest.h"

namespace rpl {
namespace {

namespace fs = std::filesystem;
using Files = std::map<std::string, std::string>;

// The regular files of `dir` with their contents.
Files Read(const fs::path& dir) {
  Files f;
  for (const auto& e : fs::directory_iterator(dir)) {
    std::ifstream in(e.path(), std::ios::binary);
    std::stringstream ss;
    ss << in.rdbuf();
    f[e.path().filename().string()] = ss.str();
  }
  return f;
}

// Writes `files` into `dir`, one after the other.
absl::Status WriteAll(const std::string& dir, const Files& files) {
  for (const auto& [name, bytes] : files) {
    if (absl::Status s = WriteFileAtomically(dir + "/" + name, bytes); !s.ok()) return s;
  }
  return absl::OkStatus();
}

const Files kOld = {{"a.bin", "old a, 10 updates"}, {"b.txt", "updates 10\n"}};
const Files kNew = {{"a.bin", "new a, 20 updates"}, {"b.txt", "updates 20\n"}, {"c", "more"}};

class AtomicDirTest : public ::testing::TestWithParam<bool> {
 protected:
  void SetUp() override {
    std::string name = ::testing::UnitTest::GetInstance()->current_test_info()->name();
    for (char& c : name) {
      if (c == '/') c = '_';
    }
    root_ = fs::path(::testing::TempDir()) / absl::StrCat("rpl_atomic_dir_", getpid(), "_", name);
    fs::remove_all(root_);
    fs::create_directories(root_);
    dir_ = (root_ / "checkpoint").string();
  }
  void TearDown() override { fs::remove_all(root_); }

  // Runs the replacement of dir_ by kNew in a child killed right after `crash_at` (or, with
  // mid_write, halfway through writing the set); returns whether the child was killed.
  bool RunAndKill(std::optional<ReplaceStep> crash_at, bool mid_write = false) {
    const pid_t pid = fork();
    if (pid == 0) {
      ReplaceDirectoryOptions o;
      o.no_exchange = GetParam();
      o.after_step = [&](ReplaceStep s) {
        if (crash_at && s == *crash_at) ::raise(SIGKILL);
      };
      absl::Status s = ReplaceDirectoryAtomically(
          dir_,
          [&](const std::string& staging) -> absl::Status {
            if (mid_write) {
              // The crash of the bug report: some files of the set written, not all.
              (void)WriteFileAtomically(staging + "/a.bin", kNew.at("a.bin"));
              ::raise(SIGKILL);
            }
            return WriteAll(staging, kNew);
          },
          o);
      ::_exit(s.ok() ? 0 : 1);
    }
    int status = 0;
    ::waitpid(pid, &status, 0);
    return WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL;
  }

  fs::path root_;
  std::string dir_;
};

TEST_P(AtomicDirTest, ACrashAfterEachStepLeavesTheOldOrTheNewCompleteSet) {
  struct Case {
    std::optional<ReplaceStep> step;
    bool mid_write;
    bool expect_new;
  };
  const Case cases[] = {
      {std::nullopt, true, false},
      {ReplaceStep::kStagingCreated, false, false},
      {ReplaceStep::kStagingWritten, false, false},
      {ReplaceStep::kStagingSynced, false, false},
      {ReplaceStep::kSwapped, false, true},
      {ReplaceStep::kOldRemoved, false, true},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(absl::StrCat("crash after step ", c.step ? static_cast<int>(*c.step) : -1,
                              c.mid_write ? " (mid write)" : ""));
    fs::remove_all(root_);
    fs::create_directories(root_);
    ASSERT_TRUE(ReplaceDirectoryAtomically(dir_, [&](const std::string& d) {
                  return WriteAll(d, kOld);
                }).ok());
    ASSERT_EQ(Read(dir_), kOld);
    ASSERT_TRUE(RunAndKill(c.step, c.mid_write));
    // At the instant of the crash: one complete set (or, between the fallback's two renames, the
    // old set under checkpoint.old, which RecoverDirectory puts back).
    auto recovered = RecoverDirectory(dir_);
    ASSERT_TRUE(recovered.ok()) << recovered.status();
    EXPECT_EQ(Read(dir_), c.expect_new ? kNew : kOld);
    EXPECT_FALSE(fs::exists(StagingDirectory(dir_)));
    EXPECT_FALSE(fs::exists(dir_ + ".old"));
    const bool leftover = c.step != ReplaceStep::kOldRemoved;
    EXPECT_EQ(recovered->empty(), !leftover) << *recovered;
    if (leftover) {
      // After the fallback's swap the old set waits in checkpoint.old, else in checkpoint.next.
      const bool in_old = GetParam() && c.step == ReplaceStep::kSwapped;
      EXPECT_NE(recovered->find(in_old ? dir_ + ".old" : StagingDirectory(dir_)), std::string::npos)
          << *recovered;
    }
    // And the next replacement works from there.
    ASSERT_TRUE(ReplaceDirectoryAtomically(dir_, [&](const std::string& d) {
                  return WriteAll(d, kNew);
                }).ok());
    EXPECT_EQ(Read(dir_), kNew);
  }
}

TEST_P(AtomicDirTest, FirstReplacementInterruptedLeavesNothing) {
  ASSERT_TRUE(RunAndKill(ReplaceStep::kStagingSynced));
  EXPECT_FALSE(fs::exists(dir_));
  EXPECT_TRUE(fs::exists(StagingDirectory(dir_)));
  auto recovered = RecoverDirectory(dir_);
  ASSERT_TRUE(recovered.ok());
  EXPECT_FALSE(fs::exists(dir_));
  EXPECT_FALSE(fs::exists(StagingDirectory(dir_)));
  EXPECT_FALSE(RunAndKill(std::nullopt));  // no crash step: runs to the end
  EXPECT_EQ(Read(dir_), kNew);
}

TEST_P(AtomicDirTest, BetweenTheFallbacksRenamesTheOldSetIsPutBack) {
  // The fallback's window: checkpoint gone, checkpoint.old complete, checkpoint.next complete.
  fs::create_directories(dir_ + ".old");
  ASSERT_TRUE(WriteAll(dir_ + ".old", kOld).ok());
  fs::create_directories(StagingDirectory(dir_));
  ASSERT_TRUE(WriteAll(StagingDirectory(dir_), kNew).ok());
  auto recovered = RecoverDirectory(dir_);
  ASSERT_TRUE(recovered.ok()) << recovered.status();
  EXPECT_EQ(Read(dir_), kOld);
  EXPECT_NE(recovered->find("renamed"), std::string::npos) << *recovered;
  EXPECT_FALSE(fs::exists(StagingDirectory(dir_)));
  EXPECT_FALSE(fs::exists(dir_ + ".old"));
}

TEST_P(AtomicDirTest, AFailedWriteLeavesTheOldSetAndNoStaging) {
  ASSERT_TRUE(ReplaceDirectoryAtomically(dir_, [&](const std::string& d) {
                return WriteAll(d, kOld);
              }).ok());
  absl::Status s = ReplaceDirectoryAtomically(dir_, [&](const std::string& d) -> absl::Status {
    (void)WriteAll(d, kNew);
    return absl::InternalError("disk full");
  });
  EXPECT_EQ(s.message(), "disk full");
  EXPECT_EQ(Read(dir_), kOld);
  EXPECT_FALSE(fs::exists(StagingDirectory(dir_)));
}

INSTANTIATE_TEST_SUITE_P(ExchangeAndRenameFallback, AtomicDirTest, ::testing::Bool(),
                         [](const ::testing::TestParamInfo<bool>& p) {
                           return p.param ? std::string("Fallback") : std::string("Exchange");
                         });

}  // namespace
}  // namespace rpl
