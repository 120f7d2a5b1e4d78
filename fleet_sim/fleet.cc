#include "fleet_sim/fleet.h"

#include <cmath>

namespace rpl::fleet_sim {
namespace {

constexpr double kLitresPerUsGallon = 3.785411784;
constexpr double kMetresPerMile = 1609.344;
constexpr double kStoppedMps = 0.01;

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

double MilesPerGallon(double distance_m, double fuel_g, double fuel_density_g_per_l) {
  if (fuel_g <= 0.0) return 0.0;
  double gallons = fuel_g / fuel_density_g_per_l / kLitresPerUsGallon;
  return distance_m / kMetresPerMile / gallons;
}

std::vector<VehicleSpec> MakeFleetSpecs(const SimConfig& config, int n, int num_cycles,
                                        uint64_t seed, bool noise) {
  std::vector<VehicleSpec> specs(n);
  uint64_t rng = seed ^ 0x5eedf1ee7ULL;
  for (int i = 0; i < n; ++i) {
    VehicleSpec& s = specs[i];
    s.cycle = num_cycles > 0 ? i % num_cycles : 0;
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
  done.assign(n, 0);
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
  const size_t n = specs_.size();
  params_.resize(n);
  step_.assign(n, 0);
  for (auto* v : {&pos_, &speed_, &accel_, &a_des_, &lead_pos_, &lead_speed_, &noise_offset_,
                  &fuel_g_, &sq_err_, &reward_sum_, &min_gap_, &start_pos_}) {
    v->assign(n, 0.0);
  }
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

double Fleet::RoadLoad(int i) const {
  double s, c;
  world_->road().At(pos_[i], &s, &c);
  return RoadLoadN(params_[i], speed_[i], s, c);
}

// As in the paper, the source inverts eq. (6) ideally: with this truck's own parameters and
// the grade where it is.
void Fleet::SourceActions(double* torque_nm, int* gear_change) const {
  const World& w = *world_;
  for (int i = 0; i < size(); ++i) {
    SourceAction a =
        FuelOptimalSourceAction(w, params_[i], gear_[i], speed_[i], a_des_[i], RoadLoad(i));
    torque_nm[i] = a.torque_nm;
    gear_change[i] = a.gear_change;
  }
}

void Fleet::ScheduleActions(double upshift_rpm, double downshift_rpm, double* torque_nm,
                            int* gear_change) const {
  const World& w = *world_;
  for (int i = 0; i < size(); ++i) {
    SourceAction a = ShiftScheduleAction(w, params_[i], gear_[i], speed_[i], a_des_[i], RoadLoad(i),
                                         upshift_rpm, downshift_rpm);
    torque_nm[i] = a.torque_nm;
    gear_change[i] = a.gear_change;
  }
}

void Fleet::Step(const double* torque_nm, const int* gear_change, StepOutputs* out) {
  const World& w = *world_;
  const SimConfig& cfg = w.config();
  const RewardConfig& rw = cfg.reward;
  const double r_wheel = cfg.vehicle.wheel_radius_m;
  const double inv_fuel_max = 1.0 / w.engine().MaxFuelRateGPerS();
  const double inv_torque_max = 1.0 / w.max_wheel_torque_nm();
  const double inv_accel_err_max = 1.0 / rw.accel_error_max_mps2;
  if (static_cast<int>(out->reward.size()) != size()) out->Resize(size());

  for (int i = 0; i < size(); ++i) {
    out->done[i] = 0;
    if (finished_[i]) {
      out->applied_torque_nm[i] = out->engine_rpm[i] = out->engine_torque_nm[i] = 0.0;
      out->brake_torque_nm[i] = out->fuel_rate_g_per_s[i] = out->reward[i] = 0.0;
      out->applied_gear_change[i] = 0;
      for (auto& t : out->terms) t[i] = 0.0;
      continue;
    }
    const VehicleParams& p = params_[i];
    const double v = speed_[i];
    const int g0 = gear_[i];

    // Saturation: gear first (its engine speed sets the torque limits), then torque.
    const int g = SaturateGear(w, g0, gear_change[i], v);
    const PowertrainPoint pt = ApplyTorque(w, g, v, torque_nm[i]);

    // Eq. (6).
    double sin_psi, cos_psi;
    w.road().At(pos_[i], &sin_psi, &cos_psi);
    const double force = pt.wheel_torque_nm / r_wheel - RoadLoadN(p, v, sin_psi, cos_psi);
    const double a = force / EffectiveMassKg(w, p, g, v);
    const double v_new = std::max(0.0, v + a * dt_);
    const double a_e = (v_new - v) / dt_;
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
    min_gap_[i] = std::min(min_gap_[i], lead_pos_[i] - pos_[i]);

    // Reward, eq. (2).
    const double omega = pt.engine_rpm * (M_PI / 30.0);
    const double reserve_w = (pt.max_engine_torque_nm - std::max(pt.engine_torque_nm, 0.0)) * omega;
    const double reserve_max_w = w.MaxPowerReserveW(v);
    const double accel_err = a_des_[i] - a_e;
    double term[kNumRewardTerms];
    term[kAccelTerm] = std::min(1.0, std::abs(accel_err) * inv_accel_err_max);
    term[kTorqueTerm] = std::min(1.0, std::abs(pt.wheel_torque_nm) * inv_torque_max);
    term[kFuelTerm] = std::min(1.0, pt.fuel_rate_g_per_s * inv_fuel_max);
    term[kGearTerm] = g != g0 ? 1.0 : 0.0;
    term[kPowerReserveTerm] =
        reserve_max_w > 0.0 ? std::clamp((reserve_max_w - reserve_w) / reserve_max_w, 0.0, 1.0)
                            : 0.0;
    const double reward = -(rw.w_accel * term[kAccelTerm] + rw.w_torque * term[kTorqueTerm] +
                            rw.w_fuel * term[kFuelTerm] + rw.w_gear * term[kGearTerm] +
                            rw.w_power_reserve * term[kPowerReserveTerm]);

    out->applied_torque_nm[i] = pt.wheel_torque_nm;
    out->applied_gear_change[i] = g - g0;
    out->engine_rpm[i] = pt.engine_rpm;
    out->engine_torque_nm[i] = pt.engine_torque_nm;
    out->brake_torque_nm[i] = pt.brake_torque_nm;
    out->fuel_rate_g_per_s[i] = pt.fuel_rate_g_per_s;
    out->reward[i] = reward;
    for (int q = 0; q < kNumRewardTerms; ++q) out->terms[q][i] = term[q];

    fuel_g_[i] += pt.fuel_rate_g_per_s * dt_;
    sq_err_[i] += accel_err * accel_err;
    reward_sum_[i] += reward;
    shifts_[i] += g != g0;

    // The driver reacts to the new state.
    a_des_[i] = DriverAccel(i);

    const double duration = w.cycles()[specs_[i].cycle].duration_s();
    if (t >= duration - 1e-9 && (v_new < kStoppedMps || t >= duration + cfg.max_tail_s)) {
      out->done[i] = 1;
      FinishRun(i);
    }
  }
}

void Fleet::FinishRun(int i) {
  EpisodeMetrics m;
  m.steps = static_cast<int>(step_[i]);
  m.travel_time_s = step_[i] * dt_;
  m.distance_m = pos_[i] - start_pos_[i];
  m.fuel_g = fuel_g_[i];
  m.mpg = MilesPerGallon(m.distance_m, m.fuel_g, world_->config().engine.fuel_density_g_per_l);
  m.accel_rmse_mps2 = m.steps > 0 ? std::sqrt(sq_err_[i] / m.steps) : 0.0;
  m.shifts = shifts_[i];
  m.min_gap_m = min_gap_[i];
  m.collided = min_gap_[i] <= 0.0;
  m.total_reward = reward_sum_[i];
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
