// How much fuel can a residual policy save in this simulator? Drives the noise-free cycle with
// fixed torque-shaping rules on top of the source policy, and with the gear oracle, and prints
// MPG, accel RMSE, shifts, mean reward and collisions for each. docs/results.md quotes it.
//
//   rpl_headroom_probe [CYCLE]      (default ftp75+hudds)
#include <cstdio>
#include <functional>
#include <string>

#include "fleet_sim/config.h"
#include "fleet_sim/cycle.h"
#include "fleet_sim/eval.h"
#include "fleet_sim/fleet.h"
#include "fleet_sim/world.h"

using namespace rpl::fleet_sim;

namespace {

// Rule: (fleet, source torque) -> applied torque.
using Rule = std::function<double(const Fleet&, double)>;

void Drive(const std::shared_ptr<const World>& world, const char* name, const Rule& rule) {
  Fleet fleet(world, {VehicleSpec()}, false);
  StepOutputs out;
  double reward = 0.0;
  int steps = 0;
  while (!fleet.all_finished()) {
    double t;
    int g;
    fleet.SourceActions(&t, &g);
    t = rule(fleet, t);
    fleet.Step(&t, &g, &out);
    reward += out.reward[0];
    ++steps;
  }
  const EpisodeMetrics m = fleet.TakeFinished()[0].second;
  std::printf("| %s | %.3f | %.3f | %d | %.4f | %s |\n", name, m.mpg, m.accel_rmse_mps2, m.shifts,
              reward / steps, m.collided ? "yes" : "no");
}

}  // namespace

int main(int argc, char** argv) {
  const std::string cycle = argc > 1 ? argv[1] : "ftp75+hudds";
  SimConfig config;
  auto c = ResolveCycle(cycle, config.vehicle.max_road_speed_kmh / 3.6);
  if (!c.ok()) {
    std::fprintf(stderr, "rpl_headroom_probe: %s\n", std::string(c.status().message()).c_str());
    return 2;
  }
  auto world = World::Create(config, {*c});
  if (!world.ok()) {
    std::fprintf(stderr, "rpl_headroom_probe: %s\n", std::string(world.status().message()).c_str());
    return 2;
  }
  // Wheel torque per m/s^2 for the nominal truck, for the acceleration-shaping rules.
  const double nm_per_mps2 = 4730.0;
  std::printf("cycle %s, noise-free\n\n| rule on top of the source | MPG | accel RMSE (m/s^2) | "
              "shifts | mean reward | collision |\n|---|---|---|---|---|---|\n",
              cycle.c_str());
  Drive(*world, "none (baseline)", [](const Fleet&, double t) { return t; });
  for (double k : {0.9, 0.8, 0.7}) {
    std::string n = "traction torque x " + std::to_string(k).substr(0, 3);
    Drive(*world, n.c_str(), [k](const Fleet&, double t) { return t > 0 ? t * k : t; });
  }
  for (double k : {0.8, 0.5, 0.0}) {
    std::string n = "braking torque x " + std::to_string(k).substr(0, 3);
    Drive(*world, n.c_str(), [k](const Fleet&, double t) { return t < 0 ? t * k : t; });
  }
  for (double thr : {0.4, 0.8}) {
    std::string n = "braking x 0.5 while A_des > -" + std::to_string(thr).substr(0, 3);
    Drive(*world, n.c_str(), [thr](const Fleet& f, double t) {
      return t < 0 && f.desired_accel_mps2(0) > -thr ? 0.5 * t : t;
    });
  }
  for (double alpha : {0.5, 0.3, 0.1}) {
    std::string n = "low-pass acceleration, alpha " + std::to_string(alpha).substr(0, 3);
    Drive(*world, n.c_str(), [alpha, nm_per_mps2](const Fleet& f, double t) {
      const double ad = f.desired_accel_mps2(0), ae = f.accel_mps2(0);
      return t - (1.0 - alpha) * (ad - ae) * nm_per_mps2;
    });
  }
  EvalOptions o;
  o.cycle = cycle;
  o.policy = BuiltinPolicy::kGearOracle;
  auto oracle = RunEvaluation(config, o);
  if (!oracle.ok()) {
    std::fprintf(stderr, "rpl_headroom_probe: %s\n", std::string(oracle.status().message()).c_str());
    return 1;
  }
  std::printf("| gear oracle (no torque change) | %.3f | %.3f | %.0f | | %s |\n", oracle->mpg_mean,
              oracle->accel_rmse, oracle->shifts_mean, oracle->collisions ? "yes" : "no");
  return 0;
}
