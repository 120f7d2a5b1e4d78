#include "fleet_sim/engine.h"

#include <cmath>
#include <limits>
#include <map>
#include <numbers>

#include "absl/strings/str_cat.h"
#include "common/csv.h"
#include "common/data_dir.h"
#include "common/status_macros.h"
#include "fleet_sim/interp.h"
#include "fleet_sim/vecto_engine.h"

namespace rpl::fleet_sim {
namespace {

constexpr double kLowerHeatingValueJPerG = 42780.0;  // ADVISOR's diesel, J/g.
// Most torque rows of the repaired map (the source's axis extended down to the motoring torque):
// a finer torque step than that would take unbounded memory (and overflow the row count).
constexpr int kMaxTorqueRows = 10000;

// Pool-adjacent-violators: the least-squares non-decreasing fit of v, in place.
void MakeNonDecreasing(std::vector<double>& v) {
  struct Block {
    double sum;
    int count;
  };
  std::vector<Block> blocks;
  for (double x : v) {
    blocks.push_back({x, 1});
    while (blocks.size() > 1) {
      Block& b = blocks.back();
      Block& a = blocks[blocks.size() - 2];
      if (a.sum / a.count <= b.sum / b.count) break;
      a.sum += b.sum;
      a.count += b.count;
      blocks.pop_back();
    }
  }
  size_t k = 0;
  for (const Block& b : blocks) {
    for (int i = 0; i < b.count; ++i) v[k++] = b.sum / b.count;
  }
}

// Replaces each flat run of a non-decreasing v by a straight line between the values around
// it, so that v strictly increases. The ends of v stay where they are.
void MakeStrictlyIncreasing(std::vector<double>& v) {
  const int n = static_cast<int>(v.size());
  int p = 0;
  while (p < n) {
    int q = p;
    while (q + 1 < n && v[q + 1] <= v[p]) ++q;
    if (q > p) {
      // Anchors: the point before the run (or the run's first point) and the point after it
      // (or the run's last point).
      int a = p > 0 ? p - 1 : p;
      int b = q + 1 < n ? q + 1 : q;
      if (b > a && v[b] > v[a]) {
        for (int k = a + 1; k < b; ++k) v[k] = v[a] + (v[b] - v[a]) * (k - a) / double(b - a);
      }
    }
    p = q + 1;
  }
}

// The map's axes, table and full-load curve fit together, and the config's clean-region
// torque, idle and governed speeds lie inside the map; InvalidArgument naming what does not.
absl::Status CheckMapInputs(const EngineConfig& config, const std::vector<double>& rpm,
                            const std::vector<double>& torque_nm,
                            const std::vector<double>& fuel_g_per_s,
                            const std::vector<double>& full_load_rpm,
                            const std::vector<double>& full_load_nm) {
  const int nr = static_cast<int>(rpm.size());
  const int nts = static_cast<int>(torque_nm.size());
  if (nr < 2 || nts < 3)
    return absl::InvalidArgumentError("the map needs >= 2 speeds, >= 3 torques");
  if (fuel_g_per_s.size() != size_t(nr) * nts) {
    return absl::InvalidArgumentError("fuel table size does not match the axes");
  }
  if (full_load_rpm.size() < 2 || full_load_rpm.size() != full_load_nm.size()) {
    return absl::InvalidArgumentError("the full-load curve needs >= 2 points");
  }
  const double dt = torque_nm[1] - torque_nm[0];
  for (int j = 1; j < nts; ++j) {
    if (std::abs(torque_nm[j] - torque_nm[j - 1] - dt) > 1e-6 * std::max(1.0, dt) || dt <= 0) {
      return absl::InvalidArgumentError(
          absl::StrCat("torque axis is not uniform at ", torque_nm[j], " N*m"));
    }
  }
  for (int i = 1; i < nr; ++i) {
    if (rpm[i] <= rpm[i - 1]) return absl::InvalidArgumentError("rpm axis is not increasing");
  }
  if (config.clean_region_min_torque_nm <= torque_nm.front() ||
      config.clean_region_min_torque_nm > torque_nm.back()) {
    return absl::InvalidArgumentError(absl::StrCat("engine.clean_region_min_torque_nm (",
                                                   config.clean_region_min_torque_nm,
                                                   ") must lie inside the map's torque axis (",
                                                   torque_nm.front(), ", ", torque_nm.back(), "]"));
  }

  // The map's own speed grid may sit a fraction of an rpm off round numbers (the Cat file's
  // 699.963 ... 2399.738 rpm), hence the 1 rpm tolerance.
  if (config.idle_rpm < rpm.front() - 1.0 || config.governed_rpm > rpm.back() + 1.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "engine.idle_rpm (", config.idle_rpm, ") and engine.governed_rpm (", config.governed_rpm,
        ") must lie within the map's speeds [", rpm.front(), ", ", rpm.back(), "] rpm"));
  }
  return absl::OkStatus();
}

// Repairs one uniform-speed column of the fuel map in place (rows from torque t0 in steps of
// dt; the clean region from row jc) and adds to the report: 1. the clean region monotone, then
// strictly increasing; 3. below it, the Willans line from (motoring torque, 0) to its first
// point; 4. diagnostics: the Willans fit and the BSFC of the clean region at or below full load.
void RepairColumn(int jc, double t0, double dt, double tmot, double max_torque, double rpm,
                  std::vector<double>* column, EngineRepairReport* report) {
  std::vector<double>& col = *column;
  EngineRepairReport& rep = *report;
  const int nt = static_cast<int>(col.size());
  const double tc = t0 + jc * dt;
  // 1. Clean region: monotone, then strictly increasing.
  std::vector<double> clean(col.begin() + jc, col.end());
  std::vector<double> before = clean;
  MakeNonDecreasing(clean);
  MakeStrictlyIncreasing(clean);
  for (size_t k = 0; k < clean.size(); ++k) {
    double change = std::abs(clean[k] - before[k]);
    if (change > 1e-12) {
      ++rep.dip_cells_changed;
      rep.max_dip_change_g_per_s = std::max(rep.max_dip_change_g_per_s, change);
    }
    col[jc + k] = clean[k];
  }
  // 3. Low region: Willans line from (T_mot, 0) to the first clean point.
  for (int j = 0; j < jc; ++j) {
    double t = t0 + j * dt;
    col[j] = col[jc] * std::max(0.0, (t - tmot) / (tc - tmot));
    ++rep.low_region_cells_replaced;
  }
  // 4. Diagnostics: Willans fit and BSFC of the clean region at or below full load.
  internal::AddColumnDiagnostics(col.data(), jc, nt, t0, dt, max_torque, rpm,
                                 kLowerHeatingValueJPerG, &rep);
}

}  // namespace

absl::StatusOr<EngineModel> EngineModel::Load(const EngineConfig& config) {
  if (config.format == "vecto") return LoadVectoEngine(config);
  std::string map_path = ResolveDataPath(config.fuel_map);
  ASSIGN_OR_RETURN(CsvTable map, ReadNumericCsv(map_path, {"rpm", "torque_nm", "fuel_g_per_s"}));
  std::string fl_path = ResolveDataPath(config.full_load);
  ASSIGN_OR_RETURN(CsvTable fl, ReadNumericCsv(fl_path, {"rpm", "max_torque_nm"}, true));

  // Long form -> rectangular grid.
  std::map<double, std::map<double, double>> grid;
  for (size_t r = 0; r < map.rows.size(); ++r) {
    const auto& row = map.rows[r];
    if (row[0] <= 0.0 || row[2] < 0.0) {
      return absl::InvalidArgumentError(
          absl::StrCat(map_path, ":", r + 2, ": rpm must be > 0 and fuel_g_per_s >= 0, got ",
                       row[0], ", ", row[2]));
    }
    if (!grid[row[0]].emplace(row[1], row[2]).second) {
      return absl::InvalidArgumentError(absl::StrCat(
          map_path, ":", r + 2, ": duplicate grid point (", row[0], " rpm, ", row[1], " N*m)"));
    }
  }
  std::vector<double> rpm, torque;
  for (const auto& [t, f] : grid.begin()->second) torque.push_back(t);
  std::vector<double> fuel;
  for (const auto& [n, col] : grid) {
    if (col.size() != torque.size()) {
      return absl::InvalidArgumentError(
          absl::StrCat(map_path, ": not a full grid: ", col.size(), " torque points at ", n,
                       " rpm, ", torque.size(), " at ", grid.begin()->first, " rpm"));
    }
    size_t j = 0;
    for (const auto& [t, f] : col) {
      if (t != torque[j++]) {
        return absl::InvalidArgumentError(
            absl::StrCat(map_path, ": not a full grid: torque ", t, " N*m at ", n,
                         " rpm is not in the torque axis of ", grid.begin()->first, " rpm"));
      }
      fuel.push_back(f);
    }
    rpm.push_back(n);
  }
  std::vector<double> fl_rpm, fl_nm;
  for (size_t r = 0; r < fl.rows.size(); ++r) {
    if (!fl_rpm.empty() && fl.rows[r][0] <= fl_rpm.back()) {
      return absl::InvalidArgumentError(
          absl::StrCat(fl_path, ":", r + 2, ": rpm must be strictly increasing"));
    }
    if (fl.rows[r][1] <= 0.0) {
      return absl::InvalidArgumentError(
          absl::StrCat(fl_path, ":", r + 2, ": max_torque_nm must be > 0"));
    }
    fl_rpm.push_back(fl.rows[r][0]);
    fl_nm.push_back(fl.rows[r][1]);
  }
  auto model = Build(config, rpm, torque, fuel, fl_rpm, fl_nm);
  if (!model.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(map_path, ": ", model.status().message()));
  }
  return model;
}

absl::StatusOr<EngineModel> EngineModel::Build(const EngineConfig& config,
                                               const std::vector<double>& rpm,
                                               const std::vector<double>& torque_nm,
                                               const std::vector<double>& fuel_g_per_s,
                                               const std::vector<double>& full_load_rpm,
                                               const std::vector<double>& full_load_nm) {
  RETURN_IF_ERROR(
      CheckMapInputs(config, rpm, torque_nm, fuel_g_per_s, full_load_rpm, full_load_nm));
  const int nr = static_cast<int>(rpm.size());
  const int nts = static_cast<int>(torque_nm.size());
  const double dt = torque_nm[1] - torque_nm[0];
  EngineModel m;
  m.idle_rpm_ = config.idle_rpm;
  m.governed_rpm_ = config.governed_rpm;
  m.nr_ = nr;
  m.rpm0_ = rpm.front();
  m.rpm_last_ = rpm.back();
  const double drpm = (rpm.back() - rpm.front()) / (nr - 1);
  m.inv_drpm_ = 1.0 / drpm;

  // Motoring torque from the FMEP model on the uniform speed grid.
  const double vd_m3 = config.displacement_l * 1e-3;
  std::vector<double> urpm(nr);
  m.motoring_torque_.resize(nr);
  m.max_torque_.resize(nr);
  double min_motoring = 0.0;
  for (int i = 0; i < nr; ++i) {
    urpm[i] = m.rpm0_ + i * drpm;
    double sp = 2.0 * config.stroke_m * urpm[i] / 60.0;
    double fmep_pa = 1e3 * (config.fmep_c0_kpa + config.fmep_c1_kpa_per_mps * sp +
                            config.fmep_c2_kpa_per_mps2 * sp * sp);
    m.motoring_torque_[i] = -fmep_pa * vd_m3 / (4.0 * std::numbers::pi);
    m.max_torque_[i] = Interp(full_load_rpm, full_load_nm, urpm[i]);
    min_motoring = std::min(min_motoring, m.motoring_torque_[i]);
  }

  // Extend the torque axis downward to cover the motoring torque, and upward by one row
  // (linear extrapolation of the last segment) where full load exceeds the map's top torque.
  const double ext_rows = std::max(0.0, std::ceil((torque_nm.front() - min_motoring) / dt));
  if (!(ext_rows + nts + 1 <= kMaxTorqueRows)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "torque step ", dt, " N*m is too fine: covering the motoring torque (", min_motoring,
        " N*m) from the map's lowest torque (", torque_nm.front(), " N*m) takes ", ext_rows,
        " more rows, more than ", kMaxTorqueRows, " in all"));
  }
  const int ext = static_cast<int>(ext_rows);
  double max_full_load = *std::max_element(m.max_torque_.begin(), m.max_torque_.end());
  const int top = max_full_load > torque_nm.back() ? 1 : 0;
  m.nt_ = nts + ext + top;
  m.t0_ = torque_nm.front() - ext * dt;
  m.inv_dt_ = 1.0 / dt;
  const int jc = ext + static_cast<int>(std::ceil(
                           (config.clean_region_min_torque_nm - torque_nm.front()) / dt - 1e-9));

  m.fuel_.assign(size_t(nr) * m.nt_, 0.0);
  EngineRepairReport& rep = m.report_;
  rep.speeds = nr;
  rep.willans_efficiency_min = std::numeric_limits<double>::infinity();
  rep.willans_efficiency_max = 0.0;
  rep.min_bsfc_g_per_kwh = std::numeric_limits<double>::infinity();
  for (int i = 0; i < nr; ++i) {
    // Resample the source column onto the uniform speed.
    int s = std::clamp(
        static_cast<int>(std::upper_bound(rpm.begin(), rpm.end(), urpm[i]) - rpm.begin()) - 1, 0,
        nr - 2);
    double w = std::clamp((urpm[i] - rpm[s]) / (rpm[s + 1] - rpm[s]), 0.0, 1.0);
    std::vector<double> col(m.nt_, 0.0);
    for (int j = 0; j < nts; ++j) {
      double f =
          (1 - w) * fuel_g_per_s[size_t(s) * nts + j] + w * fuel_g_per_s[size_t(s + 1) * nts + j];
      col[ext + j] = f;
    }
    if (i == 0) rep.source_idle_fuel_g_per_s = col[ext];
    if (top) col[ext + nts] = 2 * col[ext + nts - 1] - col[ext + nts - 2];

    RepairColumn(jc, m.t0_, dt, m.motoring_torque_[i], m.max_torque_[i], urpm[i], &col, &rep);
    std::copy(col.begin(), col.end(), m.fuel_.begin() + size_t(i) * m.nt_);
  }

  for (int i = 0; i < nr; ++i) {
    m.peak_torque_nm_ = std::max(m.peak_torque_nm_, m.max_torque_[i]);
    m.max_fuel_g_per_s_ = std::max(m.max_fuel_g_per_s_, m.FuelRateGPerS(urpm[i], m.max_torque_[i]));
  }
  m.idle_fuel_g_per_s_ = m.FuelRateGPerS(config.idle_rpm, 0.0);
  // No column with a Willans line: 0, as for a report never filled.
  if (!(rep.willans_efficiency_max > 0)) rep.willans_efficiency_min = 0.0;
  rep.idle_fuel_g_per_s = m.idle_fuel_g_per_s_;
  rep.motoring_torque_at_idle_nm = m.MotoringTorqueNm(config.idle_rpm);
  rep.motoring_torque_at_governed_nm = m.MotoringTorqueNm(config.governed_rpm);
  return m;
}

namespace internal {

void AddColumnDiagnostics(const double* fuel_g_per_s, int j0, int nt, double t0, double dt,
                          double max_torque_nm, double rpm, double lhv_j_per_g,
                          EngineRepairReport* report) {
  EngineRepairReport& rep = *report;
  const double omega = rpm * std::numbers::pi / 30.0;
  double sx = 0, sy = 0, sxx = 0, sxy = 0;
  int n = 0;
  for (int j = j0; j < nt; ++j) {
    const double t = t0 + j * dt, f = fuel_g_per_s[j];
    if (t > max_torque_nm) break;
    sx += t;
    sy += f;
    sxx += t * t;
    sxy += t * f;
    ++n;
    if (t <= 0) continue;
    const double bsfc = f / (t * omega) * 3.6e6;
    if (bsfc < rep.min_bsfc_g_per_kwh) {
      rep.min_bsfc_g_per_kwh = bsfc;
      rep.min_bsfc_rpm = rpm;
      rep.min_bsfc_torque_nm = t;
    }
  }
  // A column whose fuel does not rise with torque has no Willans line (a flat map, say).
  const double spread = n * sxx - sx * sx;
  const double slope = n >= 2 && spread > 0 ? (n * sxy - sx * sy) / spread : 0.0;  // g/s per N*m
  if (slope > 0) {
    const double eff = omega / (slope * lhv_j_per_g);
    rep.willans_efficiency_min = std::min(rep.willans_efficiency_min, eff);
    rep.willans_efficiency_max = std::max(rep.willans_efficiency_max, eff);
  }
}

}  // namespace internal

}  // namespace rpl::fleet_sim
