// The per-step trace of one truck of a Fleet (`rpl eval --trace FILE`, `rpl report`'s Figure 4):
// a CSV with the lead's and the truck's speed, gap, desired and actual acceleration, gear,
// engine speed and torque, wheel and brake torque, fuel rate, reward and its terms.
#ifndef RPL_FLEET_SIM_TRACE_H_
#define RPL_FLEET_SIM_TRACE_H_

#include <fstream>
#include <string>

#include "absl/status/status.h"
#include "fleet_sim/fleet.h"

namespace rpl::fleet_sim {

class TraceWriter {
 public:
  // Opens `path` (truncating it) and writes the header. InvalidArgument when it cannot.
  absl::Status Open(const std::string& path);
  bool is_open() const { return out_.is_open(); }
  // One row for truck `i` after a Step(): `a_des_mps2` is the driver's demand before the step.
  void Write(const Fleet& fleet, int i, double a_des_mps2, const StepOutputs& out);
  // Closes the file; InternalError naming it if a write failed.
  absl::Status Close();

 private:
  std::string path_;
  std::ofstream out_;
};

}  // namespace rpl::fleet_sim

#endif  // RPL_FLEET_SIM_TRACE_H_
