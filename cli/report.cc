#include "cli/report.h"

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/status_macros.h"
#include "fleet_sim/config.h"
#include "fleet_sim/eval.h"
#include "learner/agent_eval.h"
#include "nlohmann/json.hpp"

namespace rpl::cli {
namespace {

namespace fs = std::filesystem;

struct Run {
  fs::path dir;
  std::string label;         // "rpl (rpl_small)"
  fs::path policy;           // best_policy.rplw, else policy.rplw
  learner::AgentPolicy agent;
};

// gnuplot's quoting: a single-quoted string with quotes doubled.
std::string Quote(const std::string& s) {
  std::string out = "'";
  for (char c : s) {
    out += c;
    if (c == '\'') out += '\'';
  }
  return out + "'";
}

absl::Status Gnuplot(const fs::path& script) {
  const std::string path = script.string();
  pid_t pid = fork();
  if (pid < 0) return absl::InternalError("fork failed");
  if (pid == 0) {
    execlp("gnuplot", "gnuplot", path.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  if (WIFEXITED(status) && WEXITSTATUS(status) == 127) {
    return absl::FailedPreconditionError(
        "gnuplot is not installed (apt-get install gnuplot-nox; scripts/setup.sh does)");
  }
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
    return absl::InternalError(absl::StrCat("gnuplot failed on ", path));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::vector<Run>> FindRuns(const fs::path& dir) {
  std::vector<fs::path> dirs;
  std::error_code ec;
  if (fs::exists(dir / "curve.csv")) {
    dirs.push_back(dir);
  } else if (fs::is_directory(dir, ec)) {
    for (const auto& e : fs::directory_iterator(dir, ec)) {
      if (e.is_directory() && fs::exists(e.path() / "curve.csv")) dirs.push_back(e.path());
    }
    std::sort(dirs.begin(), dirs.end());
  }
  if (dirs.empty()) {
    return absl::NotFoundError(absl::StrCat(
        dir.string(), ": no training output (curve.csv) in it or in its folders"));
  }
  std::vector<Run> runs;
  for (const fs::path& d : dirs) {
    Run r;
    r.dir = d;
    r.policy = fs::exists(d / "best_policy.rplw") ? d / "best_policy.rplw" : d / "policy.rplw";
    ASSIGN_OR_RETURN(r.agent, learner::LoadAgentPolicy(r.policy.string()));
    r.label = absl::StrCat(policy::AgentKindName(r.agent.kind), " (", d.filename().string(), ")");
    runs.push_back(std::move(r));
  }
  return runs;
}

absl::Status Figure3(const std::vector<Run>& runs, double baseline_mpg, const fs::path& out) {
  std::ofstream gp(out / "figure3.gp");
  gp << "set terminal pngcairo noenhanced size 900,500 font 'Sans,11'\n"
     << "set output " << Quote((out / "figure3.png").string()) << "\n"
     << "set datafile separator ','\nset key bottom right\nset grid\n"
     << "set xlabel 'training cycle (noisy FTP-75+HUDDS)'\n"
     << "set ylabel 'evaluated MPG (noise-free, mode action)'\n"
     << "plot " << baseline_mpg << " with lines dt 2 lw 2 lc rgb 'black' title 'baseline'";
  for (const Run& r : runs) {
    // A truck that did not finish the drive scores 0: left out of the plot.
    gp << ", " << Quote((r.dir / "curve.csv").string())
       << " using 1:($3 > 0 ? $3 : 1/0) every ::1 with linespoints pt 7 ps 0.4 lw 1.5 title "
       << Quote(r.label);
  }
  gp << "\n";
  gp.close();
  return Gnuplot(out / "figure3.gp");
}

absl::Status Figure4(const std::vector<Run>& runs, const fleet_sim::SimConfig& sim,
                     const ReportOptions& o, const fs::path& out) {
  fs::create_directories(out / "traces");
  std::vector<std::pair<std::string, fs::path>> traces;
  fleet_sim::EvalOptions eo;
  eo.cycle = o.cycle;
  eo.runs = 1;
  eo.noise = false;
  eo.trace_path = (out / "traces" / "baseline.csv").string();
  RETURN_IF_ERROR(fleet_sim::RunEvaluation(sim, eo).status());
  traces.push_back({"baseline", eo.trace_path});
  for (size_t i = 0; i < runs.size(); ++i) {
    eo.trace_path = (out / "traces" / absl::StrCat("run", i, ".csv")).string();
    fleet_sim::SimConfig run_sim = sim;
    if (o.sim_config.empty()) {
      run_sim.observation = policy::ObservationModeName(runs[i].agent.observation());
    }
    RETURN_IF_ERROR(learner::EvaluateAgent(run_sim, runs[i].agent, eo).status());
    traces.push_back({runs[i].label, eo.trace_path});
  }
  const double x0 = o.window_start_s, x1 = o.window_start_s + o.window_length_s;
  std::ofstream gp(out / "figure4.gp");
  gp << "set terminal pngcairo noenhanced size 1000,900 font 'Sans,11'\n"
     << "set output " << Quote((out / "figure4.png").string()) << "\n"
     << "set datafile separator ','\nset grid\nset key outside right\n"
     << "set xrange [" << x0 << ":" << x1 << "]\n"
     << "set multiplot layout 3,1 title " << Quote(absl::StrCat(o.cycle, ", noise-free, ", x0,
                                                                "-", x1, " s"))
     << "\n";
  auto panel = [&](const char* ylabel, const char* column, bool lead) {
    gp << "set ylabel '" << ylabel << "'\nplot ";
    bool first = true;
    if (lead) {
      gp << Quote(traces[0].second.string()) << " using 1:2 every ::1 with lines dt 2 lc rgb "
         << "'gray40' title 'lead vehicle'";
      first = false;
    }
    // The same colour for a policy in every panel: black for the baseline.
    static constexpr const char* kColours[] = {"black",   "#e41a1c", "#377eb8", "#4daf4a",
                                               "#984ea3", "#ff7f00", "#a65628", "#f781bf"};
    for (size_t k = 0; k < traces.size(); ++k) {
      gp << (first ? "" : ", ") << Quote(traces[k].second.string()) << " using 1:" << column
         << " every ::1 with lines lw " << (k == 0 ? 2.5 : 1.5) << " lc rgb '"
         << kColours[k % 8] << "' title " << Quote(traces[k].first);
      first = false;
    }
    gp << "\n";
  };
  panel("speed (m/s)", "3", true);
  panel("gear", "7", false);
  gp << "set xlabel 'time (s)'\n";
  panel("wheel torque (N m)", "10", false);
  gp << "unset multiplot\n";
  gp.close();
  return Gnuplot(out / "figure4.gp");
}

// Table 2 from every run's table2.json: the baseline's rows once per cycle, then the runs'.
absl::StatusOr<std::string> Table2(const std::vector<Run>& runs, std::vector<std::string>* notes) {
  std::vector<std::string> cycles;
  std::map<std::string, nlohmann::json> baseline;
  std::map<std::string, std::vector<std::pair<std::string, nlohmann::json>>> rows;
  for (const Run& r : runs) {
    std::ifstream in(r.dir / "table2.json");
    if (!in) {
      notes->push_back(absl::StrCat(r.label, ": no table2.json (the run did not finish)"));
      continue;
    }
    nlohmann::json j = nlohmann::json::parse(in, nullptr, false);
    if (j.is_discarded() || !j.is_array()) {
      return absl::InvalidArgumentError(
          absl::StrCat((r.dir / "table2.json").string(), ": not a JSON array of Table 2 rows"));
    }
    for (const auto& row : j) {
      if (!row.contains("cycle") || !row.contains("policy") || !row.contains("mpg_mean")) {
        return absl::InvalidArgumentError(
            absl::StrCat((r.dir / "table2.json").string(), ": a row without cycle/policy/mpg_mean"));
      }
      const std::string cycle = row["cycle"];
      if (std::find(cycles.begin(), cycles.end(), cycle) == cycles.end()) cycles.push_back(cycle);
      if (row["policy"] == "baseline") {
        baseline.emplace(cycle, row);
      } else {
        rows[cycle].push_back({absl::StrCat(row["policy"].get<std::string>(), " — ",
                                            r.dir.filename().string()),
                               row});
      }
    }
  }
  std::ostringstream md;
  md << "| cycle | policy | runs | MPG | vs baseline | accel RMSE (m/s²) | shifts | travel time (s) |\n"
     << "|---|---|---|---|---|---|---|---|\n";
  auto line = [&](const std::string& cycle, const std::string& policy, const nlohmann::json& r,
                  double base) {
    md << absl::StrFormat("| %s | %s | %d | %.3f ± %.3f | %+.2f %% | %.3f | %.1f | %.1f |\n", cycle,
                          policy, r.value("runs", 0), r.value("mpg_mean", 0.0),
                          r.value("mpg_std", 0.0),
                          base > 0 ? 100.0 * (r.value("mpg_mean", 0.0) / base - 1.0) : 0.0,
                          r.value("accel_rmse", 0.0), r.value("shifts_mean", 0.0),
                          r.value("travel_time_s_mean", 0.0));
  };
  for (const std::string& c : cycles) {
    const double base = baseline.count(c) ? baseline[c].value("mpg_mean", 0.0) : 0.0;
    if (baseline.count(c)) line(c, "baseline", baseline[c], base);
    for (const auto& [policy, r] : rows[c]) line(c, policy, r, base);
  }
  return md.str();
}

}  // namespace

absl::Status RunReport(const ReportOptions& o) {
  if (!(o.window_length_s > 0) || o.window_start_s < 0) {
    return absl::InvalidArgumentError("the window needs a start >= 0 and a length > 0");
  }
  const fs::path dir(o.dir);
  const fs::path out = o.out_dir.empty() ? dir / "report" : fs::path(o.out_dir);
  ASSIGN_OR_RETURN(std::vector<Run> runs, FindRuns(dir));
  fleet_sim::SimConfig sim;
  if (!o.sim_config.empty()) {
    ASSIGN_OR_RETURN(sim, fleet_sim::LoadSimConfig(o.sim_config));
  }
  // With --config every run's policy has to read the state it gives (its observation);
  // without, each run is evaluated on the state its policy reads (Figure4).
  if (!o.sim_config.empty()) {
    ASSIGN_OR_RETURN(const policy::ObservationMode mode,
                     policy::ParseObservationMode(sim.observation));
    for (const Run& r : runs) {
      if (absl::Status s = policy::CheckPolicyObservation(r.agent, mode); !s.ok()) {
        return absl::InvalidArgumentError(
            absl::StrCat(r.policy.string(), ": ", s.message(), " (--config ", o.sim_config, ")"));
      }
    }
  }
  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec) return absl::InvalidArgumentError(absl::StrCat(out.string(), ": ", ec.message()));

  fleet_sim::EvalOptions eo;
  eo.cycle = o.cycle;
  eo.runs = 1;
  eo.noise = false;
  ASSIGN_OR_RETURN(fleet_sim::EvalResult base, fleet_sim::RunEvaluation(sim, eo));
  RETURN_IF_ERROR(Figure3(runs, base.mpg_mean, out));
  RETURN_IF_ERROR(Figure4(runs, sim, o, out));
  std::vector<std::string> notes;
  ASSIGN_OR_RETURN(std::string table, Table2(runs, &notes));
  {
    std::ofstream t(out / "table2.md", std::ios::trunc);
    t << table;
  }
  std::ofstream md(out / "report.md", std::ios::trunc);
  md << "# Report: " << dir.string() << "\n\n"
     << "Written by `rpl report " << dir.string() << "`. Runs:\n\n";
  for (const Run& r : runs) md << "- " << r.label << ": `" << r.dir.string() << "`, policy `"
                               << r.policy.filename().string() << "`\n";
  md << "\n## Figure 3: evaluated MPG per training cycle\n\nBaseline (noise-free " << o.cycle
     << "): " << absl::StrFormat("%.4f", base.mpg_mean) << " MPG.\n\n![Figure 3](figure3.png)\n\n"
     << "## Figure 4: speed, gear and wheel torque, " << o.window_start_s << "–"
     << o.window_start_s + o.window_length_s << " s of the noise-free " << o.cycle
     << "\n\n![Figure 4](figure4.png)\n\n## Table 2 (noisy runs)\n\n"
     << table << "\n";
  for (const std::string& n : notes) md << "- " << n << "\n";
  if (!md) return absl::InternalError(absl::StrCat((out / "report.md").string(), ": cannot write"));
  std::printf("rpl report: %zu run(s); wrote %s/{figure3.png,figure4.png,table2.md,report.md}\n",
              runs.size(), out.string().c_str());
  return absl::OkStatus();
}

}  // namespace rpl::cli
