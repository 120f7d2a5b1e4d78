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
#include "fleet_sim/preview_dp_cost.h"

namespace rpl::fleet_sim {
namespace {

using internal::CostTable;
using internal::CostTables;
using internal::Grid;
using internal::kInf;

// Speeds on the grid at most: the cost tables hold n^2 transitions, and the decisions store a
// stage's speed change in an int16_t.
constexpr int kMaxSpeeds = 2048;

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

namespace {

// One solve: the lattice, the forward pass stage by stage over two layers, the best end and,
// with opt.reconstruct, the trajectory back from it.
class PreviewDpSolver {
 public:
  PreviewDpSolver(const PreviewDpInput& in, const PreviewDpOptions& opt) : in_(in), opt_(opt) {}

  absl::StatusOr<PreviewDpResult> Solve();

 private:
  // The stage length in plant steps and the grid; InvalidArgument naming a bad option.
  absl::Status MakeGrid();
  // Candidate predecessors per target speed, the union over the tables built so far.
  void RefreshCandidates();
  // The corridor at plant step k as lattice columns, widened to the lattice points just
  // outside it (a relaxation by less than one position step).
  void Columns(int64_t k, int64_t* lo, int64_t* hi) const;
  // Each row's reachable columns, and the count of reachable states.
  void FinishLayer(Layer* l);
  // next_ from cur_: the least fuel of every state of stage `st`.
  void RelaxStage(int64_t st);
  // The decisions of stage `st` (its reachable columns only), for the reconstruction.
  void KeepDecisions(int64_t st);
  // At rest inside the corridor at step K, directly or through a final shorter stage.
  absl::Status ChooseEnd();
  // Speeds and positions at every plant step, back from the chosen end.
  void Reconstruct();

  const PreviewDpInput& in_;
  const PreviewDpOptions& opt_;
  const World* w_ = nullptr;  // in_.world, once in_ is validated
  int m_ = 0;                 // plant steps per stage
  int64_t steps_ = 0, full_stages_ = 0;
  int rest_steps_ = 0;
  Grid grid_;
  int n_ = 0;
  std::unique_ptr<CostTables> tables_;
  std::vector<int> cand_lo_, cand_hi_;
  int tables_seen_ = 0;
  bool flat_ = true;
  PreviewDpResult res_;
  Layer cur_, next_;
  std::vector<StagePolicy> policy_;
  std::vector<int32_t> arg_;
  std::vector<int> half_ids_;  // table id per half column of the stage's midpoints
  int best_i_ = -1;
  int64_t best_col_ = 0;
};

absl::Status PreviewDpSolver::MakeGrid() {
  m_ = static_cast<int>(std::lround(opt_.stage_s / in_.dt_s));
  if (m_ < 1 || std::abs(m_ * in_.dt_s - opt_.stage_s) > 1e-6 * opt_.stage_s) {
    return InvalidField(
        "stage_s",
        absl::StrCat("(", opt_.stage_s, ") must be a whole multiple of dt_s (", in_.dt_s, ")"));
  }
  steps_ = static_cast<int64_t>(in_.lead_pos_m.size()) - 1;  // K
  full_stages_ = steps_ / m_;
  rest_steps_ = static_cast<int>(steps_ % m_);
  grid_.dv = opt_.speed_step_mps;
  grid_.stage_s = m_ * in_.dt_s;
  grid_.last_s = rest_steps_ * in_.dt_s;
  grid_.dx = 0.5 * grid_.dv * grid_.stage_s;
  const double v_cap = opt_.max_speed_mps > 0.0 ? opt_.max_speed_mps : w_->max_road_speed_mps();
  grid_.n = static_cast<int>(std::ceil(v_cap / grid_.dv - 1e-9)) + 1;
  grid_.idle_g_per_s = ApplyTorque(*w_, 1, 0.0, 0.0).fuel_rate_g_per_s;
  n_ = grid_.n;
  if (n_ > kMaxSpeeds) {
    return InvalidField("speed_step_mps",
                        absl::StrCat("(", opt_.speed_step_mps, ") gives ", n_, " speeds up to ",
                                     v_cap, " m/s; at most ", kMaxSpeeds));
  }
  return absl::OkStatus();
}

void PreviewDpSolver::RefreshCandidates() {
  for (; tables_seen_ < tables_->size(); ++tables_seen_) {
    const CostTable& t = tables_->table(tables_seen_);
    for (int j = 0; j < n_; ++j) {
      int lo = tables_seen_ == 0 ? n_ : cand_lo_[j], hi = tables_seen_ == 0 ? -1 : cand_hi_[j];
      for (int i = 0; i < n_; ++i) {
        if (t.stage[static_cast<size_t>(i) * n_ + j] == kInf) continue;
        lo = std::min(lo, i);
        hi = std::max(hi, i);
      }
      cand_lo_[j] = lo;
      cand_hi_[j] = hi;
    }
  }
}

void PreviewDpSolver::Columns(int64_t k, int64_t* lo, int64_t* hi) const {
  const double x_lo = in_.lead_pos_m[k] - in_.gap_hi_m[k];
  const double x_hi = in_.lead_pos_m[k] - in_.gap_lo_m[k];
  *lo = static_cast<int64_t>(std::floor(x_lo / grid_.dx + 1e-9));
  *hi = static_cast<int64_t>(std::ceil(x_hi / grid_.dx - 1e-9));
}

void PreviewDpSolver::FinishLayer(Layer* l) {
  l->flo.assign(n_, 1);
  l->fhi.assign(n_, 0);
  for (int j = 0; j < n_; ++j) {
    const float* row = &l->v[static_cast<size_t>(j) * l->nc];
    int a = 0, b = l->nc - 1;
    while (a <= b && row[a] == kInf) ++a;
    while (b >= a && row[b] == kInf) --b;
    if (a > b) continue;
    l->flo[j] = l->lo + a;
    l->fhi[j] = l->lo + b;
    for (int c = a; c <= b; ++c) res_.states += row[c] != kInf;
  }
}

void PreviewDpSolver::RelaxStage(int64_t st) {
  const int n = n_;
  int64_t lo, hi;
  Columns(st * m_, &lo, &hi);
  next_.lo = lo;
  next_.nc = static_cast<int>(std::max<int64_t>(0, hi - lo + 1));
  next_.v.assign(static_cast<size_t>(n) * next_.nc, kInf);
  // Midpoint of a transition from column c - s to column c: half column 2c - s.
  const int64_t h0 = 2 * next_.lo - 2 * (n - 1);
  if (!flat_) {
    half_ids_.resize(static_cast<size_t>(2 * next_.nc + 2 * (n - 1)));
    for (size_t h = 0; h < half_ids_.size(); ++h) {
      half_ids_[h] = tables_->IdAt(0.5 * grid_.dx * (h0 + static_cast<int64_t>(h)));
    }
    RefreshCandidates();
  }
  if (opt_.reconstruct && arg_.size() < next_.v.size()) arg_.resize(next_.v.size());
  for (int j = 0; j < n && next_.nc > 0; ++j) {
    float* best = &next_.v[static_cast<size_t>(j) * next_.nc];
    int32_t* ag = opt_.reconstruct ? &arg_[static_cast<size_t>(j) * next_.nc] : nullptr;
    for (int i = cand_lo_[j]; i <= cand_hi_[j]; ++i) {
      if (cur_.flo[i] > cur_.fhi[i]) continue;
      const int s = i + j;
      const int64_t ka = std::max(next_.lo, cur_.flo[i] + s);
      const int64_t kb = std::min(next_.lo + next_.nc - 1, cur_.fhi[i] + s);
      if (ka > kb) continue;
      const float* prow = &cur_.v[static_cast<size_t>(i) * cur_.nc];
      const int64_t off = next_.lo - s - cur_.lo;  // previous column of target column t
      res_.transitions += kb - ka + 1;
      // The hot loop; the decisions are tracked only when they are kept.
      auto relax = [&](int64_t ta, int64_t tb, float c) {
        if (!opt_.reconstruct) {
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
      if (flat_) {
        const float c = tables_->table(0).stage[static_cast<size_t>(i) * n + j];
        if (c != kInf) relax(ka - next_.lo, kb - next_.lo, c);
        continue;
      }
      // Runs of target columns whose midpoints share a grade bin.
      for (int64_t k = ka; k <= kb;) {
        const int id = half_ids_[2 * k - s - h0];
        int64_t k2 = k;
        while (k2 < kb && half_ids_[2 * (k2 + 1) - s - h0] == id) ++k2;
        const float c = tables_->table(id).stage[static_cast<size_t>(i) * n + j];
        if (c != kInf) relax(k - next_.lo, k2 - next_.lo, c);
        k = k2 + 1;
      }
    }
  }
  FinishLayer(&next_);
}

void PreviewDpSolver::KeepDecisions(int64_t st) {
  StagePolicy& sp = policy_[st];
  sp.flo = next_.flo;
  sp.offset.assign(n_, -1);
  int64_t total = 0;
  for (int j = 0; j < n_; ++j) {
    if (next_.flo[j] > next_.fhi[j]) continue;
    sp.offset[j] = total;
    total += next_.fhi[j] - next_.flo[j] + 1;
  }
  sp.change.resize(total);
  for (int j = 0; j < n_; ++j) {
    if (sp.offset[j] < 0) continue;
    const int32_t* ag = &arg_[static_cast<size_t>(j) * next_.nc + (next_.flo[j] - next_.lo)];
    int16_t* dst = &sp.change[sp.offset[j]];
    const int64_t len = next_.fhi[j] - next_.flo[j] + 1;
    for (int64_t c = 0; c < len; ++c) dst[c] = static_cast<int16_t>(ag[c] - j);
  }
}

absl::Status PreviewDpSolver::ChooseEnd() {
  const double x_lo_end = in_.lead_pos_m[steps_] - in_.gap_hi_m[steps_] - grid_.dx;
  const double x_hi_end = in_.lead_pos_m[steps_] - in_.gap_lo_m[steps_] + grid_.dx;
  double best_mpg = -1.0, best_fuel = 0.0, best_x = 0.0;
  const double density = w_->config().engine.fuel_density_g_per_l;
  const bool lead_moves = in_.lead_pos_m[steps_] > in_.lead_pos_m[0] + 1e-9;
  for (int i = 0; i < n_; ++i) {
    if (cur_.flo[i] > cur_.fhi[i]) continue;
    if (rest_steps_ == 0 && i != 0) continue;
    for (int64_t col = cur_.flo[i]; col <= cur_.fhi[i]; ++col) {
      const float v = cur_.v[static_cast<size_t>(i) * cur_.nc + (col - cur_.lo)];
      if (v == kInf) continue;
      double fuel = v, x = col * grid_.dx;
      if (rest_steps_ > 0) {
        x += 0.5 * i * grid_.dv * grid_.last_s;
        const float c = tables_->table(tables_->IdAt(0.5 * (col * grid_.dx + x))).last[i];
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
        best_i_ = i;
        best_col_ = col;
      }
    }
  }
  if (best_i_ < 0) {
    return absl::FailedPreconditionError(
        "no trajectory on the preview-DP lattice stays inside the corridor and ends at rest "
        "inside it; widen the corridor or refine speed_step_mps");
  }
  res_.fuel_g = best_fuel;
  res_.distance_m = best_x;
  res_.mpg = MilesPerGallon(std::max(0.0, best_x), best_fuel, density);
  res_.travel_time_s = steps_ * in_.dt_s;
  res_.end_gap_m = in_.lead_pos_m[steps_] - best_x;
  res_.stages = static_cast<int>(full_stages_ + (rest_steps_ > 0));
  res_.position_step_m = grid_.dx;
  return absl::OkStatus();
}

void PreviewDpSolver::Reconstruct() {
  // Speeds at the stage boundaries, back from the chosen end.
  std::vector<int> speed_idx(full_stages_ + 1);
  int j = best_i_;
  int64_t col = best_col_;
  for (int64_t st = full_stages_; st >= 1; --st) {
    speed_idx[st] = j;
    const StagePolicy& sp = policy_[st];
    const int i = j + sp.change[sp.offset[j] + (col - sp.flo[j])];
    col -= i + j;
    j = i;
  }
  speed_idx[0] = j;
  res_.speed_mps.assign(steps_ + 1, 0.0);
  res_.position_m.assign(steps_ + 1, 0.0);
  double x = 0.0;
  for (int64_t st = 0; st < full_stages_ + (rest_steps_ > 0); ++st) {
    const double v0 = speed_idx[st] * grid_.dv;
    const int len = st < full_stages_ ? m_ : rest_steps_;
    const double v1 = st < full_stages_ ? speed_idx[st + 1] * grid_.dv : 0.0;
    const double a = (v1 - v0) / (len * in_.dt_s);
    for (int q = 0; q <= len; ++q) {
      const double tau = q * in_.dt_s;
      res_.speed_mps[st * m_ + q] = v0 + a * tau;
      res_.position_m[st * m_ + q] = x + v0 * tau + 0.5 * a * tau * tau;
    }
    x += 0.5 * (v0 + v1) * len * in_.dt_s;
  }
}

absl::StatusOr<PreviewDpResult> PreviewDpSolver::Solve() {
  const auto t_start = std::chrono::steady_clock::now();
  RETURN_IF_ERROR(opt_.Validate());
  RETURN_IF_ERROR(in_.Validate());
  w_ = in_.world;
  RETURN_IF_ERROR(MakeGrid());
  tables_ = std::make_unique<CostTables>(*w_, in_.params, *in_.road, grid_, opt_.grade_sin_step);
  cand_lo_.resize(n_);
  cand_hi_.resize(n_);
  {
    int64_t lo, hi;
    Columns(0, &lo, &hi);
    cur_.lo = lo;
    cur_.nc = static_cast<int>(hi - lo + 1);
    cur_.v.assign(static_cast<size_t>(n_) * cur_.nc, kInf);
    cur_.v[static_cast<size_t>(0 - lo)] = 0.0f;  // at rest at position 0
    FinishLayer(&cur_);
  }
  if (opt_.reconstruct) policy_.resize(full_stages_ + 1);
  tables_->IdAt(0.0);
  RefreshCandidates();
  flat_ = in_.road->flat();
  for (int64_t st = 1; st <= full_stages_; ++st) {
    RelaxStage(st);
    if (opt_.reconstruct) KeepDecisions(st);
    std::swap(cur_, next_);
  }
  RETURN_IF_ERROR(ChooseEnd());
  if (opt_.reconstruct) Reconstruct();
  res_.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  return std::move(res_);
}

}  // namespace

absl::StatusOr<PreviewDpResult> SolvePreviewDp(const PreviewDpInput& in,
                                               const PreviewDpOptions& opt) {
  PreviewDpSolver solver(in, opt);
  return solver.Solve();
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
