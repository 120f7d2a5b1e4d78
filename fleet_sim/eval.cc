#include "fleet_sim/eval.h"

#include <cmath>
#include <cstdio>
#include <fstream>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "fleet_sim/gear_oracle.h"
#include "fleet_sim/powertrain.h"
#include "fleet_sim/preview_dp.h"
#include "fleet_sim/trace.h"

namespace rpl::fleet_sim {

void MeanStd(const std::vector<double>& x, double* mean, double* std) {
  double s = 0.0;
  for (double v : x) s += v;
  *mean = x.empty() ? 0.0 : s / x.size();
  double ss = 0.0;
  for (double v : x) ss += (v - *mean) * (v - *mean);
  *std = x.size() > 1 ? std::sqrt(ss / (x.size() - 1)) : 0.0;
}

namespace {

constexpr BuiltinPolicy kAllBuiltins[] = {
    BuiltinPolicy::kBaseline, BuiltinPolicy::kShiftSchedule, BuiltinPolicy::kGearOracle,
    BuiltinPolicy::kGlide,    BuiltinPolicy::kGapCoast,      BuiltinPolicy::kCalmShift,
    BuiltinPolicy::kLag,      BuiltinPolicy::kGlideWide,     BuiltinPolicy::kOverShift,
    BuiltinPolicy::kNoBrake,  BuiltinPolicy::kPreviewDp};

}  // namespace

const char* BuiltinPolicyName(BuiltinPolicy policy) {
  switch (policy) {
    case BuiltinPolicy::kBaseline:
      return "baseline";
    case BuiltinPolicy::kShiftSchedule:
      return "shift-schedule";
    case BuiltinPolicy::kGearOracle:
      return "gear-oracle";
    case BuiltinPolicy::kGlide:
      return "glide";
    case BuiltinPolicy::kGapCoast:
      return "gap-coast";
    case BuiltinPolicy::kCalmShift:
      return "calm-shift";
    case BuiltinPolicy::kLag:
      return "lag";
    case BuiltinPolicy::kGlideWide:
      return "glide-wide";
    case BuiltinPolicy::kOverShift:
      return "over-shift";
    case BuiltinPolicy::kNoBrake:
      return "no-brake";
    case BuiltinPolicy::kPreviewDp:
      return "preview-dp";
  }
  return "?";
}

bool ParseBuiltinPolicy(const std::string& name, BuiltinPolicy* policy) {
  for (BuiltinPolicy p : kAllBuiltins) {
    if (name == BuiltinPolicyName(p)) {
      *policy = p;
      return true;
    }
  }
  return false;
}

std::string BuiltinPolicyNames() {
  std::string names;
  for (BuiltinPolicy p : kAllBuiltins)
    absl::StrAppend(&names, names.empty() ? "" : ", ", BuiltinPolicyName(p));
  return names;
}

namespace {

// The probes' actions for truck i from the source's action (torque, gear change).
void ProbeAction(BuiltinPolicy policy, const Fleet& fleet, int i, double* torque,
                 int* gear_change) {
  const World& w = fleet.world();
  const double a_des = fleet.desired_accel_mps2(i);
  auto no_traction = [&] { *torque = std::min(*torque, 0.0); };
  switch (policy) {
    case BuiltinPolicy::kGlide:
      if (a_des > -0.2 && a_des < 0.1) no_traction();
      break;
    case BuiltinPolicy::kGlideWide:
      if (a_des > -0.6 && a_des < 0.4) no_traction();
      break;
    case BuiltinPolicy::kGapCoast:
      if (fleet.closing_speed_mps(i) > 0.0 && fleet.gap_m(i) < 2.0 * fleet.desired_gap_m(i)) {
        no_traction();
      }
      break;
    case BuiltinPolicy::kLag:
      if (*torque > 0.0) *torque *= 0.6;
      break;
    case BuiltinPolicy::kNoBrake:
      *torque = std::max(*torque, 0.0);
      break;
    case BuiltinPolicy::kCalmShift:
    case BuiltinPolicy::kOverShift: {
      if (fleet.shifting(i)) break;
      const double q = w.config().source_policy.shift_cost_g_per_s *
                       (policy == BuiltinPolicy::kCalmShift ? 5.0 : 0.0);
      // The fuel-optimal choice with this shift cost, on the source's own torque per gear.
      double best = 1e300;
      int best_u = 0;
      const double v = fleet.speed_mps(i);
      const int gear = fleet.gear(i);
      for (int u : {0, -1, 1}) {
        const int g = gear + u;
        if (!w.GearFeasible(g, v) || (u != 0 && !fleet.ShiftAllowed(i, u))) continue;
        const double t = fleet.SourceTorque(i, g);
        const PowertrainPoint pt = ApplyTorque(w, g, v, t);
        if (t > 0.0 && pt.wheel_torque_nm < t * (1.0 - 1e-9)) continue;
        const double cost = pt.fuel_rate_g_per_s + q * (u != 0);
        if (cost < best) {
          best = cost;
          best_u = u;
        }
      }
      if (best < 1e300) {
        *gear_change = best_u;
        *torque = fleet.SourceTorque(i, gear + best_u);
      }
      break;
    }
    default:
      break;
  }
}

}  // namespace

namespace {

// The gear oracle's plans: drive the source once, then plan each truck's gears offline.
std::vector<GearPlan> PlanOracleGears(std::shared_ptr<const World> world,
                                      const std::vector<VehicleSpec>& specs,
                                      double shift_cost_g) {
  Fleet fleet(world, specs, /*auto_reset=*/false);
  const int n = fleet.size();
  std::vector<std::vector<TrajectoryStep>> traj(n);
  std::vector<int> start_gear(n);
  for (int i = 0; i < n; ++i) start_gear[i] = fleet.gear(i);
  std::vector<double> torque(n), speed(n), load(n);
  std::vector<int> gear_change(n);
  StepOutputs out;
  while (!fleet.all_finished()) {
    fleet.SourceActions(torque.data(), gear_change.data());
    for (int i = 0; i < n; ++i) {
      speed[i] = fleet.speed_mps(i);
      load[i] = fleet.RoadLoad(i);
    }
    std::vector<uint8_t> was_finished(n);
    for (int i = 0; i < n; ++i) was_finished[i] = fleet.finished(i);
    fleet.Step(torque.data(), gear_change.data(), &out);
    for (int i = 0; i < n; ++i) {
      if (!was_finished[i]) traj[i].push_back({speed[i], fleet.accel_mps2(i), load[i]});
    }
    fleet.TakeFinished();
  }
  std::vector<GearPlan> plans(n);
  for (int i = 0; i < n; ++i) {
    plans[i] = PlanGears(*world, fleet.params(i), start_gear[i], traj[i], shift_cost_g);
  }
  return plans;
}

}  // namespace

void BuiltinActions(BuiltinPolicy policy, const Fleet& fleet, const EvalOptions& options,
                    double* torque_nm, int* gear_change) {
  if (policy == BuiltinPolicy::kShiftSchedule) {
    fleet.ScheduleActions(options.upshift_rpm, options.downshift_rpm, torque_nm, gear_change);
    return;
  }
  fleet.SourceActions(torque_nm, gear_change);
  if (policy == BuiltinPolicy::kBaseline || policy == BuiltinPolicy::kGearOracle) return;
  for (int i = 0; i < fleet.size(); ++i) {
    if (!fleet.finished(i)) ProbeAction(policy, fleet, i, &torque_nm[i], &gear_change[i]);
  }
}

namespace {

// The preview-DP bound of every run, as Table 2 rows of the bound's MPG, fuel and distance.
absl::StatusOr<EvalResult> RunPreviewDp(const SimConfig& config, const EvalOptions& options,
                                        double cycle_km) {
  PreviewDpOptions opt;
  opt.reconstruct = false;
  ASSIGN_OR_RETURN(std::vector<PreviewDpRun> runs,
                   PreviewDpForBaselineRuns(config, options.cycle, options.runs, options.seed,
                                            options.noise, opt, CorridorFromSafety(config.safety)));
  std::vector<EpisodeMetrics> per_run;
  for (const PreviewDpRun& r : runs) {
    EpisodeMetrics m;
    m.mpg = r.bound.mpg;
    m.fuel_g = r.bound.fuel_g;
    m.distance_m = r.bound.distance_m;
    m.travel_time_s = r.bound.travel_time_s;
    m.min_gap_m = r.bound.end_gap_m;
    per_run.push_back(m);
  }
  EvalResult result = Summarize(options.cycle, "preview-dp", cycle_km, std::move(per_run));
  if (options.dp_grid_error) {
    ASSIGN_OR_RETURN(DriveCycle cycle,
                     ResolveCycle(options.cycle, config.vehicle.max_road_speed_kmh / 3.6));
    ASSIGN_OR_RETURN(std::shared_ptr<const World> world, World::Create(config, {cycle}));
    const std::vector<BaselineRun> recorded =
        RecordBaselineRuns(world, MakeFleetSpecs(config, 1, 1, options.seed, options.noise));
    ASSIGN_OR_RETURN(
        PreviewDpGridError e,
        MeasurePreviewDpGridError(
            MakePreviewDpInput(*world, recorded[0], CorridorFromSafety(config.safety)), opt));
    result.dp_mpg_run0 = e.mpg;
    result.dp_mpg_run0_fine = e.mpg_fine;
  }
  return result;
}

}  // namespace

absl::StatusOr<EvalResult> RunEvaluation(const SimConfig& config, const EvalOptions& options) {
  if (options.runs < 1) {
    return absl::InvalidArgumentError(absl::StrCat("runs (", options.runs, ") must be >= 1"));
  }
  ASSIGN_OR_RETURN(DriveCycle cycle,
                   ResolveCycle(options.cycle, config.vehicle.max_road_speed_kmh / 3.6));
  const double cycle_km = cycle.DistanceM() / 1000.0;
  if (options.policy == BuiltinPolicy::kPreviewDp) {
    if (!options.trace_path.empty()) {
      return absl::InvalidArgumentError("--trace is not available for preview-dp");
    }
    return RunPreviewDp(config, options, cycle_km);
  }
  ASSIGN_OR_RETURN(std::shared_ptr<const World> world, World::Create(config, {cycle}));

  TraceWriter trace;
  if (!options.trace_path.empty()) RETURN_IF_ERROR(trace.Open(options.trace_path));

  const std::vector<VehicleSpec> specs =
      MakeFleetSpecs(config, options.runs, 1, options.seed, options.noise);
  std::vector<GearPlan> plans;
  if (options.policy == BuiltinPolicy::kGearOracle) {
    const double q =
        options.oracle_shift_cost_g >= 0.0
            ? options.oracle_shift_cost_g
            : config.source_policy.shift_cost_g_per_s * config.dt_s;
    plans = PlanOracleGears(world, specs, q);
  }
  Fleet fleet(world, specs, /*auto_reset=*/false);
  const int n = fleet.size();
  std::vector<double> torque(n);
  std::vector<int> gear_change(n);
  StepOutputs out;
  std::vector<EpisodeMetrics> per_run(n);
  size_t step = 0;
  while (!fleet.all_finished()) {
    if (options.policy == BuiltinPolicy::kGearOracle) {
      for (int i = 0; i < n; ++i) {
        // Steer toward the plan's gear for this step (the plant's interruptions shift the
        // schedule a little; following gears, not changes, keeps the plan's intent).
        const auto& plan = plans[i].gear;
        const int target = step < plan.size() ? plan[step] : fleet.gear(i);
        int u = target > fleet.gear(i) ? 1 : target < fleet.gear(i) ? -1 : 0;
        if (fleet.shifting(i) || (u != 0 && !fleet.ShiftAllowed(i, u))) u = 0;
        const int g = SaturateGear(*world, fleet.gear(i), u, fleet.speed_mps(i));
        gear_change[i] = g - fleet.gear(i);
        torque[i] = fleet.SourceTorque(i, g);
      }
    } else {
      BuiltinActions(options.policy, fleet, options, torque.data(), gear_change.data());
    }
    const double a_des0 = fleet.desired_accel_mps2(0);
    const bool tracing = trace.is_open() && !fleet.finished(0);
    fleet.Step(torque.data(), gear_change.data(), &out);
    if (tracing) trace.Write(fleet, 0, a_des0, out);
    for (auto& [i, m] : fleet.TakeFinished()) per_run[i] = m;
    ++step;
  }
  if (trace.is_open()) RETURN_IF_ERROR(trace.Close());

  return Summarize(options.cycle, BuiltinPolicyName(options.policy), cycle_km,
                   std::move(per_run));
}

EvalResult Summarize(std::string cycle, std::string policy, double cycle_distance_km,
                     std::vector<EpisodeMetrics> runs) {
  EvalResult result;
  result.cycle = std::move(cycle);
  result.policy = std::move(policy);
  result.runs = static_cast<int>(runs.size());
  result.cycle_distance_km = cycle_distance_km;
  result.per_run = std::move(runs);
  std::vector<double> mpg, rmse, shifts, time, dist, fuel;
  result.min_gap_m = 1e300;
  double reward_sum = 0.0;
  int64_t steps = 0;
  for (const EpisodeMetrics& m : result.per_run) {
    reward_sum += m.total_reward;
    steps += m.steps;
    for (int q = 0; q < kNumAllTerms; ++q) result.term_means[q] += m.term_sum[q];
    result.corridor_violation_s += m.corridor_violation_s;
    result.max_headway_s = std::max(result.max_headway_s, m.max_headway_s);
    result.interruption_s += m.interruption_s;
    result.arbitrations += m.arbitrations;
    mpg.push_back(m.mpg);
    rmse.push_back(m.accel_rmse_mps2);
    shifts.push_back(m.shifts);
    time.push_back(m.travel_time_s);
    dist.push_back(m.distance_m / 1000.0);
    fuel.push_back(m.fuel_g / 1000.0);
    result.collisions += m.collided;
    result.min_gap_m = std::min(result.min_gap_m, m.min_gap_m);
  }
  if (steps > 0) {
    result.mean_reward = reward_sum / steps;
    for (double& t : result.term_means) t /= steps;
  }
  if (!result.per_run.empty()) {
    const double runs = static_cast<double>(result.per_run.size());
    result.corridor_violation_s /= runs;
    result.interruption_s /= runs;
    result.arbitrations /= runs;
  }
  double unused;
  MeanStd(mpg, &result.mpg_mean, &result.mpg_std);
  MeanStd(rmse, &result.accel_rmse, &unused);
  MeanStd(shifts, &result.shifts_mean, &unused);
  MeanStd(time, &result.travel_time_s_mean, &unused);
  MeanStd(dist, &result.distance_km_mean, &unused);
  MeanStd(fuel, &result.fuel_kg_mean, &unused);
  return result;
}

}  // namespace rpl::fleet_sim
