// Helpers shared by the fleet_sim tests.
#ifndef RPL_FLEET_SIM_TEST_UTIL_H_
#define RPL_FLEET_SIM_TEST_UTIL_H_

#include <filesystem>
#include <fstream>
#include <memory>
#include <string>

#include "fleet_sim/world.h"
#include "gtest/gtest.h"

namespace rpl::fleet_sim {

inline std::shared_ptr<const World> MakeWorld(const std::string& cycle = "ftp75+hudds",
                                              const SimConfig& config = PaperSimConfig()) {
  auto c = ResolveCycle(cycle, config.vehicle.max_road_speed_kmh / 3.6);
  EXPECT_TRUE(c.ok()) << c.status();
  auto w = World::Create(config, {*c});
  EXPECT_TRUE(w.ok()) << w.status();
  return w.ok() ? *w : nullptr;
}

// A fresh directory under the test temp dir, removed by the destructor.
class TempDir {
 public:
  TempDir() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    path_ = std::filesystem::path(::testing::TempDir()) /
            (std::string("rpl_") + info->test_suite_name() + "_" + info->name());
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~TempDir() { std::filesystem::remove_all(path_); }
  // Writes `text` to NAME in the directory and returns its path.
  std::string Write(const std::string& name, const std::string& text) const {
    std::string p = (path_ / name).string();
    std::ofstream(p) << text;
    return p;
  }
  std::string path() const { return path_.string(); }

 private:
  std::filesystem::path path_;
};

}  // namespace rpl::fleet_sim

#endif  // RPL_FLEET_SIM_TEST_UTIL_H_
