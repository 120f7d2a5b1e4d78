// `rpl fleet up`: the whole distributed system on this machine as separate processes on
// loopback: rpl-replay, rpl-learner, N rpl-actor processes of V vehicles each and, optionally,
// a Prometheus server scraping all of them.
//
// Start-up order: replay (its gRPC and metrics addresses are read from its stdout), then the
// learner (pointed at the replay), then the actors (pointed at the learner's PolicyService), then
// Prometheus. Each component's config is written to OUT/config/<name>.yaml: the section of the
// fleet config for that component (deploy/config/fleet.yaml) plus the keys the fleet sets
// (addresses, DDS domain, agent, ids, paths). Every child runs in its own process group, so a
// terminal's Ctrl-C reaches only the launcher, which then stops the children in the order that
// loses nothing: actors (they flush their experience), learner (checkpoint), replay
// (checkpoint), Prometheus. A child that exits on its own stops the fleet with an error naming
// it and its log. Logs: OUT/logs/<name>.out and .err. Addresses: OUT/fleet.json. Without
// CYCLONEDDS_URI in the environment, DDS runs on loopback only (OUT/config/cyclonedds.xml).
//
// Web dashboard: the launcher itself serves one self-contained page (no external assets) at
// the address it prints as `rpl fleet: dashboard on http://HOST:PORT/` (--dashboard HOST:PORT,
// default 127.0.0.1:0, a free port; "off": none; also "dashboard" in fleet.json). The page
// polls /api/fleet every 2 s: JSON from a fresh scrape of every process's metrics (per
// vehicle: running, last train and last eval cycle MPG, baseline MPG, policy version; fleet
// means; the learner's updates, version, critic loss, residual; the replay's size, steps in,
// rejects) plus the learning curve the launcher records every 2 s (elapsed seconds, mean eval
// MPG over the vehicles, learner version; at most 2000 points, thinned beyond). See
// cli/dashboard_server.h.
#ifndef RPL_CLI_FLEET_H_
#define RPL_CLI_FLEET_H_

#include <atomic>
#include <string>

#include "absl/status/status.h"

namespace rpl::cli {

struct FleetOptions {
  // Actor processes and vehicles in each (ids a0-v0 ... a{A-1}-v{V-1}).
  int actors = 2;
  int vehicles_per_actor = 4;
  // The fleet config (deploy/config/fleet.yaml); empty: defaults.
  std::string config_path;
  // Output directory (configs, logs, checkpoints, policy versions, fleet.json). Overrides the
  // config's out_dir when set.
  std::string out_dir;
  // Stop by itself after this many seconds; 0: run until SIGINT / SIGTERM.
  double duration_s = 0.0;
  // Seconds between progress lines on stdout.
  double progress_period_s = 5.0;
  // Start a Prometheus server too (overrides the config's prometheus.enabled when true).
  bool prometheus = false;
  // The web dashboard's address (HOST:PORT, port 0: a free one; "off": none).
  std::string dashboard_address = "127.0.0.1:0";
  // Sign the published versions (docs/security.md): a key pair in OUT/keys/ (made once, then
  // reused) whose private half the learner signs with and whose public half every actor
  // trusts and requires. Skipped when the fleet config's learner section sets
  // signing_key_path itself. Default true; `rpl fleet up --unsigned` turns it off.
  bool sign = true;
  // Plaintext gRPC between the processes. Default false: `rpl fleet up` makes a dev-mode fleet
  // CA and certificates under OUT/certs (common/dev_certs.h; afresh each run) and writes tls
  // sections into every config: replay and learner present certs/server.crt, the learner
  // presents certs/learner.crt to the replay, actor aI presents certs/actor-aI.crt, and the
  // learner serves fleet `fleet`. fleet.json's "tls" names the CA and the operator
  // certificate for tools (`rpl health --tls-*`).
  bool insecure = false;
  // The fleet's name in its certificates (see common/tls.h).
  std::string fleet = "local";
  // Where the binaries are; empty: next to rpl, or the build tree's layout.
  std::string bin_dir;
};

// Runs the fleet until `options.duration_s` or a stop signal, then stops it. Errors: a bad
// config (InvalidArgument naming the file, line and key), a binary not found, a child that
// failed to start or exited early (naming it and its log).
absl::Status RunFleet(const FleetOptions& options);

}  // namespace rpl::cli

#endif  // RPL_CLI_FLEET_H_
