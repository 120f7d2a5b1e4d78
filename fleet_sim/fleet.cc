#include "fleet_sim/fleet.h"

#include <cmath>

namespace rpl::fleet_sim {
namespace {

constexpr double kLitresPerUsGallon = 3.785411784;
constexpr double kMetresPerMile = 1609.344;
// Headway is measured (and the corridor's time headway applies) above this speed.
constexpr double kMovingMps = 1.0;

uint64_t SplitMix64(uint64_t* state) {
  uint64_t z = (*state += 0x9e3779b97f4a7c15ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

// Uniform in [0, 1).
double Uniform01(uint64_t* state) { return (SplitMix64(state) >> 11) * 0x1.0p-53; }

double Draw(const std::vector<double>& range, double fallback, uint64_t* rng) {
  if (range.size() != 2) return fallback;
  return range[0] + (range[1] - range[0]) * Uniform01(rng);
}

}  // namespace

const char* RewardTermName(int term) {
  switch (term) {
    case kAccelTerm:
      return "accel";
    case kTorqueTerm:
      return "torque";
    case kFuelTerm:
      return "fuel";
    case kGearTerm:
      return "gear";
    case kPowerReserveTerm:
      return "power_reserve";
    default:
      return "?";
  }
}

const char* AnyRewardTermName(int term) {
  if (term == kCorridorTerm) return "corridor";
  if (term == kCollisionTerm) return "collision";
  return RewardTermName(term);
}

double MilesPerGallon(double distance_m, double fuel_g, double fuel_density_g_per_l) {
  if (fuel_g <= 0.0) return 0.0;
  double gallons = fuel_g / fuel_density_g_per_l / kLitresPerUsGallon;
  return distance_m / kMetresPerMile / gallons;
}

int FleetRoadCount(const SimConfig& config) {
  return config.grade_profile.empty() && !config.fleet.grade_profiles.empty()
             ? static_cast<int>(config.fleet.grade_profiles.size())
             : 1;
}

std::vector<VehicleSpec> MakeFleetSpecs(const SimConfig& config, int n, int num_cycles,
                                        uint64_t seed, bool noise) {
  std::vector<VehicleSpec> specs(n);
  uint64_t rng = seed ^ 0x5eedf1ee7ULL;
  const int roads = FleetRoadCount(config);
  for (int i = 0; i < n; ++i) {
    VehicleSpec& s = specs[i];
    s.cycle = num_cycles > 0 ? i % num_cycles : 0;
    s.road = (num_cycles > 0 ? i / num_cycles : i) % roads;
    s.seed = seed + static_cast<uint64_t>(i);
    s.noise = noise;
    s.mass_kg = Draw(config.fleet.mass_kg, config.vehicle.mass_kg, &rng);
    s.rolling_resistance =
        Draw(config.fleet.rolling_resistance, config.vehicle.rolling_resistance, &rng);
    s.drag_coefficient = Draw(config.fleet.drag_coefficient, config.vehicle.drag_coefficient, &rng);
  }
  return specs;
}

void StepOutputs::Resize(int n) {
  for (auto* v : {&applied_torque_nm, &engine_rpm, &engine_torque_nm, &brake_torque_nm,
                  &fuel_rate_g_per_s, &reward}) {
    v->assign(n, 0.0);
  }
  for (auto& t : terms) t.assign(n, 0.0);
  applied_gear_change.assign(n, 0);
  corridor.assign(n, 0);
  interrupted.assign(n, 0);
  done.assign(n, 0);
  terminal.assign(n, 0);
}

Fleet::Fleet(std::shared_ptr<const World> world, std::vector<VehicleSpec> specs, bool auto_reset)
    : world_(std::move(world)),
      specs_(std::move(specs)),
      auto_reset_(auto_reset),
      dt_(world_->config().dt_s) {
  const DriverConfig& d = world_->config().driver;
  idm_inv_two_sqrt_ab_ = 1.0 / (2.0 * std::sqrt(d.max_accel_mps2 * d.comfortable_decel_mps2));
  inv_v0_ = 1.0 / world_->max_road_speed_mps();
  inv_noise_window_ = 1.0 / world_->config().lead.noise_window_s;
  const SimConfig& cfg = world_->config();
  amt_ = cfg.transmission.shift_model == "amt";
  nominal_source_ = cfg.source_policy.model == "nominal";
  tcu_source_ = cfg.source_policy.gear == "tcu";
  hinge_ = cfg.reward.tracking == "hinge";
  tcu_ = TcuTimers::FromConfig(cfg);
  observer_gain_ = dt_ / (cfg.source_policy.observer_time_constant_s + dt_);
  const size_t n = specs_.size();
  for (VehicleSpec& spec : specs_) spec.road = std::clamp(spec.road, 0, world_->num_roads() - 1);
  params_.resize(n);
  step_.assign(n, 0);
  for (auto* v : {&pos_, &speed_, &accel_, &a_des_, &lead_pos_, &lead_speed_, &noise_offset_,
                  &fuel_g_, &sq_err_, &reward_sum_, &min_gap_, &start_pos_, &shift_from_rpm_,
                  &prev_engine_torque_, &disturbance_n_, &max_headway_}) {
    v->assign(n, 0.0);
  }
  for (auto* v : {&shift_left_, &since_shift_, &last_dir_, &interrupt_steps_, &arbitrations_,
                  &corridor_steps_}) {
    v->assign(n, 0);
  }
  term_sum_.assign(n, {});
  gear_.assign(n, 1);
  noise_window_.assign(n, -1);
  rng_.assign(n, 0);
  seed_.assign(n, 0);
  finished_.assign(n, 0);
  shifts_.assign(n, 0);
  for (size_t i = 0; i < n; ++i) {
    params_[i] = VehicleParams::Make(world_->config().vehicle, specs_[i].mass_kg,
                                     specs_[i].rolling_resistance, specs_[i].drag_coefficient);
    Reset(static_cast<int>(i), specs_[i].seed);
  }
}

void Fleet::Reset(int i, uint64_t seed) {
  seed_[i] = seed;
  rng_[i] = seed * 0x2545f4914f6cdd1dULL + 0x1234567ULL;
  step_[i] = 0;
  pos_[i] = 0.0;
  speed_[i] = 0.0;
  accel_[i] = 0.0;
  gear_[i] = 1;
  noise_window_[i] = -1;
  noise_offset_[i] = 0.0;
  lead_pos_[i] = world_->config().driver.min_gap_m;
  lead_speed_[i] = LeadSpeed(i, 0.0);
  a_des_[i] = DriverAccel(i);
  fuel_g_[i] = sq_err_[i] = reward_sum_[i] = 0.0;
  min_gap_[i] = lead_pos_[i] - pos_[i];
  start_pos_[i] = 0.0;
  shifts_[i] = 0;
  finished_[i] = 0;
  shift_left_[i] = 0;
  since_shift_[i] = 1 << 20;
  last_dir_[i] = 0;
  shift_from_rpm_[i] = prev_engine_torque_[i] = disturbance_n_[i] = 0.0;
  interrupt_steps_[i] = arbitrations_[i] = corridor_steps_[i] = 0;
  max_headway_[i] = 0.0;
  term_sum_[i] = {};
}

void Fleet::SetState(int i, double v_mps, int gear, double gap_m) {
  speed_[i] = v_mps;
  gear_[i] = gear;
  lead_pos_[i] = pos_[i] + gap_m;
  lead_speed_[i] = v_mps;
  min_gap_[i] = std::min(min_gap_[i], gap_m);
  a_des_[i] = DriverAccel(i);
}

bool Fleet::all_finished() const {
  for (uint8_t f : finished_) {
    if (!f) return false;
  }
  return true;
}

double Fleet::LeadSpeed(int i, double t_s) {
  double base = world_->cycles()[specs_[i].cycle].SpeedAt(t_s);
  if (!specs_[i].noise) return base;
  const LeadConfig& lc = world_->config().lead;
  int64_t window = static_cast<int64_t>(t_s * inv_noise_window_);
  if (window != noise_window_[i]) {
    noise_window_[i] = window;
    noise_offset_[i] = lc.noise_amplitude_mps * (2.0 * Uniform01(&rng_[i]) - 1.0);
  }
  return base > 0.0 ? std::max(0.0, base + noise_offset_[i]) : 0.0;
}

// Intelligent Driver Model (Treiber et al. 2000), clipped to |A_des| <= A_max.
double Fleet::DriverAccel(int i) const {
  const DriverConfig& d = world_->config().driver;
  double v = speed_[i];
  double dv = v - lead_speed_[i];
  double gap = std::max(lead_pos_[i] - pos_[i], 0.1);
  double s_star = d.min_gap_m + std::max(0.0, v * d.time_headway_s + v * dv * idm_inv_two_sqrt_ab_);
  double x = v * inv_v0_;
  double free = d.accel_exponent == 4.0 ? (x * x) * (x * x) : std::pow(x, d.accel_exponent);
  double ratio = s_star / gap;
  double a = d.max_accel_mps2 * (1.0 - free - ratio * ratio);
  return std::clamp(a, -d.accel_limit_mps2, d.accel_limit_mps2);
}

double Fleet::desired_gap_m(int i) const {
  const DriverConfig& d = world_->config().driver;
  const double v = speed_[i];
  return d.min_gap_m +
         std::max(0.0, v * d.time_headway_s + v * (v - lead_speed_[i]) * idm_inv_two_sqrt_ab_);
}

double Fleet::time_headway_s(int i) const {
  const double gap = lead_pos_[i] - pos_[i];
  if (speed_[i] * kMaxHeadwayS <= gap) return kMaxHeadwayS;
  return std::max(0.0, gap / speed_[i]);
}

bool Fleet::ShiftAllowed(int i, int direction) const {
  if (!amt_) return true;
  // The next step starts (since_shift_ + 1) steps after the last shift started.
  return shift_left_[i] == 0 && tcu_.Allows(since_shift_[i] + 1, last_dir_[i], direction);
}

double Fleet::RoadLoad(int i) const {
  double s, c;
  world_->road(specs_[i].road).At(pos_[i], &s, &c);
  return RoadLoadN(params_[i], speed_[i], s, c);
}

// The paper's source inverts eq. (6) ideally: with this truck's own parameters and the grade
// where it is. A real controller knows the nominal truck on a flat road and closes the loop
// on the measured acceleration: its disturbance observer estimates the force the nominal
// model misses (payload, resistances, grade) and adds it.
const VehicleParams& Fleet::SourceParams(int i) const {
  return nominal_source_ ? world_->nominal_params() : params_[i];
}

double Fleet::SourceRoadLoad(int i) const {
  if (!nominal_source_) return RoadLoad(i);
  return RoadLoadN(world_->nominal_params(), speed_[i], 0.0, 1.0) + disturbance_n_[i];
}

double Fleet::SourceTorque(int i, int gear) const {
  return SourceTorqueNm(*world_, SourceParams(i), gear, speed_[i], a_des_[i], SourceRoadLoad(i));
}

int Fleet::EngagedGear(int i, int gear_change) const {
  const int g0 = gear_[i];
  if (shift_left_[i] > 0) return g0;
  const double v = speed_[i];
  const World& w = *world_;
  const int g = SaturateGear(w, g0, gear_change, v);
  if (g != g0 && w.GearFeasible(g0, v) && !ShiftAllowed(i, g - g0)) return g0;
  return g;
}

void Fleet::SourceActions(double* torque_nm, int* gear_change) const {
  const World& w = *world_;
  for (int i = 0; i < size(); ++i) {
    const VehicleParams& p = SourceParams(i);
    const double load = SourceRoadLoad(i);
    if (shift_left_[i] > 0) {
      // The TCU finishes the shift under way; the torque is for the gear it engages.
      torque_nm[i] = SourceTorqueNm(w, p, gear_[i], speed_[i], a_des_[i], load);
      gear_change[i] = 0;
      continue;
    }
    const bool up_ok = ShiftAllowed(i, 1), down_ok = ShiftAllowed(i, -1);
    SourceAction a =
        tcu_source_
            ? TcuSourceAction(w, p, gear_[i], speed_[i], a_des_[i], load, up_ok, down_ok)
            : FuelOptimalSourceAction(w, p, gear_[i], speed_[i], a_des_[i], load, up_ok, down_ok);
    torque_nm[i] = a.torque_nm;
    gear_change[i] = a.gear_change;
  }
}

void Fleet::ScheduleActions(double upshift_rpm, double downshift_rpm, double* torque_nm,
                            int* gear_change) const {
  const World& w = *world_;
  for (int i = 0; i < size(); ++i) {
    SourceAction a = ShiftScheduleAction(w, SourceParams(i), gear_[i], speed_[i], a_des_[i],
                                         SourceRoadLoad(i), upshift_rpm, downshift_rpm);
    if (a.gear_change != 0 && !ShiftAllowed(i, a.gear_change) &&
        w.GearFeasible(gear_[i], speed_[i])) {
      a = {SourceTorque(i, gear_[i]), 0};
    }
    torque_nm[i] = a.torque_nm;
    gear_change[i] = a.gear_change;
  }
}

void Fleet::Step(const double* torque_nm, const int* gear_change, StepOutputs* out) {
  const World& w = *world_;
  const SimConfig& cfg = w.config();
  const RewardConfig& rw = cfg.reward;
  const SafetyConfig& safety = cfg.safety;
  const double r_wheel = cfg.vehicle.wheel_radius_m;
  const double inv_fuel_max = 1.0 / w.engine().MaxFuelRateGPerS();
  const double inv_torque_max = 1.0 / w.max_wheel_torque_nm();
  const double inv_accel_err_max = 1.0 / rw.accel_error_max_mps2;
  if (static_cast<int>(out->reward.size()) != size()) out->Resize(size());

  for (int i = 0; i < size(); ++i) {
    out->done[i] = 0;
    out->terminal[i] = 0;
    if (finished_[i]) {
      out->applied_torque_nm[i] = out->engine_rpm[i] = out->engine_torque_nm[i] = 0.0;
      out->brake_torque_nm[i] = out->fuel_rate_g_per_s[i] = out->reward[i] = 0.0;
      out->applied_gear_change[i] = 0;
      out->corridor[i] = out->interrupted[i] = 0;
      for (auto& t : out->terms) t[i] = 0.0;
      continue;
    }
    const VehicleParams& p = params_[i];
    const double v = speed_[i];
    const int g0 = gear_[i];

    // Saturation: gear first (its engine speed sets the torque limits), then torque. With the
    // AMT, no shift starts while one is under way or before the TCU's timers allow it, except
    // one the engine speed forces.
    const int g = EngagedGear(i, gear_change[i]);
    if (g != g0) {
      since_shift_[i] = 0;
      last_dir_[i] = g > g0 ? 1 : -1;
      if (tcu_.interruption > 0) {
        shift_left_[i] = tcu_.interruption;
        shift_from_rpm_[i] =
            std::clamp(v * w.rpm_per_mps(g0), w.engine().idle_rpm(), w.engine().governed_rpm());
      }
    } else if (since_shift_[i] < (1 << 20)) {
      ++since_shift_[i];
    }

    // Arbitration: when the driver brakes hard or a collision is near, the source's torque is
    // the most the request may ask for.
    double request = torque_nm[i];
    if (safety.arbitration) {
      const double closing = v - lead_speed_[i];
      const double gap = lead_pos_[i] - pos_[i];
      if (a_des_[i] < safety.brake_threshold_mps2 ||
          (closing > 0.0 && gap < safety.ttc_limit_s * closing)) {
        const double source = SourceTorque(i, g);
        if (request > source) {
          request = source;
          ++arbitrations_[i];
        }
      }
    }

    // Whether the request is below the source's, judged only where the gap is already beyond
    // the corridor's far edge and not closing (the source's torque costs an inversion).
    bool under_delivered = false;
    if (lead_pos_[i] - pos_[i] > std::max(safety.gap_cap_m, safety.max_headway_s * v) &&
        lead_speed_[i] >= v) {
      const double source = SourceTorque(i, g);
      under_delivered = request < source - 1e-6 * std::abs(source) - 1e-3;
    }

    const bool interrupted = shift_left_[i] > 0;
    PowertrainPoint pt;
    double m_eff;
    if (interrupted) {
      const double progress =
          static_cast<double>(tcu_.interruption - shift_left_[i] + 1) / tcu_.interruption;
      pt = InterruptedPowertrain(w, g, v, request, shift_from_rpm_[i], progress);
      m_eff = p.mass_kg + w.wheel_inertia_mass_kg();  // the clutch is open
      --shift_left_[i];
      ++interrupt_steps_[i];
      prev_engine_torque_[i] = 0.0;
    } else {
      // Torque build-up: the full load lags behind the torque of the step before.
      double cap = 1e300;
      const double prev = prev_engine_torque_[i];
      if (request > 0.0 && w.torque_buildup()) {
        const double rpm =
            std::clamp(v * w.rpm_per_mps(g), w.engine().idle_rpm(), w.engine().governed_rpm());
        const double full = w.engine().MaxTorqueNm(rpm);
        cap = prev + (full - prev) * w.TorqueBuildupGain(rpm);
      }
      pt = ApplyTorque(w, g, v, request, cap);
      m_eff = EffectiveMassKg(w, p, g, v);
      prev_engine_torque_[i] = std::max(0.0, pt.engine_torque_nm);
    }

    // Eq. (6).
    double sin_psi, cos_psi;
    w.road(specs_[i].road).At(pos_[i], &sin_psi, &cos_psi);
    const double force = pt.wheel_torque_nm / r_wheel - RoadLoadN(p, v, sin_psi, cos_psi);
    const double a = force / m_eff;
    const double v_new = std::max(0.0, v + a * dt_);
    const double a_e = (v_new - v) / dt_;

    // The source's disturbance observer: the force its nominal flat-road model misses, from
    // the torque applied and the acceleration measured (not while the clutch is open, nor at
    // rest, where the acceleration says nothing).
    if (nominal_source_ && !interrupted && v >= kStoppedMps && v_new >= kStoppedMps) {
      const VehicleParams& pn = w.nominal_params();
      const double missed = pt.wheel_torque_nm / r_wheel - RoadLoadN(pn, v, 0.0, 1.0) -
                            EffectiveMassKg(w, pn, g, v) * a_e;
      disturbance_n_[i] += observer_gain_ * (missed - disturbance_n_[i]);
    }

    pos_[i] += 0.5 * (v + v_new) * dt_;
    speed_[i] = v_new;
    accel_[i] = a_e;
    gear_[i] = g;

    // The lead moves.
    const int64_t k = ++step_[i];
    const double t = k * dt_;
    const double lead_v = LeadSpeed(i, t);
    lead_pos_[i] += 0.5 * (lead_speed_[i] + lead_v) * dt_;
    lead_speed_[i] = lead_v;
    const double gap = lead_pos_[i] - pos_[i];
    min_gap_[i] = std::min(min_gap_[i], gap);
    const bool collided = gap <= 0.0;

    // The headway corridor. Falling back beyond its far edge counts only where it is the
    // policy's doing: while the gap is not closing and the policy asks for less torque than the
    // source would (a heavy truck on a hill, or one launching behind a car, falls back whatever
    // it does).
    const bool too_close = gap < std::max(safety.gap_floor_m, safety.min_headway_s * v_new);
    const bool too_far =
        gap > std::max(safety.gap_cap_m, safety.max_headway_s * v_new) && under_delivered;
    const bool outside = too_close || too_far;
    if (v_new > kMovingMps) max_headway_[i] = std::max(max_headway_[i], gap / v_new);

    // Reward, eq. (2), with the tracking term's hinge and the corridor and collision prices.
    const double omega = pt.engine_rpm * (M_PI / 30.0);
    const double reserve_w = (pt.max_engine_torque_nm - std::max(pt.engine_torque_nm, 0.0)) * omega;
    const double reserve_max_w = w.MaxPowerReserveW(v);
    const double accel_err = a_des_[i] - a_e;
    double term[kNumAllTerms];
    term[kAccelTerm] = std::min(1.0, std::abs(accel_err) * inv_accel_err_max);
    term[kTorqueTerm] = std::min(1.0, std::abs(pt.wheel_torque_nm) * inv_torque_max);
    term[kFuelTerm] = std::min(1.0, pt.fuel_rate_g_per_s * inv_fuel_max);
    term[kGearTerm] = g != g0 ? 1.0 : 0.0;
    term[kPowerReserveTerm] =
        reserve_max_w > 0.0 ? std::clamp((reserve_max_w - reserve_w) / reserve_max_w, 0.0, 1.0)
                            : 0.0;
    term[kCorridorTerm] = outside ? 1.0 : 0.0;
    term[kCollisionTerm] = collided ? 1.0 : 0.0;
    double tracking = rw.w_accel * term[kAccelTerm];
    if (hinge_) {
      const double excess = std::max(0.0, std::abs(accel_err) - rw.accel_deadband_mps2);
      tracking += rw.w_accel_outside * (excess * inv_accel_err_max) * (excess * inv_accel_err_max);
    }
    const double reward =
        -(tracking + rw.w_torque * term[kTorqueTerm] + rw.w_fuel * term[kFuelTerm] +
          rw.w_gear * term[kGearTerm] + rw.w_power_reserve * term[kPowerReserveTerm] +
          rw.w_corridor * term[kCorridorTerm] + rw.w_collision * term[kCollisionTerm]);

    out->applied_torque_nm[i] = pt.wheel_torque_nm;
    out->applied_gear_change[i] = g - g0;
    out->engine_rpm[i] = pt.engine_rpm;
    out->engine_torque_nm[i] = pt.engine_torque_nm;
    out->brake_torque_nm[i] = pt.brake_torque_nm;
    out->fuel_rate_g_per_s[i] = pt.fuel_rate_g_per_s;
    out->reward[i] = reward;
    out->corridor[i] = outside;
    out->interrupted[i] = interrupted;
    for (int q = 0; q < kNumRewardTerms; ++q) out->terms[q][i] = term[q];

    fuel_g_[i] += pt.fuel_rate_g_per_s * dt_;
    sq_err_[i] += accel_err * accel_err;
    reward_sum_[i] += reward;
    shifts_[i] += g != g0;
    corridor_steps_[i] += outside;
    for (int q = 0; q < kNumAllTerms; ++q) term_sum_[i][q] += term[q];

    // The driver reacts to the new state.
    a_des_[i] = DriverAccel(i);

    // A collision ends the run, failed; otherwise it ends with the trace, at rest.
    const double duration = w.cycles()[specs_[i].cycle].duration_s();
    if (collided ||
        (t >= duration - 1e-9 && (v_new < kStoppedMps || t >= duration + cfg.max_tail_s))) {
      out->done[i] = 1;
      out->terminal[i] = collided ? 1 : 0;
      FinishRun(i, collided);
    }
  }
}

void Fleet::FinishRun(int i, bool collided) {
  EpisodeMetrics m;
  m.steps = static_cast<int>(step_[i]);
  m.travel_time_s = step_[i] * dt_;
  m.distance_m = pos_[i] - start_pos_[i];
  m.fuel_g = fuel_g_[i];
  m.mpg = MilesPerGallon(m.distance_m, m.fuel_g, world_->config().engine.fuel_density_g_per_l);
  m.accel_rmse_mps2 = m.steps > 0 ? std::sqrt(sq_err_[i] / m.steps) : 0.0;
  m.shifts = shifts_[i];
  m.min_gap_m = min_gap_[i];
  m.collided = collided || min_gap_[i] <= 0.0;
  m.total_reward = reward_sum_[i];
  m.interruption_s = interrupt_steps_[i] * dt_;
  m.arbitrations = arbitrations_[i];
  m.corridor_violation_s = corridor_steps_[i] * dt_;
  m.max_headway_s = max_headway_[i];
  m.term_sum = term_sum_[i];
  done_runs_.emplace_back(i, m);
  if (auto_reset_) {
    Reset(i, seed_[i] + 0x9E3779B9ULL);
  } else {
    finished_[i] = 1;
  }
}

std::vector<std::pair<int, EpisodeMetrics>> Fleet::TakeFinished() {
  std::vector<std::pair<int, EpisodeMetrics>> runs;
  runs.swap(done_runs_);
  return runs;
}

}  // namespace rpl::fleet_sim
