#include "policy/fleet_observation.h"

#include "fleet_sim/test_util.h"
#include "gtest/gtest.h"

namespace rpl::policy {
namespace {

TEST(FleetObservationTest, CarriesTheTruckStateTheSourceActionAndTheRadar) {
  auto world = fleet_sim::MakeWorld("ftp75+hudds", fleet_sim::SimConfig());
  ASSERT_NE(world, nullptr);
  fleet_sim::Fleet fleet(world, {fleet_sim::VehicleSpec{}}, false);
  fleet.SetState(0, 12.0, 5, 36.0);  // the lead 36 m ahead, driving at 12 m/s too
  const VehicleObservation v = ObserveVehicle(fleet, 0, 1234.0, -1);
  EXPECT_DOUBLE_EQ(v.speed_mps, 12.0);
  EXPECT_DOUBLE_EQ(v.accel_mps2, fleet.accel_mps2(0));
  EXPECT_DOUBLE_EQ(v.desired_accel_mps2, fleet.desired_accel_mps2(0));
  EXPECT_EQ(v.gear, 5);
  EXPECT_DOUBLE_EQ(v.source_torque_nm, 1234.0);
  EXPECT_EQ(v.source_gear_change, -1);
  EXPECT_DOUBLE_EQ(v.gap_m, 36.0);
  EXPECT_DOUBLE_EQ(v.closing_speed_mps, 0.0);
  EXPECT_DOUBLE_EQ(v.time_headway_s, 3.0);

  float s[9];
  BuildObservation(AgentKind::kRpl, ObservationMode::kEcoAssist, ControllerConfig{}, v, s);
  EXPECT_FLOAT_EQ(s[6], 0.36f);
  EXPECT_FLOAT_EQ(s[7], 0.0f);
  EXPECT_FLOAT_EQ(s[8], 0.3f);
}

}  // namespace
}  // namespace rpl::policy
