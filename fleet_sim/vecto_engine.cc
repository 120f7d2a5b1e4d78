#include "fleet_sim/vecto_engine.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <map>
#include <numbers>
#include <random>
#include <sstream>
#include <utility>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/data_dir.h"
#include "common/status_macros.h"
#include "fleet_sim/interp.h"

namespace rpl::fleet_sim {
namespace {

// VECTO's reference diesel ("Diesel CI", FuelTypes.csv: NCV 42700 kJ/kg), J/g.
constexpr double kVectoDieselLhvJPerG = 42700.0;
// Most nodes of the resampled grid (8 bytes each).
constexpr double kMaxGridNodes = 4e6;
// Random points of the resampling-error measurement, and their fixed seed.
constexpr int kRandomErrorPoints = 10000;
constexpr uint64_t kRandomErrorSeed = 20240611;
// Torque step over which the map's slope at the envelope's edges is taken, N*m.
constexpr double kEdgeSlopeDeltaNm = 0.01;

// One VECTO CSV file: the normalised header names and the data rows with their line numbers.
struct VectoCsv {
  std::string path;
  int header_line = 0;
  std::vector<std::string> columns;
  std::vector<std::vector<std::string>> rows;
  std::vector<int> lines;
};

std::string Trim(std::string_view s) {
  const size_t b = s.find_first_not_of(" \t\r\n");
  if (b == std::string_view::npos) return "";
  const size_t e = s.find_last_not_of(" \t\r\n");
  return std::string(s.substr(b, e - b + 1));
}

// A header cell as VECTO matches it: units in [...] and '<' '>' removed, trimmed; lower case.
std::string HeaderName(const std::string& cell) {
  std::string out;
  for (size_t i = 0; i < cell.size(); ++i) {
    if (cell[i] == '[') {
      size_t close = cell.find(']', i);
      if (close != std::string::npos) {
        i = close;
        continue;
      }
    }
    if (cell[i] == '<' || cell[i] == '>') continue;
    out.push_back(cell[i]);
  }
  return absl::AsciiStrToLower(Trim(out));
}

bool ParseNumber(const std::string& cell, double* v) {
  if (cell.empty()) return false;
  const char* begin = cell.c_str();
  char* end = nullptr;
  errno = 0;
  *v = std::strtod(begin, &end);
  return end == begin + cell.size() && errno != ERANGE && std::isfinite(*v);
}

std::vector<std::string> SplitCells(const std::string& line) {
  std::vector<std::string> cells;
  size_t start = 0;
  while (true) {
    size_t comma = line.find(',', start);
    cells.push_back(Trim(std::string_view(line).substr(start, comma - start)));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return cells;
}

absl::StatusOr<VectoCsv> ReadVectoCsv(const std::string& path, const std::string& expected) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": cannot open file"));
  std::stringstream buffer;
  buffer << in.rdbuf();
  std::string text = buffer.str();
  if (text.rfind("\xEF\xBB\xBF", 0) == 0) text.erase(0, 3);
  VectoCsv csv;
  csv.path = path;
  std::istringstream lines(text);
  std::string line;
  for (int line_no = 1; std::getline(lines, line); ++line_no) {
    if (size_t hash = line.find('#'); hash != std::string::npos) line.erase(hash);
    if (Trim(line).empty()) continue;
    std::vector<std::string> cells = SplitCells(line);
    if (csv.header_line == 0) {
      csv.header_line = line_no;
      bool all_numbers = true;
      for (const std::string& cell : cells) {
        double v;
        all_numbers = all_numbers && ParseNumber(cell, &v);
        csv.columns.push_back(HeaderName(cell));
      }
      if (all_numbers) {
        return absl::InvalidArgumentError(absl::StrCat(
            path, ":", line_no, ": the first line is data, expected the header '", expected, "'"));
      }
      for (size_t i = 0; i < csv.columns.size(); ++i) {
        for (size_t j = 0; j < i; ++j) {
          if (!csv.columns[i].empty() && csv.columns[i] == csv.columns[j]) {
            return absl::InvalidArgumentError(
                absl::StrCat(path, ":", line_no, ": column '", csv.columns[i], "' appears twice"));
          }
        }
      }
      continue;
    }
    if (cells.size() != csv.columns.size()) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, ":", line_no, ": expected ", csv.columns.size(),
                       " cells as in the header, got ", cells.size()));
    }
    csv.rows.push_back(std::move(cells));
    csv.lines.push_back(line_no);
  }
  if (csv.header_line == 0) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": no header line, expected '", expected, "'"));
  }
  return csv;
}

// Index of the first column named one of `names` (normalised), or an error naming names[0].
absl::StatusOr<int> FindColumn(const VectoCsv& csv, const std::vector<std::string>& names,
                               const std::string& expected) {
  for (size_t i = 0; i < csv.columns.size(); ++i) {
    if (std::find(names.begin(), names.end(), csv.columns[i]) != names.end()) {
      return static_cast<int>(i);
    }
  }
  return absl::InvalidArgumentError(absl::StrCat(
      csv.path, ":", csv.header_line, ": no column '", names[0], "' in the header (columns: ",
      absl::StrJoin(csv.columns, ", "), "; expected '", expected, "')"));
}

absl::StatusOr<double> Cell(const VectoCsv& csv, size_t row, int col) {
  double v;
  if (!ParseNumber(csv.rows[row][col], &v)) {
    return absl::InvalidArgumentError(absl::StrCat(csv.path, ":", csv.lines[row], ": column '",
                                                   csv.columns[col], "' value '",
                                                   csv.rows[row][col], "' is not a number"));
  }
  return v;
}

// The full-load curve: >= 2 points with increasing speeds, each with a motoring torque <= 0
// below full load, and PT1 time constants (if any) for every point.
absl::Status CheckVectoCurves(const std::vector<double>& full_load_rpm,
                              const std::vector<double>& full_load_nm,
                              const std::vector<double>& motoring_nm,
                              const std::vector<double>& pt1_s) {
  const size_t nfl = full_load_rpm.size();
  if (nfl < 2 || full_load_nm.size() != nfl || motoring_nm.size() != nfl ||
      (!pt1_s.empty() && pt1_s.size() != nfl)) {
    return absl::InvalidArgumentError(
        "the full-load curve needs >= 2 points, each with full-load and motoring torque");
  }
  for (size_t i = 0; i < nfl; ++i) {
    if (i > 0 && !(full_load_rpm[i] > full_load_rpm[i - 1])) {
      return absl::InvalidArgumentError("the full-load curve's speeds must increase");
    }
    if (!(motoring_nm[i] <= 0) || !(full_load_nm[i] > motoring_nm[i])) {
      return absl::InvalidArgumentError(absl::StrCat(
          "at ", full_load_rpm[i], " rpm the motoring torque must be <= 0 and below full load"));
    }
  }
  return absl::OkStatus();
}

// One speed's column of the grid, in g/s, from the map in g/h: inside the envelope the map's
// interpolation (or VECTO's extrapolation where it has no points), outside it the column
// continued linearly beyond the edges.
void ResampleColumn(const DelaunayMap& fuel_g_per_h, double rpm, double tfl, double tmot, double t0,
                    double dt, int nt, double* column, VectoMapReport* report) {
  VectoMapReport& vr = *report;
  // Nodes outside the envelope are never looked up, only blended into the cells its edges
  // cross: continue this speed's column linearly beyond the edges (slope of the last
  // piece), so that the blend there is the map's value on the edge.
  const double delta = std::min(kEdgeSlopeDeltaNm, 0.5 * (tfl - tmot));
  const double f_top = fuel_g_per_h.Evaluate(rpm, tfl);
  const double slope_top = (f_top - fuel_g_per_h.Evaluate(rpm, tfl - delta)) / delta;
  const double f_bottom = fuel_g_per_h.Evaluate(rpm, tmot);
  const double slope_bottom = (fuel_g_per_h.Evaluate(rpm, tmot + delta) - f_bottom) / delta;
  for (int j = 0; j < nt; ++j) {
    const double t = t0 + j * dt;
    double z;
    if (t > tfl) {
      z = f_top + (t - tfl) * slope_top;
      ++vr.grid_nodes_outside_envelope;
    } else if (t < tmot) {
      z = f_bottom + (t - tmot) * slope_bottom;
      ++vr.grid_nodes_outside_envelope;
    } else if (std::optional<double> inside = fuel_g_per_h.Interpolate(rpm, t)) {
      z = *inside;
    } else {
      // Where the engine runs but the map has no points: what VECTO computes there.
      z = fuel_g_per_h.Extrapolate(rpm, t);
      ++vr.envelope_nodes_extrapolated;
    }
    column[j] = z / 3600.0;
  }
}

// The resampled grid's error against the map: at the map's own points inside the envelope and
// at kRandomErrorPoints random points of it.
void MeasureResamplingError(const EngineModel& m, const DelaunayMap& fuel_g_per_h, double r0,
                            double r1, VectoMapReport* report) {
  VectoMapReport& vr = *report;
  // Resampling error at the map's own points inside the envelope ...
  for (const DelaunayMap::Point& p : fuel_g_per_h.points()) {
    if (p.x < r0 || p.x > r1) continue;
    const EngineModel::SpeedIndex s = m.Index(p.x);
    if (!(p.y > m.MotoringTorqueAt(s)) || p.y > m.MaxTorqueAt(s)) continue;
    const double truth = p.z / 3600.0, err = std::abs(m.FuelRateAt(s, p.y) - truth);
    ++vr.error_points;
    vr.max_error_at_map_points_g_per_s = std::max(vr.max_error_at_map_points_g_per_s, err);
    if (truth > 0)
      vr.max_rel_error_at_map_points = std::max(vr.max_rel_error_at_map_points, err / truth);
  }
  // ... and at random points.
  std::mt19937_64 rng(kRandomErrorSeed);
  auto uniform = [&rng] { return (rng() >> 11) * 0x1.0p-53; };
  double sum2 = 0;
  for (int k = 0; k < kRandomErrorPoints; ++k) {
    const double rpm = r0 + uniform() * (r1 - r0);
    const EngineModel::SpeedIndex s = m.Index(rpm);
    const double lo = m.MotoringTorqueAt(s), hi = m.MaxTorqueAt(s);
    const double t = hi - uniform() * (hi - lo);  // in (lo, hi]
    if (!(t > lo)) continue;
    const double err = std::abs(m.FuelRateAt(s, t) - fuel_g_per_h.Evaluate(rpm, t) / 3600.0);
    vr.max_error_random_g_per_s = std::max(vr.max_error_random_g_per_s, err);
    sum2 += err * err;
    ++vr.random_points;
  }
  if (vr.random_points > 0) vr.rms_error_random_g_per_s = std::sqrt(sum2 / vr.random_points);
}

}  // namespace

absl::StatusOr<std::vector<VectoFuelMapPoint>> ReadVectoFuelMap(const std::string& path) {
  const std::string expected = "engine speed [rpm], torque [Nm], fuel consumption [g/h]";
  ASSIGN_OR_RETURN(VectoCsv csv, ReadVectoCsv(path, expected));
  ASSIGN_OR_RETURN(int c_rpm, FindColumn(csv, {"engine speed"}, expected));
  ASSIGN_OR_RETURN(int c_t, FindColumn(csv, {"torque"}, expected));
  ASSIGN_OR_RETURN(int c_f, FindColumn(csv, {"fuel consumption"}, expected));
  std::vector<VectoFuelMapPoint> points;
  std::map<std::pair<double, double>, int> seen;
  for (size_t r = 0; r < csv.rows.size(); ++r) {
    VectoFuelMapPoint p;
    ASSIGN_OR_RETURN(p.rpm, Cell(csv, r, c_rpm));
    ASSIGN_OR_RETURN(p.torque_nm, Cell(csv, r, c_t));
    ASSIGN_OR_RETURN(p.fuel_g_per_h, Cell(csv, r, c_f));
    p.line = csv.lines[r];
    if (!(p.rpm > 0)) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, ":", p.line, ": engine speed must be > 0 rpm, got ", p.rpm));
    }
    if (!(p.fuel_g_per_h >= 0)) {
      return absl::InvalidArgumentError(absl::StrCat(
          path, ":", p.line, ": fuel consumption must be >= 0 g/h, got ", p.fuel_g_per_h));
    }
    auto [it, fresh] = seen.emplace(std::make_pair(p.rpm, p.torque_nm), p.line);
    if (!fresh) {
      return absl::InvalidArgumentError(absl::StrCat(path, ":", p.line, ": duplicate point (",
                                                     p.rpm, " rpm, ", p.torque_nm,
                                                     " Nm), first on line ", it->second));
    }
    points.push_back(p);
  }
  if (points.size() < 3) {
    return absl::InvalidArgumentError(absl::StrCat(
        path, ": a fuel map needs at least 3 points to triangulate, got ", points.size()));
  }
  return points;
}

absl::StatusOr<std::vector<VectoFullLoadPoint>> ReadVectoFullLoad(const std::string& path) {
  const std::string expected =
      "engine speed [rpm], full load torque [Nm], motoring torque [Nm][, PT1 [s]]";
  ASSIGN_OR_RETURN(VectoCsv csv, ReadVectoCsv(path, expected));
  ASSIGN_OR_RETURN(int c_rpm, FindColumn(csv, {"engine speed", "n"}, expected));
  ASSIGN_OR_RETURN(int c_fl, FindColumn(csv, {"full load torque", "mfull"}, expected));
  ASSIGN_OR_RETURN(int c_mot, FindColumn(csv, {"motoring torque", "mdrag"}, expected));
  const int c_pt1 = FindColumn(csv, {"pt1"}, expected).value_or(-1);
  std::vector<VectoFullLoadPoint> points;
  for (size_t r = 0; r < csv.rows.size(); ++r) {
    VectoFullLoadPoint p;
    ASSIGN_OR_RETURN(p.rpm, Cell(csv, r, c_rpm));
    ASSIGN_OR_RETURN(p.full_load_nm, Cell(csv, r, c_fl));
    ASSIGN_OR_RETURN(p.motoring_nm, Cell(csv, r, c_mot));
    if (c_pt1 >= 0) {
      ASSIGN_OR_RETURN(p.pt1_s, Cell(csv, r, c_pt1));
    }
    p.line = csv.lines[r];
    auto fail = [&](const std::string& what) {
      return absl::InvalidArgumentError(absl::StrCat(path, ":", p.line, ": ", what));
    };
    if (!(p.rpm > 0)) return fail(absl::StrCat("engine speed must be > 0 rpm, got ", p.rpm));
    if (!(p.motoring_nm <= 0)) {
      return fail(absl::StrCat("motoring torque must be <= 0 Nm, got ", p.motoring_nm));
    }
    if (!(p.full_load_nm >= 0) || !(p.full_load_nm > p.motoring_nm)) {
      return fail(
          absl::StrCat("full load torque must be >= 0 Nm and above the motoring torque, got ",
                       p.full_load_nm, " and ", p.motoring_nm));
    }
    if (c_pt1 >= 0 && !(p.pt1_s >= 0)) {
      return fail(absl::StrCat("PT1 must be >= 0 s, got ", p.pt1_s));
    }
    points.push_back(p);
  }
  if (points.size() < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": a full-load curve needs at least 2 rows, got ", points.size()));
  }
  std::stable_sort(points.begin(), points.end(),
                   [](const auto& a, const auto& b) { return a.rpm < b.rpm; });
  for (size_t i = 1; i < points.size(); ++i) {
    if (points[i].rpm == points[i - 1].rpm) {
      return absl::InvalidArgumentError(absl::StrCat(
          path, ":", std::max(points[i].line, points[i - 1].line),
          ": a second row for engine speed ", points[i].rpm, " rpm (the other on line ",
          std::min(points[i].line, points[i - 1].line), ")"));
    }
  }
  return points;
}

absl::StatusOr<EngineModel> LoadVectoEngine(const EngineConfig& config) {
  const std::string map_path = ResolveDataPath(config.fuel_map);
  ASSIGN_OR_RETURN(std::vector<VectoFuelMapPoint> map, ReadVectoFuelMap(map_path));
  const std::string fl_path = ResolveDataPath(config.full_load);
  ASSIGN_OR_RETURN(std::vector<VectoFullLoadPoint> fl, ReadVectoFullLoad(fl_path));

  std::vector<DelaunayMap::Point> points;
  for (const VectoFuelMapPoint& p : map) points.push_back({p.rpm, p.torque_nm, p.fuel_g_per_h});
  auto tri = DelaunayMap::Triangulate(points);
  if (!tri.ok()) {
    return absl::Status(tri.status().code(), absl::StrCat(map_path, ": ", tri.status().message()));
  }
  std::vector<double> rpm, full_load, motoring, pt1;
  for (const VectoFullLoadPoint& p : fl) {
    rpm.push_back(p.rpm);
    full_load.push_back(p.full_load_nm);
    motoring.push_back(p.motoring_nm);
    if (p.pt1_s >= 0) pt1.push_back(p.pt1_s);
  }
  auto model = EngineModel::BuildVecto(config, *tri, rpm, full_load, motoring, pt1);
  if (!model.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat(map_path, " with ", fl_path, ": ", model.status().message()));
  }
  return model;
}

absl::StatusOr<EngineModel> EngineModel::BuildVecto(const EngineConfig& config,
                                                    const DelaunayMap& fuel_g_per_h,
                                                    const std::vector<double>& full_load_rpm,
                                                    const std::vector<double>& full_load_nm,
                                                    const std::vector<double>& motoring_nm,
                                                    const std::vector<double>& pt1_s) {
  RETURN_IF_ERROR(CheckVectoCurves(full_load_rpm, full_load_nm, motoring_nm, pt1_s));
  const size_t nfl = full_load_rpm.size();
  const double drpm_step = config.vecto_grid_rpm_step, dt = config.vecto_grid_torque_step_nm;
  if (!(drpm_step > 0) || !(dt > 0)) {
    return absl::InvalidArgumentError(
        "engine.vecto_grid_rpm_step and engine.vecto_grid_torque_step_nm must be > 0");
  }
  const double r0 = full_load_rpm.front(), r1 = full_load_rpm.back();
  if (config.idle_rpm < r0 - 1.0 || config.governed_rpm > r1 + 1.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "engine.idle_rpm (", config.idle_rpm, ") and engine.governed_rpm (", config.governed_rpm,
        ") must lie within the full-load curve's speeds [", r0, ", ", r1, "] rpm"));
  }
  const double tmin = *std::min_element(motoring_nm.begin(), motoring_nm.end());
  const double tmax = *std::max_element(full_load_nm.begin(), full_load_nm.end());
  if (!(tmax > 0)) return absl::InvalidArgumentError("the full-load torque is 0 at every speed");
  // 0 N*m on a grid row (VECTO maps have a row of points there and fuel bends at it).
  const double below_zero_rows = std::ceil(-tmin / dt - 1e-9);
  const double t0 = -below_zero_rows * dt;
  const double nr_d = std::max(2.0, std::ceil((r1 - r0) / drpm_step - 1e-9) + 1);
  const double nt_d = std::max(3.0, std::ceil((tmax - t0) / dt - 1e-9) + 1);
  if (!(nr_d * nt_d <= kMaxGridNodes)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "engine.vecto_grid_rpm_step (", drpm_step, ") and engine.vecto_grid_torque_step_nm (", dt,
        ") are too fine: ", nr_d, " x ", nt_d, " grid nodes, more than ", kMaxGridNodes));
  }

  EngineModel m;
  m.idle_rpm_ = config.idle_rpm;
  m.governed_rpm_ = config.governed_rpm;
  m.nr_ = static_cast<int>(nr_d);
  m.nt_ = static_cast<int>(nt_d);
  m.rpm0_ = r0;
  m.rpm_last_ = r1;
  const double drpm = (r1 - r0) / (m.nr_ - 1);
  m.inv_drpm_ = 1.0 / drpm;
  m.t0_ = t0;
  m.inv_dt_ = 1.0 / dt;
  m.max_torque_.resize(m.nr_);
  m.motoring_torque_.resize(m.nr_);
  m.fuel_.assign(size_t(m.nr_) * m.nt_, 0.0);
  VectoMapReport& vr = m.vecto_report_;
  for (int i = 0; i < m.nr_; ++i) {
    const double rpm = r0 + i * drpm;
    const double tfl = Interp(full_load_rpm, full_load_nm, rpm);
    const double tmot = Interp(full_load_rpm, motoring_nm, rpm);
    m.max_torque_[i] = tfl;
    m.motoring_torque_[i] = tmot;
    ResampleColumn(fuel_g_per_h, rpm, tfl, tmot, t0, dt, m.nt_, &m.fuel_[size_t(i) * m.nt_], &vr);
  }

  // Diagnostics of the resampled map, as for a repaired one.
  EngineRepairReport& rep = m.report_;
  rep.repaired = false;
  rep.speeds = m.nr_;
  rep.min_bsfc_g_per_kwh = std::numeric_limits<double>::infinity();
  rep.willans_efficiency_min = std::numeric_limits<double>::infinity();
  rep.willans_efficiency_max = 0.0;
  for (int i = 0; i < m.nr_; ++i) {
    const double rpm = r0 + i * drpm;
    internal::AddColumnDiagnostics(&m.fuel_[size_t(i) * m.nt_], static_cast<int>(below_zero_rows),
                                   m.nt_, t0, dt, m.max_torque_[i], rpm, kVectoDieselLhvJPerG,
                                   &rep);
    m.peak_torque_nm_ = std::max(m.peak_torque_nm_, m.max_torque_[i]);
    m.max_fuel_g_per_s_ = std::max(m.max_fuel_g_per_s_, m.FuelRateGPerS(rpm, m.max_torque_[i]));
  }
  m.idle_fuel_g_per_s_ = m.FuelRateGPerS(config.idle_rpm, 0.0);
  // No column with a Willans line: 0, as for a report never filled.
  if (!(rep.willans_efficiency_max > 0)) rep.willans_efficiency_min = 0.0;
  rep.idle_fuel_g_per_s = m.idle_fuel_g_per_s_;
  rep.source_idle_fuel_g_per_s = fuel_g_per_h.Evaluate(config.idle_rpm, 0.0) / 3600.0;
  rep.motoring_torque_at_idle_nm = m.MotoringTorqueNm(config.idle_rpm);
  rep.motoring_torque_at_governed_nm = m.MotoringTorqueNm(config.governed_rpm);

  vr.map_points = static_cast<int>(fuel_g_per_h.points().size());
  vr.triangles = static_cast<int>(fuel_g_per_h.triangles().size());
  vr.hull_points = static_cast<int>(fuel_g_per_h.hull().size());
  vr.covers_convex_hull = fuel_g_per_h.CoversConvexHull();
  vr.full_load_points = static_cast<int>(nfl);
  vr.grid_rpm_step = drpm;
  vr.grid_torque_step_nm = dt;
  vr.grid_nodes = m.nr_ * m.nt_;
  if (!pt1_s.empty()) {
    vr.pt1_min_s = *std::min_element(pt1_s.begin(), pt1_s.end());
    vr.pt1_max_s = *std::max_element(pt1_s.begin(), pt1_s.end());
  }
  MeasureResamplingError(m, fuel_g_per_h, r0, r1, &vr);
  return m;
}

}  // namespace rpl::fleet_sim
