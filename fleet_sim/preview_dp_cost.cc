#include "fleet_sim/preview_dp_cost.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "fleet_sim/powertrain.h"

namespace rpl::fleet_sim::internal {
namespace {

// A wheel-torque request beyond every limit, N*m: ApplyTorque saturates it.
constexpr double kHugeTorqueNm = 1e12;

// The lower convex envelope of the least fuel rate over acceleration at one speed and road
// load: piecewise linear, +inf outside its acceleration range.
class FuelHull {
 public:
  // Takes (acceleration, fuel rate) points; the envelope is their lower convex hull.
  void Build(std::vector<std::pair<double, double>>* pts) {
    a_.clear();
    f_.clear();
    if (pts->empty()) return;
    std::sort(pts->begin(), pts->end());
    for (const auto& [a, f] : *pts) {
      if (!a_.empty() && a - a_.back() < 1e-12) continue;  // same a: the first has the least f
      while (a_.size() >= 2) {
        const size_t n = a_.size();
        const double cross =
            (a_[n - 1] - a_[n - 2]) * (f - f_[n - 2]) - (f_[n - 1] - f_[n - 2]) * (a - a_[n - 2]);
        if (cross > 0.0) break;
        a_.pop_back();
        f_.pop_back();
      }
      a_.push_back(a);
      f_.push_back(f);
    }
  }
  bool empty() const { return a_.empty(); }
  double min_a() const { return a_.front(); }
  double max_a() const { return a_.back(); }
  double min_fuel() const { return *std::min_element(f_.begin(), f_.end()); }
  double At(double a) const {
    constexpr double kTol = 1e-9;
    if (a_.empty() || a < a_.front() - kTol || a > a_.back() + kTol) {
      return std::numeric_limits<double>::infinity();
    }
    if (a <= a_.front()) return f_.front();
    if (a >= a_.back()) return f_.back();
    const size_t i = std::upper_bound(a_.begin(), a_.end(), a) - a_.begin();
    const double t = (a - a_[i - 1]) / (a_[i] - a_[i - 1]);
    return f_[i - 1] + t * (f_[i] - f_[i - 1]);
  }

 private:
  std::vector<double> a_, f_;
};

// The fuel rate of every acceleration some feasible gear can give at speed v and road load
// `road_load_n`, at the breakpoints where it is piecewise linear: the ends of each gear's
// torque range, engine torque 0 and the motoring torque, and the engine map's torque grid
// (at a fixed engine speed the map is linear in torque between grid rows). Their lower convex
// hull is therefore the exact envelope.
void FuelPoints(const World& w, const VehicleParams& p, double v, double road_load_n,
                std::vector<std::pair<double, double>>* pts) {
  const double r = w.config().vehicle.wheel_radius_m;
  const EngineModel& e = w.engine();
  pts->clear();
  for (int g = 1; g <= w.num_gears(); ++g) {
    if (!w.GearFeasible(g, v)) continue;
    const double inv_m = 1.0 / EffectiveMassKg(w, p, g, v);
    auto add = [&](double request_nm) {
      const PowertrainPoint pt = ApplyTorque(w, g, v, request_nm);
      pts->push_back({(pt.wheel_torque_nm / r - road_load_n) * inv_m, pt.fuel_rate_g_per_s});
    };
    const PowertrainPoint lo = ApplyTorque(w, g, v, -kHugeTorqueNm);
    const PowertrainPoint hi = ApplyTorque(w, g, v, kHugeTorqueNm);
    add(-kHugeTorqueNm);
    add(kHugeTorqueNm);
    add(0.0);
    // With the clutch engaged, negative requests drive the engine down to motoring torque;
    // slipping, they go to the brakes alone.
    const double least_engine_nm = lo.engaged ? lo.engine_torque_nm : 0.0;
    if (lo.engaged) add(lo.engine_torque_nm * w.brake_factor(g));
    for (int j = 0; j < e.num_torques(); ++j) {
      const double te = e.grid_torque_nm(j);
      if (te <= least_engine_nm || te >= hi.engine_torque_nm) continue;
      add(te < 0.0 ? te * w.brake_factor(g) : te * w.drive_factor(g));
    }
  }
}

}  // namespace

void BuildCostTable(const World& w, const VehicleParams& p, const Grid& grid, double sin_lo,
                    double cos_lo, double sin_up, double cos_up, CostTable* t) {
  const int n = grid.n;
  t->stage.assign(static_cast<size_t>(n) * n, kInf);
  t->last.assign(n, kInf);
  t->max_accel_mps2 = -1e300;
  t->min_accel_mps2 = 1e300;
  std::vector<std::pair<double, double>> pts;
  FuelHull hull;
  const double r = w.config().vehicle.wheel_radius_m;
  for (int s = 0; s <= 2 * (n - 1); ++s) {
    const double v = 0.5 * s * grid.dv;
    // At rest the speed clip holds the truck without torque: the engine idles.
    double lo_a = 0, hi_a = 0, floor_fuel = grid.idle_g_per_s;
    if (s > 0) {
      FuelPoints(w, p, v, RoadLoadN(p, v, sin_lo, cos_lo), &pts);
      hull.Build(&pts);
      if (hull.empty()) continue;
      lo_a = hull.min_a();
      hi_a = hull.max_a();
      floor_fuel = hull.min_fuel();
      // The hardest braking anywhere in the bin: at its upper edge (more road load).
      const double load_up = RoadLoadN(p, v, sin_up, cos_up);
      for (int g = 1; g <= w.num_gears(); ++g) {
        if (!w.GearFeasible(g, v)) continue;
        const double brake = ApplyTorque(w, g, v, -kHugeTorqueNm).wheel_torque_nm;
        lo_a = std::min(lo_a, (brake / r - load_up) / EffectiveMassKg(w, p, g, v));
      }
      t->max_accel_mps2 = std::max(t->max_accel_mps2, hi_a);
      t->min_accel_mps2 = std::min(t->min_accel_mps2, lo_a);
    }
    // Below the envelope's own range (braking only the bin's upper edge allows) the fuel is
    // the least the engine burns at this speed.
    auto fuel_rate = [&](double a) -> double {
      if (s == 0) return std::abs(a) < 1e-12 ? grid.idle_g_per_s : kInf;
      if (a < lo_a - 1e-9 || a > hi_a + 1e-9) return kInf;
      if (a < hull.min_a()) return floor_fuel;
      return hull.At(a);
    };
    for (int i = std::max(0, s - (n - 1)); i <= std::min(s, n - 1); ++i) {
      const int j = s - i;
      const double a = (j - i) * grid.dv / grid.stage_s;
      const double f = fuel_rate(a);
      if (std::isfinite(f)) t->stage[static_cast<size_t>(i) * n + j] = f * grid.stage_s;
    }
    if (grid.last_s > 0.0 && s <= n - 1) {
      // From speed s (midpoint speed s * dv / 2) to rest in the final stage.
      const double f = fuel_rate(-s * grid.dv / grid.last_s);
      if (std::isfinite(f)) t->last[s] = f * grid.last_s;
    }
  }
}

int CostTables::Id(int bin, bool flat) {
  auto it = ids_.find(bin);
  if (it != ids_.end()) return it->second;
  auto t = std::make_unique<CostTable>();
  if (flat) {
    BuildCostTable(w_, p_, grid_, 0.0, 1.0, 0.0, 1.0, t.get());
  } else {
    const double s0 = bin * sin_step_, s1 = (bin + 1) * sin_step_;
    BuildCostTable(w_, p_, grid_, s0, std::sqrt(1.0 - s0 * s0), s1, std::sqrt(1.0 - s1 * s1),
                   t.get());
  }
  tables_.push_back(std::move(t));
  const int id = static_cast<int>(tables_.size()) - 1;
  ids_.emplace(bin, id);
  return id;
}

}  // namespace rpl::fleet_sim::internal
