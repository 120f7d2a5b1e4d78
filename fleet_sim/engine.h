// The engine: a fuel-rate map over (speed, torque), the full-load (maximum torque) curve and
// the motoring (closed-throttle) torque, on uniform grids for O(1) bilinear look-ups.
//
// The source map (Caterpillar 3126E from NREL ADVISOR) is not usable as it is below 101 N*m
// and its motoring curve is a doubtful correlation (data/PROVENANCE.md). Load() repairs it:
//  1. Clean region (torque >= clean_region_min_torque_nm): a pool-adjacent-violators pass
//     makes fuel non-decreasing in torque at every speed (removes the extrapolation dips);
//     any flat run it leaves is re-interpolated between its neighbours, so fuel strictly rises.
//  2. Motoring torque from a friction-mean-effective-pressure model of the 7.2 L engine:
//     T_mot = -FMEP * V_d / (4 pi), FMEP = c0 + c1*Sp + c2*Sp^2 (Sp mean piston speed).
//  3. Low region (below the clean region, down to the motoring torque): a Willans line, the
//     straight line from zero fuel at the motoring torque (where a real engine's Willans line
//     crosses zero) to the first clean map point. The grid is extended below 0 N*m for it.
//  4. A Willans-line least-squares fit of the clean region is kept as a diagnostic (its slope
//     gives the marginal indicated efficiency reported in the README).
//
// A map in VECTO's format (engine.format: vecto; .vmap scattered points and a .vfld full-load
// and motoring curve) is not repaired: VECTO maps are certified measurements that cover the
// motoring region. It is triangulated (fleet_sim/delaunay.h), interpolated as VECTO does it and
// resampled onto the same kind of uniform grid (fleet_sim/vecto_engine.h, BuildVecto()); the
// motoring and full-load torques come from the .vfld.
// An EngineModel is immutable after construction and safe to share between threads.
#ifndef RPL_FLEET_SIM_ENGINE_H_
#define RPL_FLEET_SIM_ENGINE_H_

#include <algorithm>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "fleet_sim/config.h"
#include "fleet_sim/delaunay.h"

namespace rpl::fleet_sim {

// What the repair changed, for the README and for tests.
struct EngineRepairReport {
  // False for a VECTO map, which is used as it is; the fields below that describe changes
  // are then 0, the others describe the resampled map.
  bool repaired = true;
  int speeds = 0;
  int dip_cells_changed = 0;  // clean-region cells raised/lowered by the monotone pass
  double max_dip_change_g_per_s = 0.0;
  int low_region_cells_replaced = 0;      // cells below the clean region (incl. the new rows)
  double idle_fuel_g_per_s = 0.0;         // repaired map at idle speed, 0 N*m
  double source_idle_fuel_g_per_s = 0.0;  // the source's lowest-torque value at idle speed
  double motoring_torque_at_idle_nm = 0.0;
  double motoring_torque_at_governed_nm = 0.0;
  double min_bsfc_g_per_kwh = 0.0;  // within the clean region at or below full load
  double min_bsfc_rpm = 0.0;
  double min_bsfc_torque_nm = 0.0;
  double willans_efficiency_min = 0.0;  // marginal indicated efficiency of the clean region
  double willans_efficiency_max = 0.0;
};

// How a VECTO map was resampled onto the uniform grid, for the README and for tests. The
// errors compare the grid's bilinear look-up (FuelRateGPerS) with the triangulation's value,
// between the motoring and the full-load torque.
struct VectoMapReport {
  int map_points = 0;
  int triangles = 0;
  int hull_points = 0;
  bool covers_convex_hull = false;
  int full_load_points = 0;
  double grid_rpm_step = 0.0;
  double grid_torque_step_nm = 0.0;
  int grid_nodes = 0;
  // Grid nodes above the full-load or below the motoring torque (each speed's column
  // continued linearly there), and nodes between the two outside the map's convex hull
  // (VECTO's extrapolation, DelaunayMap::Extrapolate).
  int grid_nodes_outside_envelope = 0;
  int envelope_nodes_extrapolated = 0;
  // At the .vmap's own points inside the envelope (where the triangulation is the data).
  int error_points = 0;
  double max_error_at_map_points_g_per_s = 0.0;
  double max_rel_error_at_map_points = 0.0;  // relative to the point's fuel rate, if > 0
  // At 10000 points drawn uniformly (fixed seed) over speed, then torque in
  // (motoring, full load].
  int random_points = 0;
  double max_error_random_g_per_s = 0.0;
  double rms_error_random_g_per_s = 0.0;
  // PT1 time constants of the .vfld (0 and 0 if it has none), s. Not used by the simulator.
  double pt1_min_s = 0.0;
  double pt1_max_s = 0.0;
};

class EngineModel {
 public:
  // Reads the fuel map (columns rpm,torque_nm,fuel_g_per_s; a full rectangular grid) and the
  // full-load curve (columns rpm,max_torque_nm[,...]) named in `config`, resolved against the
  // data directory, and repairs the map as described above. Errors name the file and line.
  // With engine.format: vecto the files are a VECTO .vmap and .vfld instead
  // (fleet_sim/vecto_engine.h); errors name the file and line there too.
  static absl::StatusOr<EngineModel> Load(const EngineConfig& config);

  // An empty model; only Load() and Build() make usable ones.
  EngineModel() = default;

  // Builds from in-memory tables: fuel_g_per_s[i * torque_nm.size() + j] at (rpm[i],
  // torque_nm[j]); full_load_nm over full_load_rpm. Both axes ascending; torque uniform.
  static absl::StatusOr<EngineModel> Build(const EngineConfig& config,
                                           const std::vector<double>& rpm,
                                           const std::vector<double>& torque_nm,
                                           const std::vector<double>& fuel_g_per_s,
                                           const std::vector<double>& full_load_rpm,
                                           const std::vector<double>& full_load_nm);

  // Builds from a VECTO map: `fuel_g_per_h` triangulated over (x = rpm, y = torque_nm), and
  // the .vfld's full-load and motoring torques over full_load_rpm (ascending, >= 2 points).
  // The map is resampled onto a uniform grid of config.vecto_grid_rpm_step over the .vfld's
  // speeds and config.vecto_grid_torque_step_nm from the lowest motoring torque to the
  // highest full-load torque (0 N*m on a grid row). Nodes between the motoring and the
  // full-load torque take the map's interpolation, or VECTO's extrapolation
  // (DelaunayMap::Extrapolate) outside its convex hull; nodes beyond those torques, which no
  // look-up returns but the cells crossing the curves blend in, continue each speed's column
  // linearly. Defined in vecto_engine.cc.
  static absl::StatusOr<EngineModel> BuildVecto(const EngineConfig& config,
                                                const DelaunayMap& fuel_g_per_h,
                                                const std::vector<double>& full_load_rpm,
                                                const std::vector<double>& full_load_nm,
                                                const std::vector<double>& motoring_nm,
                                                const std::vector<double>& pt1_s = {});

  double idle_rpm() const { return idle_rpm_; }
  double governed_rpm() const { return governed_rpm_; }

  // Full-load torque at `rpm` (clamped to the map's speed range), N*m.
  double MaxTorqueNm(double rpm) const { return MaxTorqueAt(Index(rpm)); }
  // Motoring torque (negative) at `rpm`, N*m.
  double MotoringTorqueNm(double rpm) const { return MotoringTorqueAt(Index(rpm)); }

  // A position on the speed axis, computed once and reused by the *At() look-ups below.
  struct SpeedIndex {
    int i;
    double fx;
  };
  SpeedIndex Index(double rpm) const {
    double x = (std::clamp(rpm, rpm0_, rpm_last_) - rpm0_) * inv_drpm_;
    int i = std::min(static_cast<int>(x), nr_ - 2);
    return {i, x - i};
  }
  double MaxTorqueAt(SpeedIndex s) const {
    return max_torque_[s.i] + s.fx * (max_torque_[s.i + 1] - max_torque_[s.i]);
  }
  double MotoringTorqueAt(SpeedIndex s) const {
    return motoring_torque_[s.i] + s.fx * (motoring_torque_[s.i + 1] - motoring_torque_[s.i]);
  }
  // Fuel rate in g/s at (speed, torque); torque is clamped to [motoring, full load] first. At
  // or below the motoring torque the injectors are cut: 0 g/s.
  double FuelRateAt(SpeedIndex s, double torque_nm) const {
    if (torque_nm <= MotoringTorqueAt(s)) return 0.0;
    double y = (std::min(torque_nm, MaxTorqueAt(s)) - t0_) * inv_dt_;
    y = std::clamp(y, 0.0, static_cast<double>(nt_ - 1));
    int j = std::min(static_cast<int>(y), nt_ - 2);
    double fy = y - j;
    const double* row0 = &fuel_[s.i * nt_ + j];
    const double* row1 = row0 + nt_;
    double f0 = row0[0] + fy * (row0[1] - row0[0]);
    double f1 = row1[0] + fy * (row1[1] - row1[0]);
    return f0 + s.fx * (f1 - f0);
  }
  double FuelRateGPerS(double rpm, double torque_nm) const {
    return FuelRateAt(Index(rpm), torque_nm);
  }

  double IdleFuelGPerS() const { return idle_fuel_g_per_s_; }
  // Largest fuel rate on the full-load curve (the reward's normaliser), g/s.
  double MaxFuelRateGPerS() const { return max_fuel_g_per_s_; }
  // Largest full-load torque over speed, N*m.
  double PeakTorqueNm() const { return peak_torque_nm_; }
  const EngineRepairReport& repair_report() const { return report_; }
  // Whether the model came from a VECTO map; vecto_report() is all zero otherwise.
  bool from_vecto() const { return !report_.repaired; }
  const VectoMapReport& vecto_report() const { return vecto_report_; }

  // The repaired grid, for inspection and tests.
  int num_speeds() const { return nr_; }
  int num_torques() const { return nt_; }
  double grid_rpm(int i) const { return rpm0_ + i / inv_drpm_; }
  double grid_torque_nm(int j) const { return t0_ + j / inv_dt_; }
  double grid_fuel_g_per_s(int i, int j) const { return fuel_[i * nt_ + j]; }

 private:
  double idle_rpm_ = 0, governed_rpm_ = 0;
  double rpm0_ = 0, rpm_last_ = 0, inv_drpm_ = 0;
  double t0_ = 0, inv_dt_ = 0;
  int nr_ = 0, nt_ = 0;
  std::vector<double> fuel_;             // nr_ x nt_
  std::vector<double> max_torque_;       // nr_
  std::vector<double> motoring_torque_;  // nr_
  double idle_fuel_g_per_s_ = 0, max_fuel_g_per_s_ = 0, peak_torque_nm_ = 0;
  EngineRepairReport report_;
  VectoMapReport vecto_report_;
};

namespace internal {

// Adds one uniform-speed column's diagnostics to `report`: the least BSFC over rows j0 .. nt-1
// of positive torque at or below `max_torque_nm` (row j at t0 + j * dt), and the Willans line's
// efficiency (fuel energy at `lhv_j_per_g` over work) fitted over the same rows.
void AddColumnDiagnostics(const double* fuel_g_per_s, int j0, int nt, double t0, double dt,
                          double max_torque_nm, double rpm, double lhv_j_per_g,
                          EngineRepairReport* report);

}  // namespace internal

}  // namespace rpl::fleet_sim

#endif  // RPL_FLEET_SIM_ENGINE_H_
