#include "fleet_sim/preview_dp.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
#include <unordered_map>
#include <utility>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "fleet_sim/cycle.h"
#include "fleet_sim/powertrain.h"

namespace rpl::fleet_sim {
namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();
// A wheel-torque request beyond every limit, N*m: ApplyTorque saturates it.
constexpr double kHugeTorqueNm = 1e12;
// Speeds on the grid at most: the cost tables hold n^2 transitions, and the decisions store a
// stage's speed change in an int16_t.
constexpr int kMaxSpeeds = 2048;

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

// Fuel of every stage transition for one grade bin, g.
struct CostTable {
  std::vector<float> stage;  // [i * n + j]: a full stage from speed i to speed j
  std::vector<float> last;   // [i]: the final, shorter stage from speed i to rest
  double max_accel_mps2 = 0, min_accel_mps2 = 0;
};

// The lattice's constants shared by the solve's pieces.
struct Grid {
  int n = 0;           // speeds 0 .. n-1 (multiples of dv)
  double dv = 0;       // speed step, m/s
  double stage_s = 0;  // full stage length, s
  double last_s = 0;   // final partial stage length, s (0: none)
  double dx = 0;       // position step, m
  double idle_g_per_s = 0;
};

// Builds the cost table at road load for (sin, cos); `sin_up`/`cos_up` is the upper edge of
// the grade bin, whose road load sets the hardest braking allowed (equal on a flat road).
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

// The cost tables by grade bin, built when first needed.
class CostTables {
 public:
  CostTables(const World& w, const VehicleParams& p, const RoadGrade& road, const Grid& grid,
             double sin_step)
      : w_(w), p_(p), road_(road), grid_(grid), sin_step_(sin_step) {}

  // The id of the table for the stage whose midpoint is at position x_m.
  int IdAt(double x_m) {
    if (road_.flat()) return Id(0, true);
    double s, c;
    road_.At(x_m, &s, &c);
    return Id(static_cast<int>(std::floor(s / sin_step_)), false);
  }
  const CostTable& table(int id) const { return *tables_[id]; }
  int size() const { return static_cast<int>(tables_.size()); }

 private:
  int Id(int bin, bool flat) {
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

  const World& w_;
  const VehicleParams& p_;
  const RoadGrade& road_;
  const Grid& grid_;
  double sin_step_;
  std::unordered_map<int, int> ids_;
  std::vector<std::unique_ptr<CostTable>> tables_;
};

// The least fuel to reach each lattice state of one stage: rows are speeds, columns positions
// (global column c is position c * dx), from column `lo`.
struct Layer {
  int64_t lo = 0;
  int nc = 0;
  std::vector<float> v;           // n x nc, kInf where unreachable
  std::vector<int64_t> flo, fhi;  // per row, the reachable columns' range (flo > fhi: none)
};

// The DP's decisions of one stage: per row, over its reachable columns, the speed change
// (previous speed - this speed, in speed steps) that reached it.
struct StagePolicy {
  std::vector<int64_t> flo;
  std::vector<int64_t> offset;  // into `change`; -1 for an unreachable row
  std::vector<int16_t> change;
};

absl::Status InvalidField(const std::string& field, const std::string& what) {
  return absl::InvalidArgumentError(absl::StrCat(field, " ", what));
}

}  // namespace

absl::Status PreviewDpOptions::Validate() const {
  if (!(std::isfinite(stage_s) && stage_s > 0.0)) {
    return InvalidField("stage_s", absl::StrCat("(", stage_s, ") must be > 0"));
  }
  if (!(std::isfinite(speed_step_mps) && speed_step_mps > 0.0)) {
    return InvalidField("speed_step_mps", absl::StrCat("(", speed_step_mps, ") must be > 0"));
  }
  if (!(std::isfinite(grade_sin_step) && grade_sin_step > 0.0 && grade_sin_step < 0.1)) {
    return InvalidField("grade_sin_step",
                        absl::StrCat("(", grade_sin_step, ") must be in (0, 0.1)"));
  }
  if (!(std::isfinite(max_speed_mps) && max_speed_mps >= 0.0)) {
    return InvalidField("max_speed_mps", absl::StrCat("(", max_speed_mps, ") must be >= 0"));
  }
  return absl::OkStatus();
}

absl::Status PreviewDpInput::Validate() const {
  if (world == nullptr) return InvalidField("world", "is null");
  if (road == nullptr) return InvalidField("road", "is null");
  if (!(std::isfinite(dt_s) && dt_s > 0.0)) {
    return InvalidField("dt_s", absl::StrCat("(", dt_s, ") must be > 0"));
  }
  if (!(std::isfinite(params.mass_kg) && params.mass_kg > 0.0)) {
    return InvalidField("params.mass_kg", absl::StrCat("(", params.mass_kg, ") must be > 0"));
  }
  if (!(std::isfinite(params.weight_n) && params.weight_n > 0.0)) {
    return InvalidField("params.weight_n", absl::StrCat("(", params.weight_n, ") must be > 0"));
  }
  if (!(std::isfinite(params.rolling_resistance) && params.rolling_resistance >= 0.0)) {
    return InvalidField("params.rolling_resistance",
                        absl::StrCat("(", params.rolling_resistance, ") must be >= 0"));
  }
  if (!(std::isfinite(params.aero_n_per_mps2) && params.aero_n_per_mps2 >= 0.0)) {
    return InvalidField("params.aero_n_per_mps2",
                        absl::StrCat("(", params.aero_n_per_mps2, ") must be >= 0"));
  }
  if (lead_pos_m.size() < 2) {
    return InvalidField(
        "lead_pos_m", absl::StrCat("has ", lead_pos_m.size(), " samples; a run needs at least 2"));
  }
  if (gap_lo_m.size() != lead_pos_m.size()) {
    return InvalidField("gap_lo_m", absl::StrCat("has ", gap_lo_m.size(),
                                                 " samples, lead_pos_m has ", lead_pos_m.size()));
  }
  if (gap_hi_m.size() != lead_pos_m.size()) {
    return InvalidField("gap_hi_m", absl::StrCat("has ", gap_hi_m.size(),
                                                 " samples, lead_pos_m has ", lead_pos_m.size()));
  }
  for (size_t k = 0; k < lead_pos_m.size(); ++k) {
    if (!std::isfinite(lead_pos_m[k])) {
      return InvalidField(absl::StrCat("lead_pos_m[", k, "]"), "is not finite");
    }
    if (!std::isfinite(gap_lo_m[k])) {
      return InvalidField(absl::StrCat("gap_lo_m[", k, "]"), "is not finite");
    }
    if (!std::isfinite(gap_hi_m[k])) {
      return InvalidField(absl::StrCat("gap_hi_m[", k, "]"), "is not finite");
    }
    if (gap_lo_m[k] > gap_hi_m[k]) {
      return InvalidField(
          absl::StrCat("gap_lo_m[", k, "]"),
          absl::StrCat("(", gap_lo_m[k], ") exceeds gap_hi_m[", k, "] (", gap_hi_m[k], ")"));
    }
  }
  if (lead_pos_m[0] < gap_lo_m[0] || lead_pos_m[0] > gap_hi_m[0]) {
    return InvalidField("gap_lo_m[0]",
                        absl::StrCat("/ gap_hi_m[0] [", gap_lo_m[0], ", ", gap_hi_m[0],
                                     "] exclude the start gap ", lead_pos_m[0], " m"));
  }
  return absl::OkStatus();
}

absl::StatusOr<PreviewDpResult> SolvePreviewDp(const PreviewDpInput& in,
                                               const PreviewDpOptions& opt) {
  const auto t_start = std::chrono::steady_clock::now();
  RETURN_IF_ERROR(opt.Validate());
  RETURN_IF_ERROR(in.Validate());
  const World& w = *in.world;
  const int m = static_cast<int>(std::lround(opt.stage_s / in.dt_s));
  if (m < 1 || std::abs(m * in.dt_s - opt.stage_s) > 1e-6 * opt.stage_s) {
    return InvalidField(
        "stage_s",
        absl::StrCat("(", opt.stage_s, ") must be a whole multiple of dt_s (", in.dt_s, ")"));
  }
  const int64_t steps = static_cast<int64_t>(in.lead_pos_m.size()) - 1;  // K
  const int64_t full_stages = steps / m;
  const int rest_steps = static_cast<int>(steps % m);

  Grid grid;
  grid.dv = opt.speed_step_mps;
  grid.stage_s = m * in.dt_s;
  grid.last_s = rest_steps * in.dt_s;
  grid.dx = 0.5 * grid.dv * grid.stage_s;
  const double v_cap = opt.max_speed_mps > 0.0 ? opt.max_speed_mps : w.max_road_speed_mps();
  grid.n = static_cast<int>(std::ceil(v_cap / grid.dv - 1e-9)) + 1;
  grid.idle_g_per_s = ApplyTorque(w, 1, 0.0, 0.0).fuel_rate_g_per_s;
  const int n = grid.n;
  if (n > kMaxSpeeds) {
    return InvalidField("speed_step_mps",
                        absl::StrCat("(", opt.speed_step_mps, ") gives ", n, " speeds up to ",
                                     v_cap, " m/s; at most ", kMaxSpeeds));
  }

  CostTables tables(w, in.params, *in.road, grid, opt.grade_sin_step);
  // Candidate predecessors per target speed, the union over the tables built so far.
  std::vector<int> cand_lo(n), cand_hi(n);
  int tables_seen = 0;
  auto refresh_candidates = [&]() {
    for (; tables_seen < tables.size(); ++tables_seen) {
      const CostTable& t = tables.table(tables_seen);
      for (int j = 0; j < n; ++j) {
        int lo = tables_seen == 0 ? n : cand_lo[j], hi = tables_seen == 0 ? -1 : cand_hi[j];
        for (int i = 0; i < n; ++i) {
          if (t.stage[static_cast<size_t>(i) * n + j] == kInf) continue;
          lo = std::min(lo, i);
          hi = std::max(hi, i);
        }
        cand_lo[j] = lo;
        cand_hi[j] = hi;
      }
    }
  };

  // The corridor at plant step k as lattice columns, widened to the lattice points just
  // outside it (a relaxation by less than one position step).
  auto columns = [&](int64_t k, int64_t* lo, int64_t* hi) {
    const double x_lo = in.lead_pos_m[k] - in.gap_hi_m[k];
    const double x_hi = in.lead_pos_m[k] - in.gap_lo_m[k];
    *lo = static_cast<int64_t>(std::floor(x_lo / grid.dx + 1e-9));
    *hi = static_cast<int64_t>(std::ceil(x_hi / grid.dx - 1e-9));
  };

  auto finish_layer = [&](Layer* l, int64_t* states) {
    l->flo.assign(n, 1);
    l->fhi.assign(n, 0);
    for (int j = 0; j < n; ++j) {
      const float* row = &l->v[static_cast<size_t>(j) * l->nc];
      int a = 0, b = l->nc - 1;
      while (a <= b && row[a] == kInf) ++a;
      while (b >= a && row[b] == kInf) --b;
      if (a > b) continue;
      l->flo[j] = l->lo + a;
      l->fhi[j] = l->lo + b;
      for (int c = a; c <= b; ++c) *states += row[c] != kInf;
    }
  };

  PreviewDpResult res;
  Layer cur, next;
  {
    int64_t lo, hi;
    columns(0, &lo, &hi);
    cur.lo = lo;
    cur.nc = static_cast<int>(hi - lo + 1);
    cur.v.assign(static_cast<size_t>(n) * cur.nc, kInf);
    cur.v[static_cast<size_t>(0 - lo)] = 0.0f;  // at rest at position 0
    finish_layer(&cur, &res.states);
  }
  std::vector<StagePolicy> policy;
  if (opt.reconstruct) policy.resize(full_stages + 1);
  std::vector<int32_t> arg;
  std::vector<int> half_ids;  // table id per half column of the stage's midpoints

  tables.IdAt(0.0);
  refresh_candidates();
  const bool flat = in.road->flat();

  for (int64_t st = 1; st <= full_stages; ++st) {
    int64_t lo, hi;
    columns(st * m, &lo, &hi);
    next.lo = lo;
    next.nc = static_cast<int>(std::max<int64_t>(0, hi - lo + 1));
    next.v.assign(static_cast<size_t>(n) * next.nc, kInf);
    // Midpoint of a transition from column c - s to column c: half column 2c - s.
    const int64_t h0 = 2 * next.lo - 2 * (n - 1);
    if (!flat) {
      half_ids.resize(static_cast<size_t>(2 * next.nc + 2 * (n - 1)));
      for (size_t h = 0; h < half_ids.size(); ++h) {
        half_ids[h] = tables.IdAt(0.5 * grid.dx * (h0 + static_cast<int64_t>(h)));
      }
      refresh_candidates();
    }
    if (opt.reconstruct && arg.size() < next.v.size()) arg.resize(next.v.size());
    for (int j = 0; j < n && next.nc > 0; ++j) {
      float* best = &next.v[static_cast<size_t>(j) * next.nc];
      int32_t* ag = opt.reconstruct ? &arg[static_cast<size_t>(j) * next.nc] : nullptr;
      for (int i = cand_lo[j]; i <= cand_hi[j]; ++i) {
        if (cur.flo[i] > cur.fhi[i]) continue;
        const int s = i + j;
        const int64_t ka = std::max(next.lo, cur.flo[i] + s);
        const int64_t kb = std::min(next.lo + next.nc - 1, cur.fhi[i] + s);
        if (ka > kb) continue;
        const float* prow = &cur.v[static_cast<size_t>(i) * cur.nc];
        const int64_t off = next.lo - s - cur.lo;  // previous column of target column t
        res.transitions += kb - ka + 1;
        // The hot loop; the decisions are tracked only when they are kept.
        auto relax = [&](int64_t ta, int64_t tb, float c) {
          if (!opt.reconstruct) {
            for (int64_t t = ta; t <= tb; ++t) best[t] = std::min(best[t], c + prow[t + off]);
            return;
          }
          for (int64_t t = ta; t <= tb; ++t) {
            const float cand = c + prow[t + off];
            const float b = best[t];
            const bool better = cand < b;
            best[t] = better ? cand : b;
            ag[t] = better ? i : ag[t];
          }
        };
        if (flat) {
          const float c = tables.table(0).stage[static_cast<size_t>(i) * n + j];
          if (c != kInf) relax(ka - next.lo, kb - next.lo, c);
          continue;
        }
        // Runs of target columns whose midpoints share a grade bin.
        for (int64_t k = ka; k <= kb;) {
          const int id = half_ids[2 * k - s - h0];
          int64_t k2 = k;
          while (k2 < kb && half_ids[2 * (k2 + 1) - s - h0] == id) ++k2;
          const float c = tables.table(id).stage[static_cast<size_t>(i) * n + j];
          if (c != kInf) relax(k - next.lo, k2 - next.lo, c);
          k = k2 + 1;
        }
      }
    }
    finish_layer(&next, &res.states);
    if (opt.reconstruct) {
      // Only reachable columns keep a decision.
      StagePolicy& sp = policy[st];
      sp.flo = next.flo;
      sp.offset.assign(n, -1);
      int64_t total = 0;
      for (int j = 0; j < n; ++j) {
        if (next.flo[j] > next.fhi[j]) continue;
        sp.offset[j] = total;
        total += next.fhi[j] - next.flo[j] + 1;
      }
      sp.change.resize(total);
      for (int j = 0; j < n; ++j) {
        if (sp.offset[j] < 0) continue;
        const int32_t* ag = &arg[static_cast<size_t>(j) * next.nc + (next.flo[j] - next.lo)];
        int16_t* dst = &sp.change[sp.offset[j]];
        const int64_t len = next.fhi[j] - next.flo[j] + 1;
        for (int64_t c = 0; c < len; ++c) dst[c] = static_cast<int16_t>(ag[c] - j);
      }
    }
    std::swap(cur, next);
  }

  // The end: at rest inside the corridor at step K, directly or through a final shorter stage.
  const double x_lo_end = in.lead_pos_m[steps] - in.gap_hi_m[steps] - grid.dx;
  const double x_hi_end = in.lead_pos_m[steps] - in.gap_lo_m[steps] + grid.dx;
  double best_mpg = -1.0, best_fuel = 0.0, best_x = 0.0;
  int best_i = -1;
  int64_t best_col = 0;
  const double density = w.config().engine.fuel_density_g_per_l;
  const bool lead_moves = in.lead_pos_m[steps] > in.lead_pos_m[0] + 1e-9;
  for (int i = 0; i < n; ++i) {
    if (cur.flo[i] > cur.fhi[i]) continue;
    if (rest_steps == 0 && i != 0) continue;
    for (int64_t col = cur.flo[i]; col <= cur.fhi[i]; ++col) {
      const float v = cur.v[static_cast<size_t>(i) * cur.nc + (col - cur.lo)];
      if (v == kInf) continue;
      double fuel = v, x = col * grid.dx;
      if (rest_steps > 0) {
        x += 0.5 * i * grid.dv * grid.last_s;
        const float c = tables.table(tables.IdAt(0.5 * (col * grid.dx + x))).last[i];
        if (c == kInf) continue;
        fuel += c;
      }
      if (x < x_lo_end - 1e-9 || x > x_hi_end + 1e-9) continue;
      // A lead that never moves leaves no distance to earn: the least fuel is best then.
      const double mpg = lead_moves ? MilesPerGallon(std::max(0.0, x), fuel, density) : 0.0;
      if (mpg > best_mpg + 1e-12 || (mpg > best_mpg - 1e-12 && fuel < best_fuel)) {
        best_mpg = mpg;
        best_fuel = fuel;
        best_x = x;
        best_i = i;
        best_col = col;
      }
    }
  }
  if (best_i < 0) {
    return absl::FailedPreconditionError(
        "no trajectory on the preview-DP lattice stays inside the corridor and ends at rest "
        "inside it; widen the corridor or refine speed_step_mps");
  }

  res.fuel_g = best_fuel;
  res.distance_m = best_x;
  res.mpg = MilesPerGallon(std::max(0.0, best_x), best_fuel, density);
  res.travel_time_s = steps * in.dt_s;
  res.end_gap_m = in.lead_pos_m[steps] - best_x;
  res.stages = static_cast<int>(full_stages + (rest_steps > 0));
  res.position_step_m = grid.dx;

  if (opt.reconstruct) {
    // Speeds at the stage boundaries, back from the chosen end.
    std::vector<int> speed_idx(full_stages + 1);
    int j = best_i;
    int64_t col = best_col;
    for (int64_t st = full_stages; st >= 1; --st) {
      speed_idx[st] = j;
      const StagePolicy& sp = policy[st];
      const int i = j + sp.change[sp.offset[j] + (col - sp.flo[j])];
      col -= i + j;
      j = i;
    }
    speed_idx[0] = j;
    res.speed_mps.assign(steps + 1, 0.0);
    res.position_m.assign(steps + 1, 0.0);
    double x = 0.0;
    for (int64_t st = 0; st < full_stages + (rest_steps > 0); ++st) {
      const double v0 = speed_idx[st] * grid.dv;
      const int len = st < full_stages ? m : rest_steps;
      const double v1 = st < full_stages ? speed_idx[st + 1] * grid.dv : 0.0;
      const double a = (v1 - v0) / (len * in.dt_s);
      for (int q = 0; q <= len; ++q) {
        const double tau = q * in.dt_s;
        res.speed_mps[st * m + q] = v0 + a * tau;
        res.position_m[st * m + q] = x + v0 * tau + 0.5 * a * tau * tau;
      }
      x += 0.5 * (v0 + v1) * len * in.dt_s;
    }
  }
  res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  return res;
}

absl::StatusOr<PreviewDpGridError> MeasurePreviewDpGridError(const PreviewDpInput& in,
                                                             const PreviewDpOptions& opt) {
  PreviewDpOptions coarse = opt;
  coarse.reconstruct = false;
  PreviewDpOptions fine = coarse;
  fine.speed_step_mps = 0.5 * opt.speed_step_mps;
  ASSIGN_OR_RETURN(PreviewDpResult a, SolvePreviewDp(in, coarse));
  ASSIGN_OR_RETURN(PreviewDpResult b, SolvePreviewDp(in, fine));
  PreviewDpGridError e;
  e.mpg = a.mpg;
  e.mpg_fine = b.mpg;
  e.rel_diff = b.mpg > 0.0 ? (b.mpg - a.mpg) / b.mpg : 0.0;
  e.seconds = a.seconds;
  e.seconds_fine = b.seconds;
  return e;
}

std::vector<BaselineRun> RecordBaselineRuns(std::shared_ptr<const World> world,
                                            const std::vector<VehicleSpec>& specs) {
  Fleet fleet(world, specs, /*auto_reset=*/false);
  const int n = fleet.size();
  std::vector<BaselineRun> runs(n);
  auto record = [&](int i) {
    BaselineRun& r = runs[i];
    r.lead_pos_m.push_back(fleet.position_m(i) + fleet.gap_m(i));
    r.lead_speed_mps.push_back(fleet.lead_speed_mps(i));
    r.ego_pos_m.push_back(fleet.position_m(i));
    r.ego_speed_mps.push_back(fleet.speed_mps(i));
  };
  for (int i = 0; i < n; ++i) {
    runs[i].params = fleet.params(i);
    runs[i].road = specs[i].road;
    record(i);
  }
  std::vector<double> torque(n);
  std::vector<int> gear_change(n);
  std::vector<uint8_t> was_finished(n);
  StepOutputs out;
  while (!fleet.all_finished()) {
    fleet.SourceActions(torque.data(), gear_change.data());
    for (int i = 0; i < n; ++i) was_finished[i] = fleet.finished(i);
    fleet.Step(torque.data(), gear_change.data(), &out);
    for (int i = 0; i < n; ++i) {
      if (!was_finished[i]) record(i);
    }
    for (auto& [i, metrics] : fleet.TakeFinished()) runs[i].metrics = metrics;
  }
  return runs;
}

CorridorOptions CorridorFromSafety(const SafetyConfig& safety) {
  CorridorOptions c;
  c.min_headway_s = safety.min_headway_s;
  c.min_gap_m = safety.gap_floor_m;
  c.max_headway_s = safety.max_headway_s;
  c.max_gap_m = safety.gap_cap_m;
  return c;
}

void MakeBaselineCorridor(const BaselineRun& run, const CorridorOptions& c,
                          std::vector<double>* gap_lo_m, std::vector<double>* gap_hi_m) {
  const size_t k_end = run.lead_pos_m.size();
  gap_lo_m->resize(k_end);
  gap_hi_m->resize(k_end);
  for (size_t k = 0; k < k_end; ++k) {
    const double gap = run.lead_pos_m[k] - run.ego_pos_m[k];
    const double v = run.lead_speed_mps[k];
    (*gap_lo_m)[k] = std::min(gap, std::max(c.min_headway_s * v, c.min_gap_m));
    (*gap_hi_m)[k] = std::max(gap, std::max(c.max_headway_s * v, c.max_gap_m));
  }
}

PreviewDpInput MakePreviewDpInput(const World& world, const BaselineRun& run,
                                  const CorridorOptions& c) {
  PreviewDpInput in;
  in.world = &world;
  in.params = run.params;
  in.road = &world.road(std::clamp(run.road, 0, world.num_roads() - 1));
  in.dt_s = world.config().dt_s;
  in.lead_pos_m = run.lead_pos_m;
  MakeBaselineCorridor(run, c, &in.gap_lo_m, &in.gap_hi_m);
  return in;
}

absl::StatusOr<std::vector<PreviewDpRun>> PreviewDpForBaselineRuns(
    const SimConfig& config, const std::string& cycle, int runs, uint64_t seed, bool noise,
    const PreviewDpOptions& opt, const CorridorOptions& corridor) {
  if (runs < 1) return InvalidField("runs", absl::StrCat("(", runs, ") must be >= 1"));
  RETURN_IF_ERROR(opt.Validate());
  ASSIGN_OR_RETURN(DriveCycle c, ResolveCycle(cycle, config.vehicle.max_road_speed_kmh / 3.6));
  ASSIGN_OR_RETURN(std::shared_ptr<const World> world, World::Create(config, {c}));
  const std::vector<BaselineRun> recorded =
      RecordBaselineRuns(world, MakeFleetSpecs(config, runs, 1, seed, noise));
  std::vector<PreviewDpRun> out;
  for (const BaselineRun& run : recorded) {
    PreviewDpRun r;
    r.baseline = run.metrics;
    ASSIGN_OR_RETURN(r.bound, SolvePreviewDp(MakePreviewDpInput(*world, run, corridor), opt));
    out.push_back(std::move(r));
  }
  return out;
}

}  // namespace rpl::fleet_sim
