// A batch of N simulated trucks stepped together (structure of arrays). Each truck follows a
// lead vehicle driving its own cycle (with its own noise seed) and has its own mass, rolling
// resistance and drag coefficient. This is the environment of the agents: Step() takes a
// requested wheel torque and gear change per truck, saturates them as the paper describes
// (powertrain.h), integrates eq. (6) over dt, and reports what was applied and every term of
// the reward, eq. (2).
//
// A step of truck i, at time t:
//   state s_t = [V_e, A_e, A_des, n_g] (+ the source actions T_s, u_g,s for the residual agent)
//   action -> applied gear (one change at most, engine-speed limits) -> applied torque
//   -> V_e, A_e at t+1 -> fuel rate, reward r_t -> the lead moves -> driver's A_des at t+1.
// A run ends once the lead's trace has ended and the truck is at rest (or max_tail_s later).
//
// Not thread-safe: one thread steps a Fleet. Distinct Fleets may share a World.
#ifndef RPL_FLEET_SIM_FLEET_H_
#define RPL_FLEET_SIM_FLEET_H_

#include <array>
#include <cstdint>
#include <memory>
#include <utility>
#include <vector>

#include "fleet_sim/powertrain.h"
#include "fleet_sim/source_policy.h"
#include "fleet_sim/world.h"

namespace rpl::fleet_sim {

struct VehicleSpec {
  int cycle = 0;       // index into World::cycles()
  int road = 0;        // index into the World's grade profiles
  uint64_t seed = 0;   // lead-vehicle noise seed
  bool noise = false;  // add the lead-vehicle speed noise
  double mass_kg = 9070.0;
  double rolling_resistance = 0.015;
  double drag_coefficient = 0.8;
};

// N specs: vehicle i drives cycle i % num_cycles on grade profile (i / num_cycles) % profiles
// with noise seed seed + i, its parameters drawn uniformly from the config's fleet ranges (the
// vehicle's values when a range is unset).
std::vector<VehicleSpec> MakeFleetSpecs(const SimConfig& config, int n, int num_cycles,
                                        uint64_t seed, bool noise);
// The grade profiles a fleet's vehicles take in turn: fleet.grade_profiles' count, or 1 when a
// single grade_profile is set or the list is empty.
int FleetRoadCount(const SimConfig& config);

// The terms of eq. (2), each normalised to [0, 1]; the reward is -sum(w_k * term_k).
enum RewardTerm : int {
  kAccelTerm,
  kTorqueTerm,
  kFuelTerm,
  kGearTerm,
  kPowerReserveTerm,
  kNumRewardTerms
};
const char* RewardTermName(int term);

// Per-run results (one Table 2 sample).
// Reward terms that are not in eq. (2) (not in the experience records' five terms): a step
// outside the headway corridor, and a collision.
enum ExtraRewardTerm : int { kCorridorTerm = kNumRewardTerms, kCollisionTerm, kNumAllTerms };
const char* AnyRewardTermName(int term);  // RewardTermName, then "corridor", "collision"

struct EpisodeMetrics {
  double mpg = 0.0;
  double accel_rmse_mps2 = 0.0;  // A_des_t against A_e,t+1
  int shifts = 0;
  double travel_time_s = 0.0;
  double distance_m = 0.0;
  double fuel_g = 0.0;
  double min_gap_m = 0.0;
  bool collided = false;  // the gap reached 0: the run ended there, failed
  double total_reward = 0.0;
  int steps = 0;
  double interruption_s = 0.0;        // time with the clutch open for a shift
  int arbitrations = 0;               // steps where the driver's braking overrode the request
  double corridor_violation_s = 0.0;  // time outside the headway corridor
  double max_headway_s = 0.0;         // largest gap / speed while moving (above 1 m/s)
  std::array<double, kNumAllTerms> term_sum{};  // each reward term summed over the steps
};

// Miles per US gallon from metres and grams of diesel.
double MilesPerGallon(double distance_m, double fuel_g, double fuel_density_g_per_l);

// What Step() applied and observed, one entry per truck.
struct StepOutputs {
  std::vector<double> applied_torque_nm, engine_rpm, engine_torque_nm, brake_torque_nm,
      fuel_rate_g_per_s, reward;
  std::vector<int> applied_gear_change;
  std::array<std::vector<double>, kNumRewardTerms> terms;
  std::vector<uint8_t> corridor;     // the step ended outside the headway corridor
  std::vector<uint8_t> interrupted;  // the clutch was open for a shift during the step
  std::vector<uint8_t> done;  // the run of this truck ended with this step
  // The run ended in failure (a collision): a terminal state, no value after it. A run that
  // ends at the end of its cycle is only cut off (done without terminal): its last state is
  // bootstrapped.
  std::vector<uint8_t> terminal;
  void Resize(int n);
};

class Fleet {
 public:
  // With `auto_reset`, a truck whose run ends starts a new run at once (same cycle, next
  // seed); otherwise it stays finished and later Step() calls leave it untouched.
  Fleet(std::shared_ptr<const World> world, std::vector<VehicleSpec> specs, bool auto_reset);

  int size() const { return static_cast<int>(speed_.size()); }
  const World& world() const { return *world_; }

  // Observations.
  double time_s(int i) const { return step_[i] * dt_; }
  double speed_mps(int i) const { return speed_[i]; }
  double accel_mps2(int i) const { return accel_[i]; }
  double desired_accel_mps2(int i) const { return a_des_[i]; }
  int gear(int i) const { return gear_[i]; }
  double gap_m(int i) const { return lead_pos_[i] - pos_[i]; }
  double lead_speed_mps(int i) const { return lead_speed_[i]; }
  // Radar: closing speed (ego minus lead, > 0 when closing) and time headway (gap / speed,
  // capped at kMaxHeadwayS; the cap at rest).
  double closing_speed_mps(int i) const { return speed_[i] - lead_speed_[i]; }
  double time_headway_s(int i) const;
  static constexpr double kMaxHeadwayS = 10.0;
  // The driver's desired gap (IDM's s*), m.
  double desired_gap_m(int i) const;
  // A shift is under way (the clutch is open); the TCU would start a shift up (+1) or down
  // (-1) now.
  bool shifting(int i) const { return shift_left_[i] > 0; }
  bool ShiftAllowed(int i, int direction) const;
  // The source's torque for A_des in `gear` at the current state, with the model it inverts
  // (source_policy.model) and its disturbance estimate.
  double SourceTorque(int i, int gear) const;
  // The gear truck i engages this step when asked for `gear_change` (-1, 0, +1): the shift
  // under way's gear while the clutch is open; otherwise the request saturated to a feasible
  // gear, and kept in the current gear when the TCU's timers refuse it (a shift the engine
  // speed forces is taken). Step() applies exactly this.
  int EngagedGear(int i, int gear_change) const;
  double position_m(int i) const { return pos_[i]; }
  bool finished(int i) const { return finished_[i] != 0; }
  bool all_finished() const;
  const VehicleParams& params(int i) const { return params_[i]; }
  // Road load at the current state of truck i, N.
  double RoadLoad(int i) const;

  // Actions of the source policy (source_policy.gear, source_policy.model) for every truck.
  void SourceActions(double* torque_nm, int* gear_change) const;
  // Actions of the fixed engine-speed schedule.
  void ScheduleActions(double upshift_rpm, double downshift_rpm, double* torque_nm,
                       int* gear_change) const;

  // Applies one action per truck (arrays of size()) and advances dt.
  void Step(const double* torque_nm, const int* gear_change, StepOutputs* out);

  // Runs that ended since the last call, with the truck's index.
  std::vector<std::pair<int, EpisodeMetrics>> TakeFinished();

  // Starts truck i afresh with noise seed `seed`.
  void Reset(int i, uint64_t seed);
  // Switches the lead-vehicle noise of truck i on or off for its next run (call Reset()
  // after): an actor alternates noisy training drives and noise-free evaluation drives.
  void set_noise(int i, bool noise) { specs_[i].noise = noise; }

  // Puts truck i at speed v in `gear` (lead ahead by `gap_m`, driving at v); the driver's
  // A_des is recomputed. For tests and warm starts.
  void SetState(int i, double v_mps, int gear, double gap_m);

 private:
  double LeadSpeed(int i, double t_s);
  double DriverAccel(int i) const;
  void FinishRun(int i, bool collided);
  // The parameters and road load the source inverts with.
  const VehicleParams& SourceParams(int i) const;
  double SourceRoadLoad(int i) const;

  std::shared_ptr<const World> world_;
  std::vector<VehicleSpec> specs_;
  bool auto_reset_;
  double dt_;
  double idm_inv_two_sqrt_ab_, inv_v0_, inv_noise_window_;
  bool amt_, nominal_source_, tcu_source_, hinge_;
  TcuTimers tcu_;
  double observer_gain_;

  // Per-truck state (structure of arrays).
  std::vector<VehicleParams> params_;
  std::vector<int64_t> step_;
  std::vector<double> pos_, speed_, accel_, a_des_;
  std::vector<int> gear_;
  std::vector<double> lead_pos_, lead_speed_;
  std::vector<double> noise_offset_;
  std::vector<int64_t> noise_window_;
  std::vector<uint64_t> rng_;
  std::vector<uint64_t> seed_;
  std::vector<uint8_t> finished_;
  // AMT: steps left in the interruption, steps since the last shift started, its direction,
  // the engine speed it started from; the engine torque of the step before (torque build-up).
  std::vector<int> shift_left_, since_shift_, last_dir_;
  std::vector<double> shift_from_rpm_, prev_engine_torque_;
  // The source's disturbance observer, N (model: nominal).
  std::vector<double> disturbance_n_;
  // Per-run accumulators.
  std::vector<double> fuel_g_, sq_err_, reward_sum_, min_gap_;
  std::vector<int> shifts_, interrupt_steps_, arbitrations_, corridor_steps_;
  std::vector<double> max_headway_;
  std::vector<std::array<double, kNumAllTerms>> term_sum_;
  std::vector<double> start_pos_;
  std::vector<std::pair<int, EpisodeMetrics>> done_runs_;
};

}  // namespace rpl::fleet_sim

#endif  // RPL_FLEET_SIM_FLEET_H_
