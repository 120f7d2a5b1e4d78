#include "actor/policy_state.h"

#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "common/sha256.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl::actor {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

std::string ReadFile(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}
void WriteFile(const fs::path& p, const std::string& bytes) {
  std::ofstream(p, std::ios::binary | std::ios::trunc) << bytes;
}

// A message as a learner sends it (the bytes need not be a policy file here: the state file
// checks its own structure only).
rpl::v1::PolicyVersion Message(uint64_t version, const std::string& weights) {
  rpl::v1::PolicyVersion m;
  m.set_version(version);
  m.set_create_time_unix_ms(1700000000000 + static_cast<int64_t>(version));
  m.set_agent_kind(rpl::v1::AGENT_KIND_RPL);
  m.add_layer_sizes(6);
  m.add_layer_sizes(5);
  m.set_weights(weights);
  m.set_weights_sha256(Sha256Hex(weights));
  m.set_weights_size_bytes(weights.size());
  m.set_residual_active(true);
  m.set_signature(std::string(64, 's'));
  m.set_signing_key_id("0123456789abcdef");
  return m;
}

class PolicyStateTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(::testing::TempDir()) /
           ("rpl_policy_state_" + std::to_string(getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string dir() const { return (dir_ / "state").string(); }
  fs::path dir_;
};

TEST_F(PolicyStateTest, AMissingDirectoryIsCreatedAndHoldsNothing) {
  ASSERT_TRUE(PrepareStateDir(dir()).ok());
  EXPECT_TRUE(fs::is_directory(dir()));
  StoredPolicyState s = LoadPolicyState(dir());
  EXPECT_FALSE(s.found);
  EXPECT_TRUE(s.problem.ok());
}

TEST_F(PolicyStateTest, AFileInPlaceOfTheDirectoryIsRefusedByName) {
  fs::create_directories(dir_);
  WriteFile(dir(), "x");
  absl::Status s = PrepareStateDir(dir());
  EXPECT_EQ(s.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(s.message(), HasSubstr(dir() + ": exists and is not a directory"));
}

TEST_F(PolicyStateTest, RoundTripsTheMessageExactlyAndReplacesTheLastOne) {
  ASSERT_TRUE(PrepareStateDir(dir()).ok());
  const rpl::v1::PolicyVersion m4 = Message(4, std::string(1000, '\4'));
  ASSERT_TRUE(SavePolicyState(dir(), Message(3, "three")).ok());
  ASSERT_TRUE(SavePolicyState(dir(), m4).ok());
  StoredPolicyState s = LoadPolicyState(dir());
  ASSERT_TRUE(s.found);
  ASSERT_TRUE(s.problem.ok()) << s.problem;
  EXPECT_TRUE(s.header_ok);
  EXPECT_EQ(s.version, 4u);
  EXPECT_EQ(s.weights_sha256, m4.weights_sha256());
  ASSERT_TRUE(s.message.has_value());
  EXPECT_EQ(s.message->SerializeAsString(), m4.SerializeAsString());
  // Only the last version is kept, and no temporary file is left.
  int files = 0;
  for (const auto& e : fs::directory_iterator(dir())) {
    (void)e;
    ++files;
  }
  EXPECT_EQ(files, 1);
}

TEST_F(PolicyStateTest, ADamagedMessageKeepsTheVersionNumberReadable) {
  ASSERT_TRUE(PrepareStateDir(dir()).ok());
  ASSERT_TRUE(SavePolicyState(dir(), Message(7, std::string(500, 'w'))).ok());
  const std::string file = PolicyStatePath(dir());
  const std::string good = ReadFile(file);

  std::string flipped = good;
  flipped[flipped.size() - 10] ^= 0x40;
  WriteFile(file, flipped);
  StoredPolicyState s = LoadPolicyState(dir());
  EXPECT_TRUE(s.found);
  EXPECT_TRUE(s.header_ok);
  EXPECT_EQ(s.version, 7u);
  EXPECT_FALSE(s.message.has_value());
  EXPECT_EQ(s.problem.code(), absl::StatusCode::kDataLoss);
  EXPECT_THAT(s.problem.message(),
              HasSubstr(file + ": the stored message of policy version 7 is damaged"));

  WriteFile(file, good.substr(0, good.size() - 1));
  s = LoadPolicyState(dir());
  EXPECT_EQ(s.version, 7u);
  EXPECT_FALSE(s.message.has_value());
  EXPECT_THAT(s.problem.message(), HasSubstr("truncated: the header says"));

  WriteFile(file, good + "x");
  s = LoadPolicyState(dir());
  EXPECT_EQ(s.version, 7u);
  EXPECT_THAT(s.problem.message(), HasSubstr("trailing bytes"));
}

TEST_F(PolicyStateTest, ADamagedHeaderTellsNothing) {
  ASSERT_TRUE(PrepareStateDir(dir()).ok());
  ASSERT_TRUE(SavePolicyState(dir(), Message(7, "weights")).ok());
  const std::string file = PolicyStatePath(dir());
  std::string bytes = ReadFile(file);
  bytes[bytes.find("version 7") + 8] = '9';  // "version 9": a higher number, unchecked
  WriteFile(file, bytes);
  StoredPolicyState s = LoadPolicyState(dir());
  EXPECT_TRUE(s.found);
  EXPECT_FALSE(s.header_ok);
  EXPECT_EQ(s.version, 0u);
  EXPECT_THAT(s.problem.message(), HasSubstr("the header is damaged"));

  for (const std::string& junk : {std::string(), std::string("hello\n"), std::string(100000, '\n'),
                                  std::string(100000, 'z')}) {
    WriteFile(file, junk);
    s = LoadPolicyState(dir());
    EXPECT_TRUE(s.found);
    EXPECT_FALSE(s.header_ok);
    EXPECT_FALSE(s.message.has_value());
    EXPECT_EQ(s.problem.code(), absl::StatusCode::kDataLoss);
    EXPECT_THAT(s.problem.message(), HasSubstr(file + ": not a policy state file"));
  }
}

// A writer killed with SIGKILL before its rename leaves the old state and a temporary file,
// which the next start removes.
TEST_F(PolicyStateTest, AWriterKilledMidWayLeavesTheOldState) {
  ASSERT_TRUE(PrepareStateDir(dir()).ok());
  ASSERT_TRUE(SavePolicyState(dir(), Message(2, "two")).ok());
  const std::string tmp = PolicyStatePath(dir()) + ".tmp.12345";
  WriteFile(tmp, "rpl-actor-policy-state 1\nversion 3\n");  // as a writer killed mid-write
  ASSERT_TRUE(PrepareStateDir(dir()).ok());
  EXPECT_FALSE(fs::exists(tmp));
  StoredPolicyState s = LoadPolicyState(dir());
  ASSERT_TRUE(s.problem.ok()) << s.problem;
  EXPECT_EQ(s.version, 2u);

  // A child process saving version 3 killed at a random moment: the state is 2 or 3, whole.
  for (int delay_us : {0, 50, 200, 1000}) {
    const pid_t pid = fork();
    if (pid == 0) {
      for (;;) (void)SavePolicyState(dir(), Message(3, std::string(200000, '3')));
    }
    usleep(delay_us);
    kill(pid, SIGKILL);
    waitpid(pid, nullptr, 0);
    ASSERT_TRUE(PrepareStateDir(dir()).ok());
    s = LoadPolicyState(dir());
    ASSERT_TRUE(s.problem.ok()) << s.problem;
    EXPECT_TRUE(s.version == 2 || s.version == 3) << s.version;
  }
}

TEST_F(PolicyStateTest, ADirectoryInPlaceOfTheFileIsAProblemNotACrash) {
  ASSERT_TRUE(PrepareStateDir(dir()).ok());
  fs::create_directories(PolicyStatePath(dir()));
  StoredPolicyState s = LoadPolicyState(dir());
  EXPECT_TRUE(s.found);
  EXPECT_FALSE(s.header_ok);
  EXPECT_EQ(s.problem.code(), absl::StatusCode::kDataLoss);
  EXPECT_THAT(s.problem.message(), HasSubstr(PolicyStatePath(dir())));
  absl::Status w = SavePolicyState(dir(), Message(1, "one"));
  EXPECT_FALSE(w.ok());
  EXPECT_THAT(w.message(), HasSubstr(PolicyStatePath(dir())));
}

TEST_F(PolicyStateTest, RefusesToRecordAnEmptyVersion) {
  ASSERT_TRUE(PrepareStateDir(dir()).ok());
  EXPECT_EQ(SavePolicyState(dir(), Message(0, "x")).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(SavePolicyState(dir(), Message(1, "")).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_FALSE(LoadPolicyState(dir()).found);
}

}  // namespace
}  // namespace rpl::actor
