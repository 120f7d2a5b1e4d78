// rpl inspect: the engine map (repaired, or resampled from VECTO data) or the cycles.

#include <cstdio>
#include <iostream>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "cli/commands.h"
#include "common/signing.h"
#include "common/tls.h"
#include "fleet_sim/config.h"
#include "fleet_sim/cycle.h"
#include "fleet_sim/world.h"
#include "nlohmann/json.hpp"

namespace rpl::cli {
namespace {

using nlohmann::json;

int RunInspect(const std::string& what, const std::string& config_path, bool as_json) {
  auto config = LoadConfig(config_path);
  if (!config.ok()) return Fail(config.status());
  const double cap = config->vehicle.max_road_speed_kmh / 3.6;
  if (what == "cycles") {
    json list = json::array();
    for (const std::string& name : fleet_sim::KnownCycleNames()) {
      auto c = fleet_sim::ResolveCycle(name, cap);
      if (!c.ok()) return Fail(c.status());
      list.push_back({{"name", name},
                      {"duration_s", c->duration_s()},
                      {"distance_km", c->DistanceM() / 1000.0},
                      {"max_speed_kmh", c->max_speed_mps() * 3.6}});
    }
    if (as_json) {
      std::cout << list.dump() << "\n";
    } else {
      for (const auto& c : list) {
        std::printf("%-16s %7.0f s %9.3f km  max %6.1f km/h\n",
                    c["name"].get<std::string>().c_str(), c["duration_s"].get<double>(),
                    c["distance_km"].get<double>(), c["max_speed_kmh"].get<double>());
      }
    }
    return 0;
  }
  auto world = fleet_sim::World::Create(*config, {fleet_sim::DriveCycle("none", 1.0, {0, 0})});
  if (!world.ok()) return Fail(world.status());
  const auto& e = (*world)->engine();
  const auto& r = e.repair_report();
  json j = {{"format", config->engine.format}, {"speeds", r.speeds}};
  if (e.from_vecto()) {
    // Used as it is: VECTO maps are certified and cover the motoring region.
    const auto& v = e.vecto_report();
    j["repair"] = "none (VECTO map, used as it is)";
    j["vecto"] = {{"map_points", v.map_points},
                  {"triangles", v.triangles},
                  {"hull_points", v.hull_points},
                  {"covers_convex_hull", v.covers_convex_hull},
                  {"full_load_points", v.full_load_points},
                  {"grid_rpm_step", v.grid_rpm_step},
                  {"grid_torque_step_nm", v.grid_torque_step_nm},
                  {"grid_nodes", v.grid_nodes},
                  {"grid_nodes_outside_envelope", v.grid_nodes_outside_envelope},
                  {"envelope_nodes_extrapolated", v.envelope_nodes_extrapolated},
                  {"error_points", v.error_points},
                  {"max_error_at_map_points_g_per_s", v.max_error_at_map_points_g_per_s},
                  {"max_rel_error_at_map_points", v.max_rel_error_at_map_points},
                  {"random_points", v.random_points},
                  {"max_error_random_g_per_s", v.max_error_random_g_per_s},
                  {"rms_error_random_g_per_s", v.rms_error_random_g_per_s},
                  {"pt1_min_s", v.pt1_min_s},
                  {"pt1_max_s", v.pt1_max_s}};
  } else {
    j["dip_cells_changed"] = r.dip_cells_changed;
    j["max_dip_change_g_per_s"] = r.max_dip_change_g_per_s;
    j["low_region_cells_replaced"] = r.low_region_cells_replaced;
  }
  j.update(json{{"idle_rpm", e.idle_rpm()},
                {"governed_rpm", e.governed_rpm()},
                {"idle_fuel_g_per_s", r.idle_fuel_g_per_s},
                {"source_idle_fuel_g_per_s", r.source_idle_fuel_g_per_s},
                {"motoring_torque_at_idle_nm", r.motoring_torque_at_idle_nm},
                {"motoring_torque_at_governed_nm", r.motoring_torque_at_governed_nm},
                {"min_bsfc_g_per_kwh", r.min_bsfc_g_per_kwh},
                {"min_bsfc_rpm", r.min_bsfc_rpm},
                {"min_bsfc_torque_nm", r.min_bsfc_torque_nm},
                {"willans_efficiency_min", r.willans_efficiency_min},
                {"willans_efficiency_max", r.willans_efficiency_max},
                {"max_fuel_g_per_s", e.MaxFuelRateGPerS()},
                {"peak_torque_nm", e.PeakTorqueNm()},
                {"max_wheel_torque_nm", (*world)->max_wheel_torque_nm()}});
  std::cout << (as_json ? j.dump() : j.dump(2)) << "\n";
  return 0;
}

}  // namespace

void AddInspectCommand(CLI::App& app, Commands* commands) {
  static bool as_json = false;
  // rpl inspect
  CLI::App* inspect = app.add_subcommand(
      "inspect", "Show the engine map (repaired, or resampled from VECTO data) or the cycles");
  static std::string what = "engine", inspect_config;
  inspect->add_option("what", what, "engine | cycles")
      ->check(CLI::IsMember({"engine", "cycles"}))
      ->capture_default_str();
  inspect->add_option("--config", inspect_config, "Simulator config (YAML)");
  inspect->add_flag("--json", as_json, "Print JSON");

  commands->Add(inspect, [] { return RunInspect(what, inspect_config, as_json); });
}

}  // namespace rpl::cli
