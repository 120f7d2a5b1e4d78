// The preview-DP bound: an upper bound on the fuel economy (MPG) that any policy, causal or
// not, can reach on one run, given the lead vehicle's whole trajectory in advance.
//
// Dynamic programming forward in time over the ego truck's (speed, position) on a lattice,
// inside a corridor of allowed gaps to the lead, ending at rest inside the final corridor. The
// truck model is a relaxation of the Fleet's plant (fleet_sim/README.md, "Preview-DP bound"):
//  - eq. (6) with the truck's own parameters and the grade where it is;
//  - gears change freely and instantly, without traction interruption or torque lag: at each
//    speed the fuel of an acceleration is the least over every feasible gear, each gear with
//    its own effective mass (EffectiveMassKg) and its ApplyTorque limits (full load, engine
//    braking down to the motoring torque, then the service brakes) and fuel rate;
//  - within a stage the truck may time-share between accelerations (pulse and glide from one
//    plant step to the next), so the fuel of a stage's mean acceleration is the lower convex
//    envelope of that least-fuel curve;
//  - the corridor is checked only at stage boundaries and is widened by one position step;
//    the speed cap (the governed road speed) is rounded up to the speed grid.
// Because every policy's run is feasible for the relaxed problem, the relaxed optimum burns
// no more fuel for its distance: up to the grid's resolution error (reported by
// PreviewDpGridError) the result is an upper bound on any policy's MPG on that run.
//
// The functions here are thread-safe: they share only the immutable World.
#ifndef RPL_FLEET_SIM_PREVIEW_DP_H_
#define RPL_FLEET_SIM_PREVIEW_DP_H_

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "fleet_sim/config.h"
#include "fleet_sim/fleet.h"
#include "fleet_sim/road.h"
#include "fleet_sim/vehicle.h"
#include "fleet_sim/world.h"

namespace rpl::fleet_sim {

struct PreviewDpOptions {
  // Length of a DP stage, s: a whole multiple of the plant step (PreviewDpInput::dt_s). The
  // acceleration is constant within a stage (in the mean: the fuel is that of the best
  // time-sharing between accelerations, see above) and the corridor is checked at its ends.
  // Default 2 s = 10 plant steps.
  double stage_s = 2.0;
  // Speed grid, m/s; speeds at stage boundaries are multiples of it, from 0 to the governed
  // road speed rounded up. A stage's acceleration is then a multiple of
  // speed_step_mps / stage_s (0.0625 m/s^2 by default): the resolution that matters most, as
  // a coarser one forces a trajectory to dither between accelerations (fleet_sim/README.md).
  // The position grid follows: positions are multiples of speed_step_mps * stage_s / 2 (each
  // stage moves the truck by (v0 + v1) / 2 * stage_s), so trajectories land exactly on it and
  // the cost-to-go needs no interpolation. Default 0.125 m/s (0.125 m positions).
  double speed_step_mps = 0.125;
  // Width of the grade bins on a graded road, in sin(grade angle); the fuel of a stage is
  // that at the lower edge of its bin (less road load: more optimistic), the hardest braking
  // that at the upper edge. Not used on a flat road. Default 0.001 (0.1 % grade).
  double grade_sin_step = 0.001;
  // Speed cap, m/s; 0 means the World's governed road speed (max_road_speed_mps()).
  double max_speed_mps = 0.0;
  // Keep the DP's decisions to return the optimal trajectory (speed_mps, position_m). Costs
  // two bytes per reachable lattice state (about 100 MB for a 3,000 s run); false for the value
  // only.
  bool reconstruct = true;

  // OK, or InvalidArgument naming the first field out of range and its value.
  absl::Status Validate() const;
};

struct PreviewDpInput {
  const World* world = nullptr;     // engine, gearbox, constants
  VehicleParams params;             // this truck's mass, C_r, C_d (vehicle.h)
  const RoadGrade* road = nullptr;  // grade along the route (position from the start)
  double dt_s = 0.2;                // the plant step the trajectories below are sampled at
  // Lead position at plant step k = 0..K, m (the ego starts at position 0, at rest).
  std::vector<double> lead_pos_m;
  // The allowed gap lead_pos - ego_pos at each step k (size K + 1), m. The ego must start
  // (position 0) and end (at rest, at step K) inside it.
  std::vector<double> gap_lo_m, gap_hi_m;

  // OK, or InvalidArgument naming the first bad field (and index).
  absl::Status Validate() const;
};

struct PreviewDpResult {
  double fuel_g = 0, distance_m = 0, mpg = 0, travel_time_s = 0;
  // The optimal trajectory at every plant step k = 0..K (empty unless options.reconstruct):
  // speed (piecewise linear between stage boundaries) and position.
  std::vector<double> speed_mps;
  std::vector<double> position_m;
  double end_gap_m = 0;        // gap to the lead at step K
  int stages = 0;              // DP stages, the last one possibly shorter
  double position_step_m = 0;  // the lattice's position step
  int64_t states = 0;          // reachable lattice states over all stages
  int64_t transitions = 0;     // transitions evaluated
  double seconds = 0;          // wall time of the solve
};

// Solves the preview DP for one run. Errors: InvalidArgument for bad options or input (naming
// the field); FailedPrecondition when no lattice trajectory stays in the corridor and ends at
// rest inside it (the corridor must hold a feasible trajectory, e.g. the baseline's).
absl::StatusOr<PreviewDpResult> SolvePreviewDp(const PreviewDpInput& in,
                                               const PreviewDpOptions& opt);

// The grid-resolution error of one run: the bound at `opt` and at half its speed step (which
// halves the position step too), without trajectories.
struct PreviewDpGridError {
  double mpg = 0, mpg_fine = 0;
  double rel_diff = 0;  // (mpg_fine - mpg) / mpg_fine
  double seconds = 0, seconds_fine = 0;
};
absl::StatusOr<PreviewDpGridError> MeasurePreviewDpGridError(const PreviewDpInput& in,
                                                             const PreviewDpOptions& opt);

// ---- Baseline runs and a corridor around them (for tests, the README's figures and callers
// that have no corridor of their own) ----

// One recorded run of the source policy: the lead's and the ego's trajectory at every plant
// step k = 0..K, and the run's metrics.
struct BaselineRun {
  VehicleParams params;
  int road = 0;  // the World's grade profile the run drove
  std::vector<double> lead_pos_m, lead_speed_mps;
  std::vector<double> ego_pos_m, ego_speed_mps;
  EpisodeMetrics metrics;
};

// Drives the source policy (Fleet::SourceActions) for every spec, batched, until each run ends.
std::vector<BaselineRun> RecordBaselineRuns(std::shared_ptr<const World> world,
                                            const std::vector<VehicleSpec>& specs);

// A gap corridor around a recorded run: at step k, with v the lead's speed,
//   gap_lo = min(baseline gap, max(min_headway_s * v, min_gap_m)),
//   gap_hi = max(baseline gap, max(max_headway_s * v, max_gap_m)),
// so that the baseline always lies inside.
struct CorridorOptions {
  double min_headway_s = 1.0;
  double min_gap_m = 1.0;
  double max_headway_s = 6.0;
  double max_gap_m = 40.0;
};
// The corridor of the plant's headway rule (SafetyConfig: min/max headway, gap floor and cap).
CorridorOptions CorridorFromSafety(const SafetyConfig& safety);
void MakeBaselineCorridor(const BaselineRun& run, const CorridorOptions& c,
                          std::vector<double>* gap_lo_m, std::vector<double>* gap_hi_m);

// The DP input for a recorded run on `world` with the corridor above.
PreviewDpInput MakePreviewDpInput(const World& world, const BaselineRun& run,
                                  const CorridorOptions& c);

// One run: the baseline's metrics and the bound on the same lead trajectory.
struct PreviewDpRun {
  EpisodeMetrics baseline;
  PreviewDpResult bound;
};

// Runs `runs` baseline runs of `cycle` (a ResolveCycle spec; run r with noise seed seed + r,
// as RunEvaluation does) and solves the preview DP for each, in the corridor `corridor`
// around it. Errors: runs < 1, an unknown cycle or bad config (from World::Create), and those
// of SolvePreviewDp.
absl::StatusOr<std::vector<PreviewDpRun>> PreviewDpForBaselineRuns(
    const SimConfig& config, const std::string& cycle, int runs, uint64_t seed, bool noise,
    const PreviewDpOptions& opt = PreviewDpOptions(),
    const CorridorOptions& corridor = CorridorOptions());

}  // namespace rpl::fleet_sim

#endif  // RPL_FLEET_SIM_PREVIEW_DP_H_
