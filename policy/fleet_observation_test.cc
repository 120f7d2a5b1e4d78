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

namespace rpl::policy {
namespace {

// The mixing in the applied gear (policy/controller.h MixAction): with a zero torque residual
// the truck meets the driver's A_des in whichever gear the agent picks, wherever the plant is
// not saturated. The truck is the source's own model (true model, ideal shifts, flat road), so
// that the source's inversion is exact.
TEST(FleetObservationTest, AnyGearWithAZeroTorqueResidualMeetsTheDriversAcceleration) {
  fleet_sim::SimConfig config = fleet_sim::PaperSimConfig();
  auto world = fleet_sim::MakeWorld("ftp75+hudds", config);
  ASSERT_NE(world, nullptr);
  int checked = 0, old_missed = 0;
  for (double v : {6.0, 10.0, 14.0, 18.0, 22.0}) {
    for (int g = 2; g <= world->num_gears() - 1; ++g) {
      for (double gap : {20.0, 40.0, 80.0}) {
        for (int u = -1; u <= 1; ++u) {
          fleet_sim::Fleet fleet(world, {fleet_sim::VehicleSpec{}}, false);
          fleet.SetState(0, v, g, gap);
          if (!world->GearFeasible(g, v) || !world->GearFeasible(g + u, v)) continue;
          double src_t;
          int src_g;
          fleet.SourceActions(&src_t, &src_g);
          const VehicleObservation o = ObserveVehicle(fleet, 0, src_t, src_g);
          const double a_des = fleet.desired_accel_mps2(0);
          const TruckCommand cmd = MixAction(AgentKind::kRpl, GearHead::kPrior, ControllerConfig{},
                                             o, {0.0, u + 1}, true);
          ASSERT_EQ(cmd.gear_change, u);
          fleet_sim::StepOutputs out;
          fleet_sim::Fleet old = fleet;  // the same state, for the old mixing
          fleet.Step(&cmd.torque_nm, &cmd.gear_change, &out);
          // Unsaturated: the applied torque is the request (no engine or brake limit hit).
          if (std::abs(out.applied_torque_nm[0] - cmd.torque_nm) >
              1e-6 * (1 + std::abs(cmd.torque_nm))) {
            continue;
          }
          ++checked;
          EXPECT_NEAR(fleet.accel_mps2(0), a_des, 1e-6 + 1e-6 * std::abs(a_des))
              << "v " << v << " gear " << g << " change " << u;
          // The old mixing: the source's torque for the source's own gear.
          if (u != src_g) {
            double t_old = src_t;
            int u_old = u;
            old.Step(&t_old, &u_old, &out);
            if (std::abs(old.accel_mps2(0) - a_des) > 0.02 * std::max(0.1, std::abs(a_des))) {
              ++old_missed;
            }
          }
        }
      }
    }
  }
  EXPECT_GT(checked, 40);
  EXPECT_GT(old_missed, 5);  // what the fix is for
}

}  // namespace
}  // namespace rpl::policy
