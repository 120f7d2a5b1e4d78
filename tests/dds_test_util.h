// Helpers shared by the tests that talk over real Cyclone DDS on loopback.
#ifndef RPL_TESTS_DDS_TEST_UTIL_H_
#define RPL_TESTS_DDS_TEST_UTIL_H_

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>

#include "gtest/gtest.h"
#include "common/dds_loopback.h"

namespace rpl::testing_dds {

// Writes rpl::kLoopbackDdsConfig to TempDir()/PREFIX_PID.xml and points CYCLONEDDS_URI of this process
// (and the processes it starts) at it. Returns the file's path, for the caller to remove.
inline std::string UseLoopbackDdsConfig(const std::string& prefix) {
  const std::string path = (std::filesystem::path(::testing::TempDir()) /
                            (prefix + "_" + std::to_string(getpid()) + ".xml"))
                               .string();
  std::ofstream(path) << rpl::kLoopbackDdsConfig;
  setenv("CYCLONEDDS_URI", path.c_str(), 1);
  return path;
}

// A DDS domain id in 1..229 for the running test, distinct from every domain that another test
// process on this machine holds: the search starts at a hash of (salt, test name, process) and
// takes the first id whose lock file (/tmp/rpl_test_dds_domains/ID.lock) it can flock; the lock
// is held until this process exits, so tests running in parallel never share a domain (a hash
// alone collided: two tests' "a0-v0" vehicles in one domain).
inline int DomainIdForCurrentTest(const std::string& salt) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  const std::string name = salt + info->test_suite_name() + "." + info->name();
  const size_t h = std::hash<std::string>()(name) ^ (static_cast<size_t>(getpid()) * 2654435761u);
  const std::filesystem::path dir = "/tmp/rpl_test_dds_domains";
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  for (size_t i = 0; i < 229; ++i) {
    const int id = 1 + static_cast<int>((h + i) % 229);
    const std::string lock = (dir / (std::to_string(id) + ".lock")).string();
    const int fd = open(lock.c_str(), O_CREAT | O_RDWR | O_CLOEXEC, 0666);
    if (fd < 0) break;
    if (flock(fd, LOCK_EX | LOCK_NB) == 0) return id;  // fd stays open: the lock is held
    close(fd);
  }
  return 1 + static_cast<int>(h % 229);  // no lock directory, or all held: the hash alone
}

// A fixture base for tests over real DDS that write files: for the test suite, a loopback DDS
// config (UseLoopbackDdsConfig, removed after the suite); for each test, SetUpDdsFiles(kind)
// takes a domain id of its own (DomainIdForCurrentTest), a topic rpl_KIND_test_PID and an empty
// directory TempDir()/rpl_KIND_PID_TESTNAME ('/' of parameterized names made '_').
class DdsFilesTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { config_path_ = new std::string(UseLoopbackDdsConfig("rpl_dds")); }
  static void TearDownTestSuite() {
    std::filesystem::remove(*config_path_);
    delete config_path_;
    config_path_ = nullptr;
  }

  void SetUpDdsFiles(const std::string& kind) {
    domain_id_ = DomainIdForCurrentTest(kind + ".");
    const std::string pid = std::to_string(getpid());
    topic_ = "rpl_" + kind + "_test_" + pid;
    std::string name = ::testing::UnitTest::GetInstance()->current_test_info()->name();
    for (char& c : name) {
      if (c == '/') c = '_';
    }
    dir_ = std::filesystem::path(::testing::TempDir()) / ("rpl_" + kind + "_" + pid + "_" + name);
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
  }

  inline static std::string* config_path_ = nullptr;
  int domain_id_ = 0;
  std::string topic_;
  std::filesystem::path dir_;
};

}  // namespace rpl::testing_dds

#endif  // RPL_TESTS_DDS_TEST_UTIL_H_
