// The preview DP's cost tables (fleet_sim/preview_dp.h): for each grade bin of the road, the
// least fuel of every lattice transition between two speeds over one stage, from the lower
// convex envelope of the fuel rate over acceleration that some feasible gear gives. Internal to
// SolvePreviewDp.
#ifndef RPL_FLEET_SIM_PREVIEW_DP_COST_H_
#define RPL_FLEET_SIM_PREVIEW_DP_COST_H_

#include <cmath>
#include <limits>
#include <memory>
#include <unordered_map>
#include <vector>

#include "fleet_sim/road.h"
#include "fleet_sim/vehicle.h"
#include "fleet_sim/world.h"

namespace rpl::fleet_sim::internal {

inline constexpr float kInf = std::numeric_limits<float>::infinity();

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
                    double cos_lo, double sin_up, double cos_up, CostTable* t);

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
  // The table of grade bin `bin` (flat: the one table of a flat road), built when new.
  int Id(int bin, bool flat);

  const World& w_;
  const VehicleParams& p_;
  const RoadGrade& road_;
  const Grid& grid_;
  double sin_step_;
  std::unordered_map<int, int> ids_;
  std::vector<std::unique_ptr<CostTable>> tables_;
};

}  // namespace rpl::fleet_sim::internal

#endif  // RPL_FLEET_SIM_PREVIEW_DP_COST_H_
