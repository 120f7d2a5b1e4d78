#include "bench/policy_api_bench.h"

#include <sys/resource.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <memory>
#include <mutex>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "actor/policy_client.h"
#include "bench/child_process.h"
#include "common/sha256.h"
#include "policy/weights.h"
#include "grpcpp/grpcpp.h"
#include "learner/agent_eval.h"
#include "learner/policy_service.h"
#include "learner/policy_store.h"
#include "policy/controller.h"
#include "policy/hybrid_policy.h"
#include "policy/mlp.h"
#include "rpl/v1/policy.grpc.pb.h"

namespace rpl::bench {
namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

// CPU seconds (user + system) of this process so far.
double ProcessCpuSeconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_utime.tv_sec + u.ru_utime.tv_usec / 1e6 + u.ru_stime.tv_sec + u.ru_stime.tv_usec / 1e6;
}

double Ms(Clock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); }

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const size_t i = std::min(v.size() - 1, static_cast<size_t>(q * (v.size() - 1) + 0.5));
  return v[i];
}

// Raises the soft limit of open files to the hard one (a connection per vehicle, both ends
// in this process); returns the limit now in force.
rlim_t RaiseFileLimit() {
  rlimit r{};
  if (getrlimit(RLIMIT_NOFILE, &r) != 0) return 0;
  if (r.rlim_cur < r.rlim_max) {
    r.rlim_cur = r.rlim_max;
    setrlimit(RLIMIT_NOFILE, &r);
    getrlimit(RLIMIT_NOFILE, &r);
  }
  return r.rlim_cur;
}

struct Fleet {
  std::vector<std::shared_ptr<grpc::Channel>> channels;
  std::vector<std::unique_ptr<rpl::v1::PolicyService::Stub>> stubs;
  rpl::v1::PolicyService::Stub* stub_of(int client) { return stubs[client % stubs.size()].get(); }
};

Fleet Connect(const std::string& address, int channels, int window_kb, int frame_kb) {
  Fleet f;
  for (int i = 0; i < channels; ++i) {
    grpc::ChannelArguments args;
    // Its own subchannel (TCP connection): channels with equal arguments would share one.
    args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
    args.SetInt("rpl.bench_channel", i);
    args.SetMaxReceiveMessageSize(64 << 20);
    if (window_kb > 0) args.SetInt(GRPC_ARG_HTTP2_STREAM_LOOKAHEAD_BYTES, window_kb << 10);
    if (frame_kb > 0) args.SetInt(GRPC_ARG_HTTP2_MAX_FRAME_SIZE, frame_kb << 10);
    f.channels.push_back(
        grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args));
    f.stubs.push_back(rpl::v1::PolicyService::NewStub(f.channels.back()));
  }
  return f;
}

// Waits until every channel is READY; false at the deadline.
bool WaitConnected(Fleet& f, absl::Duration timeout) {
  const auto deadline = std::chrono::system_clock::now() + absl::ToChronoNanoseconds(timeout);
  for (auto& ch : f.channels) {
    while (true) {
      auto st = ch->GetState(/*try_to_connect=*/true);
      if (st == GRPC_CHANNEL_READY) break;
      if (!ch->WaitForStateChange(st, deadline)) return false;
    }
  }
  return true;
}

// (a) CheckForUpdate once per interval per client.
json RunCheck(const PolicyApiBenchOptions& o, Fleet& fleet, uint64_t current_version) {
  struct Call {
    grpc::ClientContext ctx;
    rpl::v1::CheckForUpdateRequest req;
    rpl::v1::CheckForUpdateResponse resp;
    Clock::time_point issued;
  };
  std::mutex mu;
  std::condition_variable done_cv;
  std::vector<double> latencies_ms;
  int64_t errors = 0, in_flight = 0, updates_seen = 0;
  std::vector<double> lag_ms;  // how late the scheduler issued each call
  auto issue = [&](int client, Clock::time_point due) {
    auto* c = new Call;
    c->req.set_vehicle_id(absl::StrCat("veh", client));
    c->req.set_current_version(current_version);
    c->ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
    c->issued = Clock::now();
    lag_ms.push_back(Ms(c->issued - due));
    {
      std::lock_guard<std::mutex> l(mu);
      ++in_flight;
    }
    fleet.stub_of(client)->async()->CheckForUpdate(
        &c->ctx, &c->req, &c->resp, [&, c](grpc::Status s) {
          const double ms = Ms(Clock::now() - c->issued);
          std::lock_guard<std::mutex> l(mu);
          if (s.ok()) {
            latencies_ms.push_back(ms);
            if (c->resp.update_available()) ++updates_seen;
          } else {
            ++errors;
          }
          --in_flight;
          delete c;
          done_cv.notify_all();
        });
  };
  // Each client at its own phase within the interval; the schedule is walked in time order.
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(0.0, o.check_interval_s);
  std::vector<std::pair<double, int>> phase(o.clients);
  for (int i = 0; i < o.clients; ++i) phase[i] = {u(rng), i};
  std::sort(phase.begin(), phase.end());
  // Warm-up: one round at once, not timed.
  for (int i = 0; i < o.clients; ++i) issue(i, Clock::now());
  {
    std::unique_lock<std::mutex> l(mu);
    done_cv.wait_for(l, std::chrono::seconds(30), [&] { return in_flight == 0; });
    latencies_ms.clear();
    errors = 0;
    updates_seen = 0;
  }
  lag_ms.clear();
  const int rounds = std::max(1, static_cast<int>(o.check_seconds / o.check_interval_s + 0.5));
  const auto t0 = Clock::now();
  for (int k = 0; k < rounds; ++k) {
    for (const auto& [p, client] : phase) {
      const auto due = t0 + std::chrono::duration_cast<Clock::duration>(
                                std::chrono::duration<double>(k * o.check_interval_s + p));
      std::this_thread::sleep_until(due);
      issue(client, due);
    }
  }
  std::unique_lock<std::mutex> l(mu);
  done_cv.wait_for(l, std::chrono::seconds(30), [&] { return in_flight == 0; });
  const double secs = std::chrono::duration<double>(Clock::now() - t0).count();
  return json{{"check_clients", o.clients},
              {"check_calls", static_cast<int64_t>(latencies_ms.size())},
              {"check_errors", errors},
              {"check_calls_per_s", latencies_ms.size() / secs},
              {"check_p50_ms", Percentile(latencies_ms, 0.50)},
              {"check_p90_ms", Percentile(latencies_ms, 0.90)},
              {"check_p99_ms", Percentile(latencies_ms, 0.99)},
              {"check_max_ms", Percentile(latencies_ms, 1.0)},
              {"check_issue_lag_p99_ms", Percentile(lag_ms, 0.99)},
              {"check_seconds", secs}};
}

// The verification pool: VerifyPolicyVersion on each received message.
class Verifier {
 public:
  struct Done {
    int client;
    uint64_t version;
    bool ok;
    Clock::time_point received, at;  // message complete at the client; verified
    double verify_ms;                 // VerifyPolicyVersion alone
  };
  explicit Verifier(int threads) {
    for (int i = 0; i < threads; ++i) threads_.emplace_back([this] { Loop(); });
  }
  ~Verifier() {
    {
      std::lock_guard<std::mutex> l(mu_);
      stop_ = true;
    }
    cv_.notify_all();
    for (auto& t : threads_) t.join();
  }
  void Push(int client, std::unique_ptr<rpl::v1::PolicyVersion> m) {
    const auto now = Clock::now();
    {
      std::lock_guard<std::mutex> l(mu_);
      queue_.push_back({client, std::move(m), now});
    }
    cv_.notify_one();
  }
  // Waits until `n` verifications of `version` finished (or the timeout); returns them.
  std::vector<Done> WaitFor(uint64_t version, int n, std::chrono::seconds timeout) {
    std::unique_lock<std::mutex> l(mu_);
    done_cv_.wait_for(l, timeout, [&] { return Count(version) >= n; });
    std::vector<Done> out;
    for (const Done& d : done_)
      if (d.version == version) out.push_back(d);
    return out;
  }

 private:
  int Count(uint64_t version) const {
    int n = 0;
    for (const Done& d : done_) n += d.version == version;
    return n;
  }
  void Loop() {
    while (true) {
      Item item;
      {
        std::unique_lock<std::mutex> l(mu_);
        cv_.wait(l, [&] { return stop_ || !queue_.empty(); });
        if (stop_ && queue_.empty()) return;
        item = std::move(queue_.front());
        queue_.pop_front();
      }
      const auto start = Clock::now();
      auto verified = actor::VerifyPolicyVersion(*item.message);
      const auto end = Clock::now();
      const Done d{item.client, item.message->version(),
                   verified.ok() && verified->version == item.message->version(), item.received,
                   end, Ms(end - start)};
      item.message.reset();
      {
        std::lock_guard<std::mutex> l(mu_);
        done_.push_back(d);
      }
      done_cv_.notify_all();
    }
  }
  std::mutex mu_;
  std::condition_variable cv_, done_cv_;
  struct Item {
    int client = 0;
    std::unique_ptr<rpl::v1::PolicyVersion> message;
    Clock::time_point received;
  };
  std::deque<Item> queue_;
  std::vector<Done> done_;
  bool stop_ = false;
  std::vector<std::thread> threads_;
};

// One vehicle's WatchPolicies stream.
class Watcher : public grpc::ClientReadReactor<rpl::v1::PolicyVersion> {
 public:
  Watcher(rpl::v1::PolicyService::Stub* stub, int client, Verifier* verifier)
      : client_(client), verifier_(verifier) {
    req_.set_vehicle_id(absl::StrCat("veh", client));
    req_.set_after_version(0);  // the current version first: proves the stream is open
    ctx_.set_wait_for_ready(true);
    stub->async()->WatchPolicies(&ctx_, &req_, this);
    StartRead(&msg_);
    StartCall();
  }
  void OnReadDone(bool ok) override {
    if (!ok) return;  // OnDone follows
    auto m = std::make_unique<rpl::v1::PolicyVersion>();
    m->Swap(&msg_);
    verifier_->Push(client_, std::move(m));
    StartRead(&msg_);
  }
  void OnDone(const grpc::Status&) override {
    std::lock_guard<std::mutex> l(mu_);
    done_ = true;
    cv_.notify_all();
  }
  void Cancel() { ctx_.TryCancel(); }
  bool WaitDone(std::chrono::seconds timeout) {
    std::unique_lock<std::mutex> l(mu_);
    return cv_.wait_for(l, timeout, [&] { return done_; });
  }

 private:
  const int client_;
  Verifier* const verifier_;
  grpc::ClientContext ctx_;
  rpl::v1::WatchPoliciesRequest req_;
  rpl::v1::PolicyVersion msg_;
  std::mutex mu_;
  std::condition_variable cv_;
  bool done_ = false;
};

json RunRollout(const PolicyApiBenchOptions& o, Fleet& fleet, learner::PolicyStore* store,
                const learner::AgentPolicy& policy) {
  const int threads =
      o.verify_threads > 0 ? o.verify_threads
                           : std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  Verifier verifier(threads);
  std::vector<std::unique_ptr<Watcher>> watchers;
  const auto start = Clock::now();
  for (int i = 0; i < o.clients; ++i) {
    watchers.push_back(std::make_unique<Watcher>(fleet.stub_of(i), i, &verifier));
  }
  // Every stream delivers the current version first.
  const uint64_t first = store->latest_version();
  auto initial = verifier.WaitFor(first, o.clients, std::chrono::seconds(60));
  const double initial_s = std::chrono::duration<double>(Clock::now() - start).count();
  std::vector<double> all_s, rollout_p99s, received_s, verify_ms;
  int64_t failed = 0, missing = 0;
  std::vector<double> publish_ms, cpu_s, wall_s;
  bool ready = static_cast<int>(initial.size()) == o.clients;
  for (int r = 0; ready && r < o.rollouts; ++r) {
    std::this_thread::sleep_for(std::chrono::milliseconds(300));  // streams idle again
    const auto t0 = Clock::now();
    const double cpu0 = ProcessCpuSeconds();
    auto published = store->Publish(policy);
    if (!published.ok()) break;
    publish_ms.push_back(Ms(Clock::now() - t0));
    auto got = verifier.WaitFor((*published)->version, o.clients, std::chrono::seconds(60));
    cpu_s.push_back(ProcessCpuSeconds() - cpu0);
    wall_s.push_back(std::chrono::duration<double>(Clock::now() - t0).count());
    missing += o.clients - static_cast<int64_t>(got.size());
    std::vector<double> s;
    for (const auto& d : got) {
      if (!d.ok) {
        ++failed;
        continue;
      }
      s.push_back(std::chrono::duration<double>(d.at - t0).count());
      received_s.push_back(std::chrono::duration<double>(d.received - t0).count());
      verify_ms.push_back(d.verify_ms);
    }
    rollout_p99s.push_back(Percentile(s, 0.99));
    all_s.insert(all_s.end(), s.begin(), s.end());
  }
  for (auto& w : watchers) w->Cancel();
  for (auto& w : watchers) {
    // A stream that did not end is left to gRPC (leaked) rather than deleted under it.
    if (!w->WaitDone(std::chrono::seconds(10))) w.release();
  }
  const auto latest = store->Latest();
  int64_t within_2s = 0;
  for (double s : all_s) within_2s += s <= 2.0;
  return json{{"rollout_clients", o.clients},
              {"rollouts", static_cast<int>(rollout_p99s.size())},
              {"rollout_p50_s", Percentile(all_s, 0.50)},
              {"rollout_p90_s", Percentile(all_s, 0.90)},
              {"rollout_p99_s", Percentile(all_s, 0.99)},
              {"rollout_max_s", Percentile(all_s, 1.0)},
              {"rollout_p99_s_each", rollout_p99s},
              {"rollout_received_p50_s", Percentile(received_s, 0.50)},
              {"rollout_received_p99_s", Percentile(received_s, 0.99)},
              {"verify_ms_p50", Percentile(verify_ms, 0.50)},
              {"rollout_within_2s_fraction", all_s.empty() ? 0.0 : double(within_2s) / all_s.size()},
              {"rollout_verified", static_cast<int64_t>(all_s.size())},
              {"rollout_failed", failed},
              {"rollout_missing", missing},
              {"rollout_initial_fetch_s", initial_s},
              {"rollout_initial_fetched", static_cast<int64_t>(initial.size())},
              {"publish_ms_each", publish_ms},
              {"rollout_wall_s_each", wall_s},
              {"rollout_cpu_s_each", cpu_s},
              {"verify_threads", threads},
              {"weights_bytes", latest ? static_cast<int64_t>(latest->weights.size()) : 0}};
}

// What one vehicle's verification of `p` costs, by part (mean of `reps`, after one warm-up).
json VerifyBreakdown(const learner::PublishedPolicy& p, int reps) {
  rpl::v1::PolicyVersion m;
  learner::ToProto(p, true, &m);
  auto time_ms = [&](auto&& f) {
    f();
    const auto t0 = Clock::now();
    for (int i = 0; i < reps; ++i) f();
    return Ms(Clock::now() - t0) / reps;
  };
  volatile uint64_t sink = 0;
  const double sha = time_ms([&] { sink = sink + Sha256Hex(m.weights()).size(); });
  const double fnv = time_ms([&] { sink = sink + policy::Fnv1a64(m.weights()); });
  const double parse =
      time_ms([&] { sink = sink + policy::ParseWeights(m.weights(), "bench").ok(); });
  const double verify =
      time_ms([&] { sink = sink + actor::VerifyPolicyVersion(m).ok(); });
  return json{{"verify_sha256_ms", sha},
              {"verify_fnv1a_checksum_ms", fnv},
              {"verify_parse_ms_incl_checksum", parse},
              {"verify_total_ms", verify}};
}

}  // namespace

absl::Status PolicyApiBenchOptions::Validate() const {
  if (clients < 1) return absl::InvalidArgumentError("clients has to be >= 1");
  if (channels < 0) return absl::InvalidArgumentError("channels has to be >= 0");
  if (!(check_seconds > 0) || !(check_interval_s > 0)) {
    return absl::InvalidArgumentError("check seconds and interval have to be > 0");
  }
  if (rollouts < 1) return absl::InvalidArgumentError("rollouts has to be >= 1");
  if (hidden_sizes.empty()) return absl::InvalidArgumentError("hidden sizes are empty");
  return absl::OkStatus();
}

absl::StatusOr<json> RunPolicyApiBench(const PolicyApiBenchOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  PolicyApiBenchOptions o = options;
  const int channels = o.channels > 0 ? std::min(o.channels, o.clients) : o.clients;
  const rlim_t files = RaiseFileLimit();
  if (files != 0 && static_cast<rlim_t>(2 * channels + 200) > files) {
    return absl::ResourceExhaustedError(absl::StrCat(
        channels, " connections need ", 2 * channels + 200, " file descriptors, the limit is ",
        files, ": use --channels"));
  }
  learner::AgentPolicy policy;
  policy.kind = policy::AgentKind::kRpl;
  // The default sim config's state (eco_assist); the service does not look inside.
  std::vector<int64_t> sizes = {
      policy::ObservationSize(policy.kind, policy::ObservationMode::kEcoAssist)};
  sizes.insert(sizes.end(), o.hidden_sizes.begin(), o.hidden_sizes.end());
  sizes.push_back(policy::kHeadSize);
  auto mlp = policy::Mlp::Create(sizes, {.seed = 1});
  if (!mlp.ok()) return mlp.status();
  policy.actor = std::move(*mlp);

  auto tmp = TempDir::Create("rpl-bench-policy-api");
  if (!tmp.ok()) return tmp.status();
  auto store = learner::PolicyStore::Open(
      {.directory = o.memory_store ? std::string() : tmp->path() + "/versions"});
  if (!store.ok()) return store.status();
  auto v1 = (*store)->Publish(policy);
  if (!v1.ok()) return v1.status();
  auto server = learner::PolicyServer::Start(store->get(), {});
  if (!server.ok()) return server.status();

  json j = {{"benchmark", "policy-api"},
            {"clients", o.clients},
            {"channels", channels},
            {"client_window_kb", o.client_window_kb},
            {"client_max_frame_kb", o.client_max_frame_kb},
            {"actor_layer_sizes", sizes},
            {"actor_parameters", policy.actor.num_parameters()},
            {"weights_bytes", static_cast<int64_t>((*v1)->weights.size())},
            {"store", o.memory_store ? "memory" : "directory"},
            {"cores", std::thread::hardware_concurrency()}};
  j.update(VerifyBreakdown(**v1, 20));
  absl::Status failure;
  {
    Fleet fleet = Connect((*server)->address(), channels, o.client_window_kb, o.client_max_frame_kb);
    if (!WaitConnected(fleet, absl::Seconds(60))) {
      failure = absl::UnavailableError("the clients' channels did not all connect");
    } else {
      if (o.run_check) j.update(RunCheck(o, fleet, (*v1)->version));
      if (o.run_rollout) j.update(RunRollout(o, fleet, store->get(), policy));
    }
  }
  (*server)->Shutdown();
  (*store)->Close();
  if (!failure.ok()) return failure;
  return j;
}

}  // namespace rpl::bench
