// Piecewise-linear interpolation over a table, shared by the engine readers.
#ifndef RPL_FLEET_SIM_INTERP_H_
#define RPL_FLEET_SIM_INTERP_H_

#include <algorithm>
#include <cstddef>
#include <vector>

namespace rpl::fleet_sim {

// Linear interpolation of y(x) at q with x ascending; clamps outside [x0, xn].
inline double Interp(const std::vector<double>& x, const std::vector<double>& y, double q) {
  if (q <= x.front()) return y.front();
  if (q >= x.back()) return y.back();
  auto it = std::upper_bound(x.begin(), x.end(), q);
  size_t i = static_cast<size_t>(it - x.begin()) - 1;
  double w = (q - x[i]) / (x[i + 1] - x[i]);
  return y[i] + w * (y[i + 1] - y[i]);
}

}  // namespace rpl::fleet_sim

#endif  // RPL_FLEET_SIM_INTERP_H_
