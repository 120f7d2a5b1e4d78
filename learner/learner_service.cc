#include "learner/learner_service.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <thread>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "common/atomic_dir.h"
#include "common/atomic_file.h"
#include "common/metrics.h"
#include "common/signing.h"
#include "common/status_macros.h"
#include "common/yaml_config.h"
#include "fleet_sim/gearbox.h"
#include "learner/learner_core.h"
#include "learner/policy_service.h"
#include "learner/policy_store.h"
#include "learner/train.h"
#include "replay/replay_client.h"

namespace rpl::learner {
namespace {

namespace fs = std::filesystem;

constexpr char kStateFile[] = "learner_service_state.txt";
// The files of a checkpoint: MpoLearner::Save's two and the service's state.
constexpr const char* kCheckpointFiles[] = {"networks.rplw", "learner_state.bin", kStateFile};

absl::Status Invalid(const std::string& field, const std::string& what) {
  return absl::InvalidArgumentError(absl::StrCat(field, ": ", what));
}

bool HasPort(const std::string& address) {
  const size_t colon = address.rfind(':');
  return colon != std::string::npos && colon + 1 < address.size();
}

// SimConfig's messages name fields inside the section ("dt_s (...)"): prefix "sim.".
absl::Status InSim(const absl::Status& s) {
  if (s.ok()) return s;
  return absl::InvalidArgumentError(absl::StrCat("sim.", s.message()));
}

// What the service keeps in a checkpoint besides the learner's own files.
struct ServiceState {
  policy::AgentKind agent = policy::AgentKind::kRpl;
  int64_t updates = 0;
  bool residual_active = false;
  double critic_loss_ema = -1.0;
  int64_t sampled_transitions = 0;
};

std::string FormatState(const ServiceState& s) {
  std::ostringstream out;
  out.precision(17);
  out << "agent " << policy::AgentKindName(s.agent) << "\nupdates " << s.updates
      << "\nresidual_active " << (s.residual_active ? 1 : 0) << "\ncritic_loss_ema "
      << s.critic_loss_ema << "\nsampled_transitions " << s.sampled_transitions << "\n";
  return out.str();
}

absl::StatusOr<ServiceState> LoadState(const std::string& path) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": missing (incomplete checkpoint)"));
  ServiceState s;
  std::string key;
  int seen = 0;
  while (in >> key) {
    if (key == "agent") {
      std::string name;
      in >> name;
      auto kind = policy::ParseAgentKind(name);
      if (!kind.ok()) return absl::DataLossError(absl::StrCat(path, ": bad agent '", name, "'"));
      s.agent = *kind;
    } else if (key == "updates") {
      in >> s.updates;
    } else if (key == "residual_active") {
      int v = -1;
      in >> v;
      if (v != 0 && v != 1) in.setstate(std::ios::failbit);
      s.residual_active = v == 1;
    } else if (key == "critic_loss_ema") {
      in >> s.critic_loss_ema;
    } else if (key == "sampled_transitions") {
      in >> s.sampled_transitions;
    } else {
      return absl::DataLossError(absl::StrCat(path, ": unknown entry '", key, "' (corrupt file)"));
    }
    if (!in) return absl::DataLossError(absl::StrCat(path, ": bad value for '", key, "'"));
    ++seen;
  }
  if (seen != 5 || s.updates < 0 || s.sampled_transitions < 0 ||
      !std::isfinite(s.critic_loss_ema)) {
    return absl::DataLossError(absl::StrCat(path, ": incomplete or corrupt learner state"));
  }
  return s;
}

// The learner's Prometheus series.
// Registering throws (prometheus-cpp) when a name is taken by another type.
struct LearnerMetrics {
  explicit LearnerMetrics(prometheus::Registry& r)
      : kl(GaugeFamily(r, "rpl_learner_kl_multiplier", "M-step KL Lagrange multipliers")),
        updates(CounterFamily(r, "rpl_learner_updates_total", "MPO updates made").Add({})),
        updates_per_second(GaugeFamily(r, "rpl_learner_updates_per_second",
                                       "MPO updates per second over the last ~10 s")
                               .Add({})),
        critic_loss(
            GaugeFamily(r, "rpl_learner_critic_loss", "Critic loss of the latest update").Add({})),
        critic_loss_ema(GaugeFamily(r, "rpl_learner_critic_loss_ema",
                                    "Moving average of the critic loss (the residual gate's)")
                            .Add({})),
        temperature(GaugeFamily(r, "rpl_learner_temperature", "E-step temperature eta").Add({})),
        kl_value(GaugeFamily(r, "rpl_learner_kl",
                             "M-step KL(target || online) of the latest update, per part")),
        kl_value_mean(kl_value.Add({{"which", "mean"}})),
        kl_value_std(kl_value.Add({{"which", "std"}})),
        kl_value_gear(kl_value.Add({{"which", "gear"}})),
        gear_entropy(GaugeFamily(r, "rpl_learner_gear_entropy",
                                 "Mean entropy (nats) of the online policy's gear distribution "
                                 "over the latest update's states")
                         .Add({})),
        gear_off_source(GaugeFamily(r, "rpl_learner_gear_off_source_share",
                                    "Share of the latest update's states whose most probable "
                                    "gear differs from the source's")
                            .Add({})),
        kl_mean(kl.Add({{"which", "mean"}})),
        kl_std(kl.Add({{"which", "std"}})),
        kl_gear(kl.Add({{"which", "gear"}})),
        policy_version(
            GaugeFamily(r, "rpl_learner_policy_version", "Newest published policy version")
                .Add({})),
        residual_active(GaugeFamily(r, "rpl_learner_residual_active",
                                    "1 when the published policy applies its residual")
                            .Add({})),
        sampled_transitions(CounterFamily(r, "rpl_learner_sampled_transitions_total",
                                          "Replayed transitions learnt from")
                                .Add({})),
        replay_retries(CounterFamily(r, "rpl_learner_replay_retries_total",
                                     "Replay service connections or streams that failed and "
                                     "were retried")
                           .Add({})) {}

  prometheus::Family<prometheus::Gauge>& kl;
  prometheus::Counter& updates;
  prometheus::Gauge& updates_per_second;
  prometheus::Gauge& critic_loss;
  prometheus::Gauge& critic_loss_ema;
  prometheus::Gauge& temperature;
  prometheus::Family<prometheus::Gauge>& kl_value;
  prometheus::Gauge& kl_value_mean;
  prometheus::Gauge& kl_value_std;
  prometheus::Gauge& kl_value_gear;
  prometheus::Gauge& gear_entropy;
  prometheus::Gauge& gear_off_source;
  prometheus::Gauge& kl_mean;
  prometheus::Gauge& kl_std;
  prometheus::Gauge& kl_gear;
  prometheus::Gauge& policy_version;
  prometheus::Gauge& residual_active;
  prometheus::Counter& sampled_transitions;
  prometheus::Counter& replay_retries;
};

// Updates per second over a sliding window.
class RateWindow {
 public:
  double Add(int64_t updates) {
    const auto now = std::chrono::steady_clock::now();
    points_.emplace_back(now, updates);
    while (points_.size() > 2 && now - points_.front().first > std::chrono::seconds(10)) {
      points_.pop_front();
    }
    const double span = std::chrono::duration<double>(now - points_.front().first).count();
    return span > 0 ? (updates - points_.front().second) / span : 0.0;
  }

 private:
  std::deque<std::pair<std::chrono::steady_clock::time_point, int64_t>> points_;
};

}  // namespace

std::string LearnerCheckpointDir(const std::string& out_dir) { return out_dir + "/checkpoint"; }

absl::Status LearnerConfig::Validate() const {
  if (replay_address.empty())
    return Invalid("replay_address", "is required (host:port of rpl-replay)");
  if (!HasPort(replay_address)) {
    return Invalid("replay_address", absl::StrCat("'", replay_address, "' is not host:port"));
  }
  if (!HasPort(listen_address)) {
    return Invalid("listen_address", absl::StrCat("'", listen_address, "' is not host:port"));
  }
  if (!HasPort(metrics_address)) {
    return Invalid("metrics_address", absl::StrCat("'", metrics_address, "' is not host:port"));
  }
  if (out_dir.empty()) return Invalid("out_dir", "is empty");
  RETURN_IF_ERROR(tls.Validate());  // "tls.FIELD ..."
  if (tls.enabled() && fleet.empty()) {
    return Invalid("fleet", "is required with tls (the fleet whose actors this learner serves)");
  }
  if (!fleet.empty()) {
    if (auto id = ParseIdentityUri(IdentityUri({fleet, "learner", "learner"})); !id.ok()) {
      return Invalid("fleet",
                     absl::StrCat("'", fleet, "' has to be 1..64 bytes of letters, digits, _ . -"));
    }
  }
  if (sequence_length < 2) {
    return Invalid("sequence_length", absl::StrCat(sequence_length, " has to be >= 2"));
  }
  if (batch_transitions < 1) {
    return Invalid("batch_transitions", absl::StrCat(batch_transitions, " has to be >= 1"));
  }
  if (static_cast<int64_t>(sequences_per_batch()) * sequence_length > (int64_t{1} << 31)) {
    return Invalid("batch_transitions", absl::StrCat(batch_transitions, " is too large"));
  }
  if (publish_every_updates < 1) {
    return Invalid("publish_every_updates", absl::StrCat(publish_every_updates, " has to be >= 1"));
  }
  if (checkpoint_every_updates < 1) {
    return Invalid("checkpoint_every_updates",
                   absl::StrCat(checkpoint_every_updates, " has to be >= 1"));
  }
  if (max_updates < 0) {
    return Invalid("max_updates", absl::StrCat(max_updates, " has to be >= 0 (0: until stopped)"));
  }
  RETURN_IF_ERROR(gate.Validate());  // "critic_loss_threshold (...) ...", "gate_min_updates ..."
  if (replay_retry_initial <= absl::ZeroDuration() || replay_retry_max < replay_retry_initial) {
    return Invalid("replay_retry_initial", "has to be > 0 and <= replay_retry_max");
  }
  RETURN_IF_ERROR(controller.Validate());  // "controller.FIELD (...) ..."
  RETURN_IF_ERROR(mpo.Validate());         // "mpo.FIELD (...) ..."
  RETURN_IF_ERROR(InSim(sim.Validate()));
  return absl::OkStatus();
}

absl::StatusOr<LearnerConfig> LoadLearnerConfig(const std::string& path) {
  ASSIGN_OR_RETURN(YamlDocument doc, YamlDocument::LoadFile(path));
  LearnerConfig c;
  YamlSection root = doc.root();
  std::string agent = policy::AgentKindName(c.agent);
  root.Read("agent", &agent);
  root.Read("replay_address", &c.replay_address);
  root.Read("listen_address", &c.listen_address);
  root.Read("metrics_address", &c.metrics_address);
  root.Read("out_dir", &c.out_dir);
  root.Read("signing_key_path", &c.signing_key_path);
  root.Read("fleet", &c.fleet);
  ReadTlsConfig(root.Section("tls"), path, &c.tls);
  root.Read("batch_transitions", &c.batch_transitions);
  root.Read("sequence_length", &c.sequence_length);
  root.Read("publish_every_updates", &c.publish_every_updates);
  root.Read("checkpoint_every_updates", &c.checkpoint_every_updates);
  uint64_t max_updates = 0;
  root.Read("max_updates", &max_updates);
  absl::Status gate = ReadGateOptions(root, &c.gate);
  root.Read("seed", &c.seed);
  ReadControllerConfig(root.Section("controller"), &c.controller);
  ReadMpoConfig(root.Section("mpo"), &c.mpo);
  fleet_sim::ReadSimConfig(root.Section("sim"), &c.sim);
  RETURN_IF_ERROR(doc.Finish());
  if (!gate.ok()) return absl::InvalidArgumentError(absl::StrCat(path, ": ", gate.message()));
  if (max_updates > static_cast<uint64_t>(INT64_MAX)) {
    return absl::InvalidArgumentError(absl::StrCat(root.Where("max_updates"), ": too large"));
  }
  c.max_updates = static_cast<int64_t>(max_updates);
  auto kind = policy::ParseAgentKind(agent);
  if (!kind.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat(root.Where("agent"), ": ", kind.status().message()));
  }
  c.agent = *kind;
  c.mpo.seed = c.seed;
  RETURN_IF_ERROR(root.AtField(c.Validate()));
  if (absl::Status files = CheckTlsFiles(c.tls); !files.ok()) {
    return absl::Status(files.code(), absl::StrCat(doc.file(), ": ", files.message()));
  }
  return c;
}

namespace {

// One run of rpl-learner: what RunLearner sets up, the sampling loop and the orderly end.
class LearnerRun {
 public:
  LearnerRun(const LearnerConfig& config, const std::atomic<bool>* stop,
             const LearnerCallbacks& callbacks)
      : config_(config), stop_(stop), callbacks_(callbacks) {}

  // The store (signing key), the learner, the checkpoint restored, the first version, the
  // metrics and policy servers, the replay client.
  absl::Status SetUp();
  // Samples and updates until stopped or max_updates; then the last checkpoint and shutdown.
  absl::Status Run();

 private:
  void Log(const std::string& line) const {
    if (callbacks_.on_log) {
      callbacks_.on_log(line);
    } else {
      std::fprintf(stderr, "rpl-learner: %s\n", line.c_str());
    }
  }
  bool Stopping() const { return stop_ != nullptr && stop_->load(); }
  absl::Status OpenStore();
  absl::Status Restore();
  absl::Status StartServing();
  // The three files as one set: written into checkpoint.next, then swapped in
  // (common/atomic_dir.h).
  absl::Status Checkpoint();
  // One batch from the replay service: Ok and a batch, or the error that ends the loop (with
  // *retry when the next attempt may succeed, after the backoff it waited).
  absl::StatusOr<replay::ReplayBatch> NextBatch(bool* retry);
  // The update of one batch, its metrics and the checkpoint when due.
  absl::Status Learn(replay::ReplayBatch batch);

  const LearnerConfig& config_;
  const std::atomic<bool>* const stop_;
  const LearnerCallbacks& callbacks_;
  std::unique_ptr<PolicyStore> store_;
  std::unique_ptr<LearnerCore> core_;
  MpoLearner* learner_ = nullptr;
  int width_ = 0;
  std::string ckpt_;
  ServiceState state_;
  bool have_ckpt_ = false;
  std::shared_ptr<const PublishedPolicy> first_;
  std::unique_ptr<MetricsServer> metrics_server_;
  std::unique_ptr<LearnerMetrics> metrics_;
  std::unique_ptr<PolicyServer> server_;
  std::unique_ptr<replay::ReplayClient> client_;
  // The sampling loop's state.
  bool streaming_ = false, failing_ = false;
  absl::Duration backoff_;
  RateWindow rate_;
  int64_t last_checkpoint_ = -1;
};

absl::Status LearnerRun::OpenStore() {
  std::error_code ec;
  fs::create_directories(config_.out_dir, ec);
  if (ec) {
    return absl::InvalidArgumentError(
        absl::StrCat("out_dir: cannot create ", config_.out_dir, ": ", ec.message()));
  }
  std::shared_ptr<const SigningKey> signing_key;
  if (!config_.signing_key_path.empty()) {
    absl::StatusOr<SigningKey> key = SigningKey::Load(config_.signing_key_path);
    if (!key.ok()) {
      return absl::Status(key.status().code(),
                          absl::StrCat("signing_key_path: ", key.status().message()));
    }
    signing_key = std::make_shared<const SigningKey>(*std::move(key));
    Log(absl::StrCat("signing published versions with key ", signing_key->key_id(), " (",
                     config_.signing_key_path, ")"));
  }
  ASSIGN_OR_RETURN(store_, PolicyStore::Open({.directory = PolicyVersionsDir(config_.out_dir),
                                              .signing_key = signing_key}));
  return absl::OkStatus();
}

absl::Status LearnerRun::Restore() {
  ckpt_ = LearnerCheckpointDir(config_.out_dir);
  state_.agent = config_.agent;
  // A checkpoint interrupted by a crash leaves checkpoint.next beside a complete checkpoint/.
  ASSIGN_OR_RETURN(std::string recovered, RecoverDirectory(ckpt_));
  if (!recovered.empty()) Log(recovered);
  std::error_code ec;
  for (const char* f : kCheckpointFiles) have_ckpt_ = have_ckpt_ || fs::exists(ckpt_ + "/" + f, ec);
  if (!have_ckpt_) return absl::OkStatus();
  auto restored = [&]() -> absl::Status {
    ASSIGN_OR_RETURN(state_, LoadState(ckpt_ + "/" + kStateFile));
    if (state_.agent != config_.agent) {
      return absl::FailedPreconditionError(
          absl::StrCat(ckpt_, "/", kStateFile, ": the checkpoint is of agent ",
                       policy::AgentKindName(state_.agent), ", the config says ",
                       policy::AgentKindName(config_.agent)));
    }
    RETURN_IF_ERROR(learner_->Restore(ckpt_));
    if (learner_->num_updates() != state_.updates) {
      return absl::DataLossError(
          absl::StrCat(ckpt_, ": learner_state.bin holds ", learner_->num_updates(), " updates, ",
                       kStateFile, " ", state_.updates, " (mismatched checkpoint files)"));
    }
    core_->gate().Restore(state_.residual_active, state_.critic_loss_ema);
    return absl::OkStatus();
  }();
  if (!restored.ok()) {
    return absl::Status(restored.code(),
                        absl::StrCat("cannot restore the checkpoint: ", restored.message()));
  }
  Log(absl::StrCat("restored ", ckpt_, " at update ", learner_->num_updates(), " (residual ",
                   core_->gate().policy_applied() ? "active" : "off", ")"));
  return absl::OkStatus();
}

absl::Status LearnerRun::Checkpoint() {
  state_.updates = learner_->num_updates();
  state_.residual_active = core_->gate().open();
  state_.critic_loss_ema = core_->gate().critic_loss_ema();
  RETURN_IF_ERROR(ReplaceDirectoryAtomically(ckpt_, [&](const std::string& dir) -> absl::Status {
    RETURN_IF_ERROR(learner_->Save(dir));
    return WriteFileAtomically(dir + "/" + kStateFile, FormatState(state_));
  }));
  if (callbacks_.on_checkpoint) callbacks_.on_checkpoint(learner_->num_updates());
  return absl::OkStatus();
}

absl::Status LearnerRun::StartServing() {
  ASSIGN_OR_RETURN(metrics_server_, MetricsServer::Start(config_.metrics_address));
  try {
    metrics_ = std::make_unique<LearnerMetrics>(metrics_server_->registry());
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("metrics: ", e.what()));
  }
  ASSIGN_OR_RETURN(
      server_, PolicyServer::Start(store_.get(), {.listen_address = config_.listen_address,
                                                  .metrics_registry = &metrics_server_->registry(),
                                                  .tls = config_.tls,
                                                  .fleet = config_.fleet}));
  LearnerMetrics& metrics = *metrics_;
  metrics.updates.Increment(static_cast<double>(learner_->num_updates()));
  metrics.sampled_transitions.Increment(static_cast<double>(state_.sampled_transitions));
  if (core_->gate().critic_loss_ema() >= 0) {
    metrics.critic_loss_ema.Set(core_->gate().critic_loss_ema());
  }
  metrics.policy_version.Set(static_cast<double>(first_->version));
  metrics.residual_active.Set(first_->residual_active ? 1 : 0);
  Log(absl::StrCat("agent ", policy::AgentKindName(config_.agent), ", observation ",
                   config_.sim.observation, ", replay ", config_.replay_address, ", batches of ",
                   config_.sequences_per_batch(), " x ", config_.sequence_length,
                   " steps, publish every ", config_.publish_every_updates, ", checkpoint every ",
                   config_.checkpoint_every_updates, " updates, out_dir ", config_.out_dir,
                   ", gRPC ", TlsSummary(config_.tls),
                   config_.fleet.empty() ? "" : absl::StrCat(", fleet ", config_.fleet)));
  if (config_.tls.unset()) Log(absl::StrCat("warning: gRPC ", TlsSummary(config_.tls)));
  if (callbacks_.on_listening) callbacks_.on_listening(server_->address());
  if (callbacks_.on_metrics) callbacks_.on_metrics(metrics_server_->address());
  if (callbacks_.on_published) callbacks_.on_published(first_->version, learner_->num_updates());
  return absl::OkStatus();
}

absl::Status LearnerRun::SetUp() {
  // The truck's gearbox: the controller's number of gears, as the published policies carry it.
  ASSIGN_OR_RETURN(fleet_sim::Gearbox gearbox, fleet_sim::LoadGearbox(config_.sim.transmission));
  policy::ControllerConfig controller = config_.controller;
  controller.num_gears = gearbox.num_gears();
  RETURN_IF_ERROR(OpenStore());
  // The state the actors report (sim.observation, validated by LoadLearnerConfig): the
  // networks' input size and the width of the replay rows asked for.
  absl::StatusOr<policy::ObservationMode> observation =
      policy::ParseObservationMode(config_.sim.observation);
  if (!observation.ok()) return InSim(observation.status());
  MpoConfig mpo = config_.mpo;
  mpo.seed = config_.seed;
  ASSIGN_OR_RETURN(core_,
                   LearnerCore::Create({.agent = config_.agent,
                                        .observation = *observation,
                                        .controller = controller,
                                        .mpo = mpo,
                                        .gate = config_.gate,
                                        .store = store_.get(),
                                        .publish_every_updates = config_.publish_every_updates}));
  learner_ = &core_->learner();
  width_ = learner_->layout().width();
  RETURN_IF_ERROR(Restore());
  // The current network, at once: vehicles get it and the gate flag before any update.
  // Over a rollback (`rpl policy rollback` while the learner was stopped) nothing is published
  // at start: the fleet stays on the rollback until the next scheduled publication.
  first_ = store_->Latest();
  if (first_ != nullptr && first_->rollback) {
    Log(absl::StrCat("holding rollback version ", first_->version, " (the weights of version ",
                     first_->rollback_to_version, ") until the next publication"));
  } else {
    ASSIGN_OR_RETURN(first_, core_->Publish());
  }
  RETURN_IF_ERROR(StartServing());
  ASSIGN_OR_RETURN(client_, replay::ReplayClient::Create(
                                {.server_address = config_.replay_address, .tls = config_.tls}));
  return absl::OkStatus();
}

absl::StatusOr<replay::ReplayBatch> LearnerRun::NextBatch(bool* retry) {
  *retry = false;
  const int sequences = config_.sequences_per_batch();
  if (!streaming_) {
    const uint32_t request_transitions = static_cast<uint32_t>(sequences) * config_.sequence_length;
    RETURN_IF_ERROR(client_->StartSampling(request_transitions, config_.sequence_length, width_));
    streaming_ = true;
  }
  absl::StatusOr<replay::ReplayBatch> batch = client_->Next();
  if (!batch.ok()) {
    streaming_ = false;
    if (Stopping()) return absl::CancelledError("stopping");
    if (absl::IsInvalidArgument(batch.status())) {
      // The service's table does not fit this learner: retrying cannot help.
      return absl::FailedPreconditionError(absl::StrCat(
          "replay service ", config_.replay_address,
          " rejects the sample request: ", batch.status().message(),
          " (this learner's rows: agent ", policy::AgentKindName(config_.agent),
          ", sim.observation ", config_.sim.observation, ": ", learner_->layout().obs_size,
          " observation floats + 5; the replay service's agent and observation have to be the "
          "same)"));
    }
    metrics_->replay_retries.Increment();
    Log(absl::StrCat("replay service ", config_.replay_address, ": ", batch.status().ToString(),
                     "; retrying in ", absl::FormatDuration(backoff_)));
    failing_ = true;
    const absl::Time until = absl::Now() + backoff_;
    while (!Stopping() && absl::Now() < until) absl::SleepFor(absl::Milliseconds(20));
    backoff_ = std::min(2 * backoff_, config_.replay_retry_max);
    *retry = true;
    return batch.status();
  }
  if (failing_) {
    Log(absl::StrCat("replay service ", config_.replay_address, ": sampling again"));
    failing_ = false;
  }
  backoff_ = config_.replay_retry_initial;
  if (batch->num_sequences != sequences || batch->length != config_.sequence_length ||
      batch->width != width_) {
    return absl::DataLossError(
        absl::StrCat("replay service ", config_.replay_address, " sent a batch of ",
                     batch->num_sequences, " x ", batch->length, " x ", batch->width,
                     ", asked for ", sequences, " x ", config_.sequence_length, " x ", width_));
  }
  return batch;
}

absl::Status LearnerRun::Learn(replay::ReplayBatch batch) {
  SequenceBatch sb;
  sb.num_sequences = batch.num_sequences;
  sb.length = batch.length;
  sb.data = std::move(batch.data);
  std::shared_ptr<const PublishedPolicy> published;
  ASSIGN_OR_RETURN(const UpdateStats st, core_->Update(sb, &published));
  const int64_t updates = learner_->num_updates();
  const int64_t transitions = int64_t{sb.num_sequences} * (sb.length - 1);
  state_.sampled_transitions += transitions;
  LearnerMetrics& metrics = *metrics_;
  metrics.updates.Increment();
  metrics.sampled_transitions.Increment(static_cast<double>(transitions));
  metrics.updates_per_second.Set(rate_.Add(updates));
  metrics.critic_loss.Set(st.critic_loss);
  metrics.critic_loss_ema.Set(core_->gate().critic_loss_ema());
  metrics.temperature.Set(st.temperature);
  metrics.kl_mean.Set(st.alpha_mean);
  metrics.kl_std.Set(st.alpha_std);
  metrics.kl_gear.Set(st.alpha_gear);
  metrics.kl_value_mean.Set(st.kl_mean);
  metrics.kl_value_std.Set(st.kl_std);
  metrics.kl_value_gear.Set(st.kl_gear);
  metrics.gear_entropy.Set(st.gear_entropy);
  metrics.gear_off_source.Set(st.gear_off_source);
  if (published != nullptr) {
    metrics.policy_version.Set(static_cast<double>(published->version));
    metrics.residual_active.Set(published->residual_active ? 1 : 0);
    if (callbacks_.on_published) callbacks_.on_published(published->version, updates);
  }
  if (updates % config_.checkpoint_every_updates == 0) {
    RETURN_IF_ERROR(Checkpoint());
    last_checkpoint_ = updates;
  }
  return absl::OkStatus();
}

absl::Status LearnerRun::Run() {
  // Wakes a Next() that waits for the replay service (e.g. on its rate limiter) once stopping.
  std::atomic<bool> loop_done{false};
  std::thread interrupter([&] {
    while (!loop_done.load()) {
      if (Stopping()) client_->Interrupt();
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  });
  backoff_ = config_.replay_retry_initial;
  last_checkpoint_ = have_ckpt_ ? learner_->num_updates() : -1;
  absl::Status result;
  while (!Stopping() &&
         (config_.max_updates == 0 || learner_->num_updates() < config_.max_updates)) {
    bool retry = false;
    absl::StatusOr<replay::ReplayBatch> batch = NextBatch(&retry);
    if (retry) continue;
    if (!batch.ok()) {
      if (!absl::IsCancelled(batch.status()) || !Stopping()) result = batch.status();
      break;
    }
    result = Learn(*std::move(batch));
    if (!result.ok()) break;
  }
  loop_done.store(true);
  interrupter.join();
  if (streaming_) client_->Cancel();
  if (result.ok()) {
    Log(absl::StrCat(Stopping() ? "stopping" : "reached max_updates", " at update ",
                     learner_->num_updates()));
    if (last_checkpoint_ != learner_->num_updates()) result = Checkpoint();
  }
  server_->Shutdown();
  store_->Close();
  return result;
}

}  // namespace

absl::Status RunLearner(const LearnerConfig& config, const std::atomic<bool>* stop,
                        const LearnerCallbacks& callbacks) {
  RETURN_IF_ERROR(config.Validate());
  LearnerRun run(config, stop, callbacks);
  RETURN_IF_ERROR(run.SetUp());
  return run.Run();
}

}  // namespace rpl::learner
