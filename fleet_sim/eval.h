// Table 2 evaluation of a built-in policy: N runs of a cycle, batched in one Fleet, each run
// with its own lead-vehicle noise seed.
#ifndef RPL_FLEET_SIM_EVAL_H_
#define RPL_FLEET_SIM_EVAL_H_

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "fleet_sim/config.h"
#include "fleet_sim/fleet.h"

namespace rpl::fleet_sim {

enum class BuiltinPolicy {
  kBaseline,       // the fuel-optimal source policy (torque inversion + fuel-optimal gear)
  kShiftSchedule,  // torque inversion + fixed engine-speed shift schedule
  kGearOracle,     // torque inversion + the offline fuel-optimal gear plan (gear_oracle.h)
  // Headroom probes: rules on top of the source (docs/headroom.md). Each goes through the same
  // plant (shift dynamics, TCU, arbitration) as every policy.
  kGlide,      // no traction while -0.2 < A_des < 0.1 m/s^2
  kGapCoast,   // no traction while closing on the lead inside twice the desired gap
  kCalmShift,  // the source's fuel-optimal gear with five times its shift cost (fewer shifts)
  kLag,        // 60 % of the source's traction: saves fuel by letting the gap grow
  kGlideWide,  // no traction while -0.6 < A_des < 0.4 m/s^2: saves fuel outside the budget
  kOverShift,  // the fuel-optimal gear without a shift cost: saves fuel by shifting more
  kNoBrake,    // never brakes: saves fuel by colliding (unless the arbitration stops it)
  // The preview-DP bound (preview_dp.h): the most MPG any policy can reach on each run, with
  // the lead's whole trajectory known, inside the headway corridor around the baseline's run.
  kPreviewDp,
};

struct EvalOptions {
  std::string cycle = "ftp75+hudds";  // name, path, or NAME+NAME
  int runs = 1;
  bool noise = false;
  uint64_t seed = 1;  // run k uses noise seed seed + k
  BuiltinPolicy policy = BuiltinPolicy::kBaseline;
  double upshift_rpm = 1800.0;        // kShiftSchedule only
  double downshift_rpm = 1100.0;      // kShiftSchedule only
  double oracle_shift_cost_g = -1.0;  // kGearOracle only; < 0: the source's q_c * dt
  std::string trace_path;             // per-step CSV of run 0 when not empty
  bool dp_grid_error = false;         // kPreviewDp only: also solve run 0 at half the grid steps
  // Learned policies only: actions drawn from the policy (as its training drives act, the
  // draws seeded by `seed`) instead of its mode.
  bool sample_actions = false;
};

struct EvalResult {
  std::string cycle;
  std::string policy;
  int runs = 0;
  double mpg_mean = 0, mpg_std = 0, accel_rmse = 0, shifts_mean = 0, travel_time_s_mean = 0,
         distance_km_mean = 0, fuel_kg_mean = 0;
  int collisions = 0;                             // runs in which the gap reached 0
  double min_gap_m = 0;                           // smallest gap over all runs
  double mean_reward = 0;                         // per step, over all runs' steps
  std::array<double, kNumAllTerms> term_means{};  // each reward term's mean per step
  double corridor_violation_s = 0;                // mean per run
  double max_headway_s = 0;                       // largest over all runs
  double interruption_s = 0;                      // mean per run
  double arbitrations = 0;                        // mean per run
  // An agent's evaluation (learner/agent_eval.h): the share of steps on which the gear the
  // truck engaged differs from the one the source's own change would have engaged.
  double gear_off_source_share = 0;
  // kPreviewDp with dp_grid_error: run 0's bound at the default grid and at half its steps.
  double dp_mpg_run0 = 0, dp_mpg_run0_fine = 0;
  double cycle_distance_km = 0;  // the lead's trace, without noise
  std::vector<EpisodeMetrics> per_run;
};

// Loads the world for `options.cycle` and runs the evaluation. Errors: an unknown or
// malformed cycle, engine or gearbox file (naming it), runs < 1, an unwritable trace file.
const char* BuiltinPolicyName(BuiltinPolicy policy);  // baseline, shift-schedule, gear-oracle, ...
// The built-in policy of a name, false when there is none.
bool ParseBuiltinPolicy(const std::string& name, BuiltinPolicy* policy);
// Every built-in policy's name, comma separated.
std::string BuiltinPolicyNames();

absl::StatusOr<EvalResult> RunEvaluation(const SimConfig& config, const EvalOptions& options);

// One step's actions of a built-in policy other than the gear oracle (which plans offline)
// for every truck of `fleet`: the source's, the schedule's or a probe's.
void BuiltinActions(BuiltinPolicy policy, const Fleet& fleet, const EvalOptions& options,
                    double* torque_nm, int* gear_change);

// The Table 2 row of finished runs: means, MPG's standard deviation, collisions, least gap.
EvalResult Summarize(std::string cycle, std::string policy, double cycle_distance_km,
                     std::vector<EpisodeMetrics> runs);

// Sample mean and standard deviation (n - 1).
void MeanStd(const std::vector<double>& x, double* mean, double* std);

}  // namespace rpl::fleet_sim

#endif  // RPL_FLEET_SIM_EVAL_H_
