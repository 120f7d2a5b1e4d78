// rpl report, rpl fleet up and rpl health: running and watching the system.
#include <signal.h>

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
#include "cli/fleet.h"
#include "cli/health.h"
#include "cli/report.h"
#include "common/signing.h"
#include "common/tls.h"
#include "fleet_sim/config.h"
#include "fleet_sim/cycle.h"
#include "nlohmann/json.hpp"

namespace rpl::cli {
namespace {

using nlohmann::json;

}  // namespace

void AddOpsCommands(CLI::App& app, Commands* commands) {
  // rpl report
  CLI::App* report = app.add_subcommand(
      "report", "Figure 3, Figure 4 and Table 2 (PNG and Markdown) from training runs");
  static cli::ReportOptions report_options;
  report
      ->add_option("DIR", report_options.dir, "An rpl train output directory, or a folder of them")
      ->required();
  report->add_option("--out", report_options.out_dir, "Output directory (default: DIR/report)");
  report->add_option("--config", report_options.sim_config,
                     "Simulator config (YAML); its observation has to be the state of every "
                     "run's policy (without --config: the defaults, each run on its own state)");
  report->add_option("--cycle", report_options.cycle, "Noise-free drive of Figure 4")
      ->capture_default_str();
  report
      ->add_option("--window-start", report_options.window_start_s,
                   "Figure 4's window: start, seconds into the drive")
      ->capture_default_str();
  report->add_option("--window", report_options.window_length_s, "Figure 4's window length, s")
      ->capture_default_str();

  // rpl fleet up
  CLI::App* fleet = app.add_subcommand("fleet", "The distributed system on this machine");
  fleet->require_subcommand(1);
  CLI::App* fleet_up = fleet->add_subcommand(
      "up", "Start rpl-replay, rpl-learner and the actors on loopback; Ctrl-C stops them all");
  static cli::FleetOptions fleet_options;
  fleet_up->add_option("--actors", fleet_options.actors, "Actor processes")
      ->capture_default_str()
      ->check(CLI::Range(1, 40));
  fleet_up
      ->add_option("--vehicles-per-actor", fleet_options.vehicles_per_actor,
                   "Vehicles in each actor process")
      ->capture_default_str()
      ->check(CLI::Range(1, 4096));
  fleet_up->add_option("--config", fleet_options.config_path,
                       "Fleet config (YAML; see deploy/config/fleet.yaml)");
  fleet_up->add_option("--out", fleet_options.out_dir,
                       "Output directory (default: the config's out_dir, runs/fleet)");
  fleet_up
      ->add_option("--duration", fleet_options.duration_s,
                   "Stop after this many seconds (default: until Ctrl-C)")
      ->check(CLI::NonNegativeNumber);
  fleet_up
      ->add_option("--progress-every", fleet_options.progress_period_s,
                   "Seconds between progress lines")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  static bool fleet_unsigned = false;
  fleet_up->add_flag(
      "--unsigned", fleet_unsigned,
      "Publish unsigned policies (default: sign with OUT/keys/policy_signing_key.pem)");
  fleet_up->add_flag("--prometheus", fleet_options.prometheus,
                     "Also start a Prometheus server scraping every process");
  fleet_up
      ->add_option("--dashboard", fleet_options.dashboard_address,
                   "The web dashboard's HOST:PORT (port 0: a free port; off: no dashboard)")
      ->capture_default_str();
  fleet_up->add_flag("--insecure", fleet_options.insecure,
                     "Plaintext gRPC between the processes (default: mutual TLS with "
                     "certificates made under OUT/certs)");
  fleet_up->add_option("--fleet", fleet_options.fleet, "The fleet's name in its certificates")
      ->capture_default_str();

  // rpl health
  CLI::App* health = app.add_subcommand(
      "health", "Probe a service (container / pod health checks): exit 0 healthy, 1 not");
  static std::string health_grpc, health_metrics, health_service;
  static double health_timeout_s = 3.0;
  health->add_option("--grpc", health_grpc,
                     "gRPC server host:port: grpc.health.v1 Check reports SERVING");
  health->add_option("--service", health_service,
                     "Service name for --grpc (default: the whole server)");
  health->add_option("--metrics", health_metrics,
                     "Metrics endpoint host:port: GET /metrics is 200");
  static TlsConfig health_tls;
  health->add_option("--tls-ca", health_tls.ca_file,
                     "For --grpc over TLS: the fleet CA certificate (PEM)");
  health->add_option("--tls-cert", health_tls.cert_file,
                     "For --grpc over TLS: a client certificate of the fleet CA (PEM)");
  health->add_option("--tls-key", health_tls.key_file, "For --grpc over TLS: its key (PEM)");
  health->add_option("--tls-server-name", health_tls.server_name,
                     "For --grpc over TLS: the name the server certificate must carry "
                     "(default: the host of --grpc)");
  health->add_option("--timeout", health_timeout_s, "Seconds per probe")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);

  commands->Add(report, [] {
    if (absl::Status s = cli::RunReport(report_options); !s.ok()) return Fail(s, "rpl report");
    return 0;
  });
  commands->Add(fleet_up, [] {
    fleet_options.sign = !fleet_unsigned;
    if (absl::Status s = cli::RunFleet(fleet_options); !s.ok()) return Fail(s, "rpl fleet up");
    return 0;
  });
  commands->Add(health, [] {
    if (health_grpc.empty() && health_metrics.empty()) {
      std::fprintf(stderr, "rpl health: give --grpc HOST:PORT and/or --metrics HOST:PORT\n");
      return 2;
    }
    const absl::Duration timeout = absl::Seconds(health_timeout_s);
    int rc = 0;
    if (!health_grpc.empty()) {
      absl::Status s = cli::CheckGrpcHealth(health_grpc, health_service, timeout, health_tls);
      std::printf("grpc %s: %s\n", health_grpc.c_str(),
                  s.ok() ? "SERVING" : std::string(s.message()).c_str());
      rc = ExitCodeOf(s);
    }
    if (!health_metrics.empty()) {
      absl::Status s = cli::CheckMetricsEndpoint(health_metrics, timeout);
      std::printf("metrics %s: %s\n", health_metrics.c_str(),
                  s.ok() ? "ok" : std::string(s.message()).c_str());
      if (rc == 0) rc = ExitCodeOf(s);
    }
    return rc;
  });
}

}  // namespace rpl::cli
