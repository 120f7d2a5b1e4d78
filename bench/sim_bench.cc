#include "bench/sim_bench.h"

#include <benchmark/benchmark.h>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "fleet_sim/fleet.h"

namespace rpl::bench {
namespace {

// Keeps what each run measured instead of printing it.
class CollectingReporter : public benchmark::BenchmarkReporter {
 public:
  bool ReportContext(const Context&) override { return true; }
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& r : runs) {
      if (r.run_type != Run::RT_Iteration) continue;
      BenchFigure f;
      f.name = r.run_name.str();
      auto it = r.counters.find("items_per_second");
      f.steps_per_s = it != r.counters.end() ? static_cast<double>(it->second) : 0.0;
      f.ns_per_step = f.steps_per_s > 0 ? 1e9 / f.steps_per_s : 0.0;
      f.iterations = static_cast<long>(r.iterations);
      figures.push_back(f);
    }
  }
  std::vector<BenchFigure> figures;
};

}  // namespace

absl::StatusOr<std::vector<BenchFigure>> RunSimBench(const fleet_sim::SimConfig& config,
                                                     const std::vector<int>& batch_sizes,
                                                     double min_time_s) {
  using namespace fleet_sim;
  ASSIGN_OR_RETURN(DriveCycle cycle,
                   ResolveCycle("ftp75+hudds", config.vehicle.max_road_speed_kmh / 3.6));
  ASSIGN_OR_RETURN(std::shared_ptr<const World> world, World::Create(config, {cycle}));

  std::string min_time = absl::StrCat("--benchmark_min_time=", min_time_s);
  const char* argv[] = {"rpl-bench", min_time.c_str()};
  int argc = 2;
  benchmark::Initialize(&argc, const_cast<char**>(argv));
  benchmark::ClearRegisteredBenchmarks();
  for (int n : batch_sizes) {
    benchmark::RegisterBenchmark(absl::StrCat("sim_step/vehicles:", n).c_str(),
                                 [world, n, &config](benchmark::State& state) {
                                   Fleet fleet(world,
                                               MakeFleetSpecs(config, n, 1, 7, /*noise=*/true),
                                               /*auto_reset=*/true);
                                   std::vector<double> torque(n);
                                   std::vector<int> gear(n);
                                   StepOutputs out;
                                   out.Resize(n);
                                   for (auto _ : state) {
                                     fleet.SourceActions(torque.data(), gear.data());
                                     fleet.Step(torque.data(), gear.data(), &out);
                                     benchmark::DoNotOptimize(out.reward.data());
                                   }
                                   state.SetItemsProcessed(state.iterations() * n);
                                 })
        ->Unit(benchmark::kMicrosecond);
  }
  CollectingReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  benchmark::ClearRegisteredBenchmarks();
  for (size_t k = 0; k < reporter.figures.size() && k < batch_sizes.size(); ++k) {
    reporter.figures[k].vehicles = batch_sizes[k];
  }
  return reporter.figures;
}

}  // namespace rpl::bench
