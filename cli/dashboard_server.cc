#include "cli/dashboard_server.h"

#include <arpa/inet.h>
#include <netdb.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <chrono>
#include <cstring>
#include <map>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "nlohmann/json.hpp"

namespace rpl::cli {

absl::StatusOr<std::unique_ptr<DashboardServer>> DashboardServer::Start(
    const std::string& listen_address, Handler handler) {
  const size_t colon = listen_address.rfind(':');
  int port = -1;
  if (colon == std::string::npos || !absl::SimpleAtoi(listen_address.substr(colon + 1), &port) ||
      port < 0 || port > 65535) {
    return absl::InvalidArgumentError(
        absl::StrCat("dashboard address '", listen_address, "': expected HOST:PORT"));
  }
  std::string host = listen_address.substr(0, colon);
  if (host.empty()) host = "0.0.0.0";
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  if (host == "localhost") host = "127.0.0.1";
  if (inet_pton(AF_INET, host.c_str(), &addr.sin_addr) != 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("dashboard address '", listen_address, "': host is not an IPv4 address"));
  }
  const int fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return absl::UnavailableError(absl::StrCat("socket: ", std::strerror(errno)));
  const int one = 1;
  setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  if (bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 || listen(fd, 16) != 0) {
    const std::string err = std::strerror(errno);
    close(fd);
    return absl::UnavailableError(
        absl::StrCat("dashboard: cannot listen on ", listen_address, ": ", err));
  }
  socklen_t len = sizeof addr;
  getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  std::unique_ptr<DashboardServer> s(new DashboardServer());
  s->listen_fd_ = fd;
  s->handler_ = std::move(handler);
  s->address_ = absl::StrCat(host, ":", ntohs(addr.sin_port));
  s->thread_ = std::thread([p = s.get()] { p->Serve(); });
  return s;
}

DashboardServer::~DashboardServer() { Stop(); }

void DashboardServer::Stop() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
  if (listen_fd_ >= 0) close(listen_fd_);
  listen_fd_ = -1;
}

void DashboardServer::Serve() {
  while (!stop_) {
    pollfd p{listen_fd_, POLLIN, 0};
    if (poll(&p, 1, 100) <= 0) continue;
    const int c = accept4(listen_fd_, nullptr, nullptr, SOCK_CLOEXEC);
    if (c < 0) continue;
    HandleConnection(c);
    close(c);
  }
}

namespace {

const char* Reason(int status) {
  switch (status) {
    case 200: return "OK";
    case 400: return "Bad Request";
    case 404: return "Not Found";
    case 405: return "Method Not Allowed";
    case 431: return "Request Header Fields Too Large";
    default: return "Internal Server Error";
  }
}

void WriteAll(int fd, const std::string& data) {
  size_t off = 0;
  while (off < data.size()) {
    const ssize_t n = send(fd, data.data() + off, data.size() - off, MSG_NOSIGNAL);
    if (n <= 0) {
      if (n < 0 && errno == EINTR) continue;
      return;
    }
    off += static_cast<size_t>(n);
  }
}

void Respond(int fd, const HttpResponse& r) {
  WriteAll(fd, absl::StrCat("HTTP/1.0 ", r.status, " ", Reason(r.status),
                            "\r\nContent-Type: ", r.content_type,
                            "\r\nContent-Length: ", r.body.size(),
                            "\r\nCache-Control: no-store\r\nConnection: close\r\n\r\n", r.body));
}

HttpResponse Error(int status, const std::string& text) {
  return {status, "text/plain; charset=utf-8", text + "\n"};
}

}  // namespace

void DashboardServer::HandleConnection(int fd) {
  // The request head, up to kMaxRequestBytes, within 2 s in all.
  std::string head;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(2);
  while (head.find("\r\n\r\n") == std::string::npos && head.find("\n\n") == std::string::npos) {
    if (head.size() > kMaxRequestBytes) {
      Respond(fd, Error(431, "request too large"));
      // Let the client read the answer: half-close, then drop what it still sends (bounded), so
      // that closing with unread data does not reset the connection under the answer.
      shutdown(fd, SHUT_WR);
      char sink[4096];
      size_t drained = 0;
      pollfd p{fd, POLLIN, 0};
      while (drained < (1u << 20) && poll(&p, 1, 500) > 0) {
        const ssize_t n = recv(fd, sink, sizeof sink, 0);
        if (n <= 0) break;
        drained += static_cast<size_t>(n);
      }
      return;
    }
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
        deadline - std::chrono::steady_clock::now()).count();
    if (left <= 0 || stop_) return;
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, static_cast<int>(std::min<long>(left, 100))) <= 0) continue;
    char buf[2048];
    const ssize_t n = recv(fd, buf, sizeof buf, 0);
    if (n <= 0) return;  // closed before a whole request
    head.append(buf, static_cast<size_t>(n));
  }
  // "GET /path HTTP/1.x"
  const std::string line = head.substr(0, head.find_first_of("\r\n"));
  const size_t sp1 = line.find(' ');
  const size_t sp2 = sp1 == std::string::npos ? sp1 : line.find(' ', sp1 + 1);
  if (sp1 == std::string::npos || sp2 == std::string::npos ||
      line.compare(sp2 + 1, 5, "HTTP/") != 0 || sp2 == sp1 + 1 || line[sp1 + 1] != '/') {
    Respond(fd, Error(400, "malformed request"));
    return;
  }
  const std::string method = line.substr(0, sp1);
  if (method != "GET" && method != "HEAD") {
    Respond(fd, Error(405, "only GET"));
    return;
  }
  std::string path = line.substr(sp1 + 1, sp2 - sp1 - 1);
  if (const size_t q = path.find('?'); q != std::string::npos) path.resize(q);
  HttpResponse r;
  try {
    r = handler_ ? handler_(path) : Error(404, "not found");
  } catch (const std::exception& e) {
    r = Error(500, e.what());
  }
  if (method == "HEAD") r.body.clear();
  Respond(fd, r);
}

namespace {

using nlohmann::json;

json Num(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

double Get(const std::vector<MetricSample>& m, const char* name) {
  return FindMetric(m, name).value_or(std::nan(""));
}

struct Vehicle {
  double running = NAN, train = NAN, eval = NAN, baseline = NAN, version = NAN;
};

std::map<std::string, Vehicle> Vehicles(const std::vector<std::vector<MetricSample>>& actors) {
  std::map<std::string, Vehicle> v;
  for (const auto& samples : actors) {
    for (const MetricSample& s : samples) {
      auto it = s.labels.find("vehicle");
      if (it == s.labels.end()) continue;
      Vehicle& x = v[it->second];
      if (s.name == "rpl_vehicle_running_mpg") {
        x.running = s.value;
      } else if (s.name == "rpl_vehicle_baseline_mpg") {
        x.baseline = s.value;
      } else if (s.name == "rpl_vehicle_policy_version") {
        x.version = s.value;
      } else if (s.name == "rpl_vehicle_cycle_mpg" && s.value > 0) {
        auto k = s.labels.find("kind");
        (k != s.labels.end() && k->second == "eval" ? x.eval : x.train) = s.value;
      }
    }
  }
  // Only vehicles (a policy version gauge exists for each vehicle from the start).
  std::erase_if(v, [](const auto& kv) { return std::isnan(kv.second.version); });
  return v;
}

double Mean(const std::vector<double>& xs) {
  double sum = 0;
  int n = 0;
  for (double x : xs) {
    if (std::isfinite(x) && x > 0) {
      sum += x;
      ++n;
    }
  }
  return n ? sum / n : std::nan("");
}

}  // namespace

double MeanEvalMpg(const std::vector<std::vector<MetricSample>>& actors) {
  std::vector<double> e;
  for (const auto& [id, v] : Vehicles(actors)) e.push_back(v.eval);
  return Mean(e);
}

std::string FleetApiJson(const std::vector<MetricSample>& learner,
                         const std::vector<MetricSample>& replay,
                         const std::vector<std::vector<MetricSample>>& actors,
                         const std::vector<CurvePoint>& history, double elapsed_s) {
  json vehicles = json::array();
  std::vector<double> running, eval;
  for (const auto& [id, v] : Vehicles(actors)) {
    vehicles.push_back({{"vehicle", id},
                        {"running_mpg", Num(v.running > 0 ? v.running : NAN)},
                        {"train_mpg", Num(v.train)},
                        {"eval_mpg", Num(v.eval)},
                        {"baseline_mpg", Num(v.baseline)},
                        {"policy_version", Num(v.version)}});
    running.push_back(v.running);
    eval.push_back(v.eval);
  }
  double rejects = 0;
  for (const MetricSample& s : replay) {
    if (s.name == "rpl_replay_rejects_total") rejects += s.value;
  }
  json curve = json::array();
  for (const CurvePoint& p : history) {
    curve.push_back({{"elapsed_s", p.elapsed_s},
                     {"mean_eval_mpg", Num(p.mean_eval_mpg)},
                     {"learner_version", Num(p.learner_version)}});
  }
  const double residual = Get(learner, "rpl_learner_residual_active");
  json out = {
      {"elapsed_s", elapsed_s},
      {"vehicles", vehicles},
      {"fleet",
       {{"vehicles", vehicles.size()},
        {"mean_running_mpg", Num(Mean(running))},
        {"mean_eval_mpg", Num(Mean(eval))}}},
      {"learner",
       {{"updates", Num(Get(learner, "rpl_learner_updates_total"))},
        {"version", Num(Get(learner, "rpl_learner_policy_version"))},
        {"critic_loss", Num(Get(learner, "rpl_learner_critic_loss"))},
        {"residual_active", std::isnan(residual) ? json(nullptr) : json(residual > 0)}}},
      {"replay",
       {{"size", Num(Get(replay, "rpl_replay_size_sequences"))},
        {"steps_accepted", Num(Get(replay, "rpl_replay_steps_accepted_total"))},
        {"rejects", replay.empty() ? json(nullptr) : json(rejects)}}},
      {"history", curve},
  };
  return out.dump();
}

const std::string& DashboardPage() {
  static const std::string* page = new std::string(R"HTML(<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>rpl fleet</title>
<style>
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:1.5em;color:#222;background:#fafafa}
h1{font-size:1.4em;margin:0 0 .3em}
.cards{display:flex;flex-wrap:wrap;gap:1em;margin:1em 0}
.card{background:#fff;border:1px solid #ddd;border-radius:6px;padding:.7em 1em;min-width:11em}
.card .k{font-size:.8em;color:#666}.card .v{font-size:1.5em;font-weight:600}
table{border-collapse:collapse;background:#fff}
th,td{border:1px solid #ddd;padding:.3em .7em;text-align:right}
th{background:#f0f0f0}td:first-child,th:first-child{text-align:left}
.pos{color:#1a7f37}.neg{color:#c62828}.stale{color:#c62828}
#status{font-size:.85em;color:#666}
svg{background:#fff;border:1px solid #ddd;border-radius:6px}
</style></head><body>
<h1>rpl fleet</h1>
<div id="status">connecting&hellip;</div>
<div class="cards">
 <div class="card"><div class="k">fleet MPG (running, mean)</div><div class="v" id="fleet-running-mpg">-</div></div>
 <div class="card"><div class="k">fleet MPG (last eval, mean)</div><div class="v" id="fleet-eval-mpg">-</div></div>
 <div class="card"><div class="k">learner policy version</div><div class="v" id="learner-version">-</div></div>
 <div class="card"><div class="k">vehicles' policy versions</div><div class="v" id="vehicle-versions">-</div></div>
 <div class="card"><div class="k">learner updates / critic loss</div><div class="v"><span id="learner-updates">-</span> / <span id="learner-critic-loss">-</span></div></div>
 <div class="card"><div class="k">residual</div><div class="v" id="learner-residual">-</div></div>
 <div class="card"><div class="k">replay sequences / steps in / rejected</div><div class="v"><span id="replay-size">-</span> / <span id="replay-steps">-</span> / <span id="replay-rejects">-</span></div></div>
</div>
<h2 style="font-size:1.1em">Learning curve (mean eval MPG over vehicles)</h2>
<svg id="curve" width="640" height="240" viewBox="0 0 640 240"></svg>
<h2 style="font-size:1.1em">Vehicles</h2>
<table id="vehicles"><thead><tr><th>vehicle</th><th>running MPG</th><th>last train MPG</th>
<th>last eval MPG</th><th>baseline MPG</th><th>gain over baseline</th><th>policy version</th></tr></thead>
<tbody></tbody></table>
<script>
"use strict";
function fmt(x, d) { return (x === null || x === undefined) ? "-" : Number(x).toFixed(d); }
function setText(id, t) { document.getElementById(id).textContent = t; }
function cell(tr, vehicle, field, value, text, cls) {
  const td = document.createElement("td");
  td.dataset.vehicle = vehicle; td.dataset.field = field;
  if (value !== null && value !== undefined) td.dataset.value = String(value);
  td.textContent = text; if (cls) td.className = cls; tr.appendChild(td);
}
function drawCurve(history) {
  const svg = document.getElementById("curve"), W = 640, H = 240, L = 50, R = 10, T = 10, B = 30;
  const pts = history.filter(p => p.mean_eval_mpg !== null);
  let s = "";
  if (pts.length === 0) {
    s = '<text x="320" y="120" text-anchor="middle" fill="#888">no evaluation drive yet</text>';
  } else {
    const t0 = 0, t1 = Math.max(1, history[history.length - 1].elapsed_s);
    let lo = Math.min(...pts.map(p => p.mean_eval_mpg)), hi = Math.max(...pts.map(p => p.mean_eval_mpg));
    if (hi - lo < 1e-6) { lo -= 0.5; hi += 0.5; }
    const x = t => L + (W - L - R) * (t - t0) / (t1 - t0), y = m => T + (H - T - B) * (hi - m) / (hi - lo);
    s += `<line x1="${L}" y1="${H - B}" x2="${W - R}" y2="${H - B}" stroke="#999"/>`;
    s += `<line x1="${L}" y1="${T}" x2="${L}" y2="${H - B}" stroke="#999"/>`;
    s += `<text x="${L - 4}" y="${T + 4}" text-anchor="end" font-size="11">${hi.toFixed(2)}</text>`;
    s += `<text x="${L - 4}" y="${H - B}" text-anchor="end" font-size="11">${lo.toFixed(2)}</text>`;
    s += `<text x="${W - R}" y="${H - 8}" text-anchor="end" font-size="11">${t1.toFixed(0)} s</text>`;
    s += `<text x="${L}" y="${H - 8}" font-size="11">0 s</text>`;
    const d = pts.map((p, i) => (i ? "L" : "M") + x(p.elapsed_s).toFixed(1) + "," + y(p.mean_eval_mpg).toFixed(1)).join(" ");
    s += `<path id="curve-line" d="${d}" fill="none" stroke="#1565c0" stroke-width="2" data-points="${pts.length}"/>`;
    const last = pts[pts.length - 1];
    s += `<circle cx="${x(last.elapsed_s)}" cy="${y(last.mean_eval_mpg)}" r="3" fill="#1565c0"/>`;
  }
  svg.innerHTML = s;
}
function render(f) {
  setText("fleet-running-mpg", fmt(f.fleet.mean_running_mpg, 3));
  setText("fleet-eval-mpg", fmt(f.fleet.mean_eval_mpg, 3));
  setText("learner-version", fmt(f.learner.version, 0));
  setText("learner-updates", fmt(f.learner.updates, 0));
  setText("learner-critic-loss", f.learner.critic_loss === null ? "-" : Number(f.learner.critic_loss).toPrecision(4));
  setText("learner-residual", f.learner.residual_active === null ? "-" : (f.learner.residual_active ? "on" : "off"));
  setText("replay-size", fmt(f.replay.size, 0));
  setText("replay-steps", fmt(f.replay.steps_accepted, 0));
  setText("replay-rejects", fmt(f.replay.rejects, 0));
  const vs = f.vehicles.map(v => v.policy_version).filter(v => v !== null);
  setText("vehicle-versions", vs.length ? `${Math.min(...vs)}..${Math.max(...vs)}` : "-");
  const tbody = document.querySelector("#vehicles tbody");
  const rows = document.createDocumentFragment();
  for (const v of f.vehicles) {
    const tr = document.createElement("tr"); tr.dataset.vehicle = v.vehicle;
    cell(tr, v.vehicle, "vehicle", v.vehicle, v.vehicle);
    cell(tr, v.vehicle, "running_mpg", v.running_mpg, fmt(v.running_mpg, 3));
    cell(tr, v.vehicle, "train_mpg", v.train_mpg, fmt(v.train_mpg, 3));
    cell(tr, v.vehicle, "eval_mpg", v.eval_mpg, fmt(v.eval_mpg, 3));
    cell(tr, v.vehicle, "baseline_mpg", v.baseline_mpg, fmt(v.baseline_mpg, 3));
    let gain = null;
    if (v.eval_mpg !== null && v.baseline_mpg) gain = 100 * (v.eval_mpg / v.baseline_mpg - 1);
    cell(tr, v.vehicle, "gain_pct", gain, gain === null ? "-" : (gain >= 0 ? "+" : "") + gain.toFixed(1) + " %",
         gain === null ? "" : (gain >= 0 ? "pos" : "neg"));
    cell(tr, v.vehicle, "policy_version", v.policy_version, fmt(v.policy_version, 0));
    rows.appendChild(tr);
  }
  tbody.replaceChildren(rows);
  drawCurve(f.history);
  const st = document.getElementById("status");
  st.className = ""; st.textContent = `${f.vehicles.length} vehicles, ${fmt(f.elapsed_s, 0)} s since start; updated ${new Date().toLocaleTimeString()}`;
  document.body.dataset.updates = String(Number(document.body.dataset.updates || 0) + 1);
}
async function poll() {
  try {
    const r = await fetch("/api/fleet", {cache: "no-store"});
    if (!r.ok) throw new Error("HTTP " + r.status);
    render(await r.json());
  } catch (e) {
    const st = document.getElementById("status");
    st.className = "stale"; st.textContent = "fleet not reachable (" + e.message + "); retrying";
  }
  setTimeout(poll, 2000);
}
poll();
</script></body></html>
)HTML");
  return *page;
}

}  // namespace rpl::cli
