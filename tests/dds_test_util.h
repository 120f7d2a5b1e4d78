// Helpers shared by the tests that talk over real Cyclone DDS on loopback.
#ifndef RPL_TESTS_DDS_TEST_UTIL_H_
#define RPL_TESTS_DDS_TEST_UTIL_H_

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

// A DDS domain id in 1..229 for the running test: distinct per (salt, test name, process), so
// that tests running in parallel never see each other's samples.
inline int DomainIdForCurrentTest(const std::string& salt) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  const std::string name = salt + info->test_suite_name() + "." + info->name();
  const size_t h = std::hash<std::string>()(name) ^ (static_cast<size_t>(getpid()) * 2654435761u);
  return 1 + static_cast<int>(h % 229);
}

}  // namespace rpl::testing_dds

#endif  // RPL_TESTS_DDS_TEST_UTIL_H_
