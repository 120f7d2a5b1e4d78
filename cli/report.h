// `rpl report DIR`: the paper's figures and table from training runs. DIR is one `rpl train`
// output directory or a folder of them (each holding curve.csv, a policy file and, after a
// finished run, table2.json). Writes into OUT (default DIR/report):
//   figure3.png   evaluated MPG per training cycle: the baseline and every run (Figure 3)
//   figure4.png   a window of one noise-free drive: speed, gear and wheel torque of the
//                 baseline and of every run's selected policy (Figure 4)
//   table2.md     Table 2: every run's rows (25 noisy runs per cycle), the baseline once per cycle
//   report.md     the three together, with the commands behind them
//   traces/       the per-step CSVs behind Figure 4; figure3.gp, figure4.gp the gnuplot scripts
// Needs gnuplot (Debian's gnuplot-nox).
#ifndef RPL_CLI_REPORT_H_
#define RPL_CLI_REPORT_H_

#include <string>

#include "absl/status/status.h"

namespace rpl::cli {

struct ReportOptions {
  std::string dir;
  // Output directory; empty: DIR/report.
  std::string out_dir;
  // Simulator config (YAML); empty: defaults. Must be the one the runs were trained with.
  std::string sim_config;
  // The noise-free drive of Figure 4 and of the baseline line of Figure 3.
  std::string cycle = "ftp75+hudds";
  // Figure 4's window, seconds into the drive.
  double window_start_s = 120.0;
  double window_length_s = 200.0;
};

// Errors: DIR without any training output (NotFound), a bad policy file or config (naming it),
// gnuplot missing or failing (FailedPrecondition / Internal, naming the script).
absl::Status RunReport(const ReportOptions& options);

}  // namespace rpl::cli

#endif  // RPL_CLI_REPORT_H_
