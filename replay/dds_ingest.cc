#include "replay/dds_ingest.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/atomic_file.h"
#include "dds/dds.h"
#include "experience.h"
#include "experience_topic.h"

namespace rpl::replay {
namespace {

using ::rpl::dds::DdsError;

bool Finite(float v) { return std::isfinite(v); }

}  // namespace

std::optional<RejectReason> ValidateChunk(const rpl_ExperienceChunk& chunk, int obs_size) {
  const size_t id_len = strnlen(chunk.vehicle_id, sizeof(chunk.vehicle_id));
  if (id_len == 0 || id_len == sizeof(chunk.vehicle_id)) return RejectReason::kVehicleId;
  const uint32_t n = chunk.steps._length;
  if (n == 0 || n > static_cast<uint32_t>(rpl_kMaxChunkSteps) || chunk.steps._buffer == nullptr) {
    return RejectReason::kChunkSize;
  }
  if (chunk.first_step > std::numeric_limits<uint64_t>::max() - n) return RejectReason::kStepNumber;
  for (uint32_t i = 0; i < n; ++i) {
    const rpl_ExperienceStep& s = chunk.steps._buffer[i];
    if (s.observation._length != static_cast<uint32_t>(obs_size) ||
        (obs_size > 0 && s.observation._buffer == nullptr)) {
      return RejectReason::kObservationSize;
    }
    for (int k = 0; k < obs_size; ++k) {
      if (!Finite(s.observation._buffer[k])) return RejectReason::kNonFinite;
    }
    if (!Finite(s.source_torque_nm) || !Finite(s.applied_torque_nm) || !Finite(s.action_torque) ||
        !Finite(s.log_prob) || !Finite(s.reward)) {
      return RejectReason::kNonFinite;
    }
    for (float t : s.reward_terms) {
      if (!Finite(t)) return RejectReason::kNonFinite;
    }
    if (s.action_gear < 0 || s.action_gear > 2) return RejectReason::kGearIndex;
    if (s.source_gear_change < -1 || s.source_gear_change > 1 || s.applied_gear_change < -1 ||
        s.applied_gear_change > 1) {
      return RejectReason::kGearChange;
    }
    for (float t : s.reward_terms) {
      if (t < 0.0f || t > 1.0f) return RejectReason::kRewardTerm;
    }
    if (s.plant_steps < 1 || s.plant_steps > kMaxPlantSteps || (s.done && s.plant_steps != 1)) {
      return RejectReason::kPlantSteps;
    }
  }
  return std::nullopt;
}

absl::Status IngestOptions::Validate() const {
  if (domain_id < 0 || domain_id > 230) {
    return absl::InvalidArgumentError(
        absl::StrCat("domain_id (", domain_id, ") has to be in 0..230"));
  }
  if (topic.empty()) return absl::InvalidArgumentError("topic has to be non-empty");
  if (obs_size != 4 && obs_size != 6 && obs_size != 7 && obs_size != 9) {
    return absl::InvalidArgumentError(
        absl::StrCat("obs_size (", obs_size,
                     ") has to be 4 or 6 (rl, rpl: paper state) or 7 or 9 (eco_assist)"));
  }
  if (sequence_length < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("sequence_length (", sequence_length, ") has to be >= 2"));
  }
  if (!(discount > 0.0 && discount <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("discount (", discount, ") has to be in (0, 1]"));
  }
  if (max_pending_chunks < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_pending_chunks (", max_pending_chunks, ") has to be >= 1"));
  }
  if (max_samples_per_take < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_samples_per_take (", max_samples_per_take, ") has to be >= 1"));
  }
  if (max_held_chunks < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_held_chunks (", max_held_chunks, ") has to be >= 0"));
  }
  if (hold_timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError(
        absl::StrCat("hold_timeout (", absl::FormatDuration(hold_timeout), ") has to be > 0"));
  }
  if (!log.dir.empty()) {
    if (absl::Status s = log.Validate(); !s.ok()) {
      return absl::InvalidArgumentError(absl::StrCat("log.", s.message()));
    }
  }
  return absl::OkStatus();
}

IngestCoreOptions IngestOptions::core() const {
  IngestCoreOptions c;
  c.obs_size = obs_size;
  c.sequence_length = sequence_length;
  c.discount = discount;
  c.log = log;
  c.max_held_chunks = max_held_chunks;
  c.hold_timeout = hold_timeout;
  return c;
}

ExperienceIngest::ExperienceIngest(const IngestOptions& options, Table* table)
    : options_(options),
      core_(std::make_unique<IngestCore>(
          options.core(), table,
          [this](const std::string& id, uint64_t next_step) { PublishAck(id, next_step); })) {}

absl::StatusOr<std::unique_ptr<ExperienceIngest>> ExperienceIngest::Create(
    const IngestOptions& options, Table* table) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  if (table == nullptr) return absl::InvalidArgumentError("table has to be non-null");
  const SequenceSpec want{options.sequence_length, options.obs_size + 5};
  if (!(table->options().spec == want)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "table spec {", table->options().spec.length, ", ", table->options().spec.width,
        "} differs from the ingest's {", want.length, ", ", want.width, "}"));
  }
  std::unique_ptr<ExperienceIngest> ingest(new ExperienceIngest(options, table));
  if (absl::Status s = ingest->Init(); !s.ok()) return s;  // the destructor cleans up
  if (absl::Status s = ingest->core_->Recover(); !s.ok()) return s;
  ingest->core_->MaybeAck();  // the recovered vehicles' acks, at once
  ingest->thread_ = std::thread([p = ingest.get()] { p->Run(); });
  return ingest;
}

absl::Status ExperienceIngest::Init() {
  dds_qos_t* qos = nullptr;
  if (absl::Status st = dds::OpenExperienceTopic(options_.domain_id, options_.topic, DDS_SECS(10),
                                                 &participant_, &topic_, &qos);
      !st.ok()) {
    return st;
  }
  dds_qset_resource_limits(qos, options_.max_pending_chunks, DDS_LENGTH_UNLIMITED,
                           DDS_LENGTH_UNLIMITED);
  reader_ = dds_create_reader(participant_, topic_, qos, nullptr);
  dds_delete_qos(qos);
  if (reader_ < 0) return DdsError("dds_create_reader", reader_);
  read_condition_ = dds_create_readcondition(reader_, DDS_ANY_STATE);
  if (read_condition_ < 0) return DdsError("dds_create_readcondition", read_condition_);
  guard_ = dds_create_guardcondition(participant_);
  if (guard_ < 0) return DdsError("dds_create_guardcondition", guard_);
  waitset_ = dds_create_waitset(participant_);
  if (waitset_ < 0) return DdsError("dds_create_waitset", waitset_);
  if (dds_return_t rc = dds_waitset_attach(waitset_, read_condition_, 0); rc < 0) {
    return DdsError("dds_waitset_attach", rc);
  }
  if (dds_return_t rc = dds_waitset_attach(waitset_, guard_, 1); rc < 0) {
    return DdsError("dds_waitset_attach", rc);
  }
  dds_qos_t* ack_qos = nullptr;
  if (absl::Status st = dds::CreateAckTopic(participant_, dds::AckTopicName(options_.topic),
                                            &ack_topic_, &ack_qos);
      !st.ok()) {
    return st;
  }
  ack_writer_ = dds_create_writer(participant_, ack_topic_, ack_qos, nullptr);
  dds_delete_qos(ack_qos);
  if (ack_writer_ < 0) return DdsError("dds_create_writer", ack_writer_);
  return absl::OkStatus();
}

ExperienceIngest::~ExperienceIngest() { Stop(); }

void ExperienceIngest::Stop() {
  if (stopped_) return;
  stopped_ = true;
  stopping_.store(true);
  core_->set_stopping();
  if (guard_ > 0) dds_set_guardcondition(guard_, true);
  if (thread_.joinable()) thread_.join();
  core_->Sync();
  if (participant_ > 0) dds_delete(participant_);  // and everything created under it
  participant_ = topic_ = reader_ = read_condition_ = guard_ = waitset_ = 0;
  ack_topic_ = ack_writer_ = 0;
}

IngestCounters ExperienceIngest::counters() const { return core_->counters(); }

std::map<std::string, VehicleCounters> ExperienceIngest::vehicle_counters() const {
  return core_->vehicle_counters();
}

bool ExperienceIngest::WaitForChunks(int64_t n, absl::Duration timeout) const {
  return core_->WaitForChunks(n, timeout);
}

int ExperienceIngest::matched_writers() const {
  if (reader_ <= 0) return 0;
  dds_subscription_matched_status_t st;
  if (dds_get_subscription_matched_status(reader_, &st) < 0) return 0;
  return static_cast<int>(st.current_count);
}

void ExperienceIngest::Run() {
  std::vector<dds_attach_t> triggered(2);
  while (!stopping_.load()) {
    // A finite wait only as a safety net: the guard condition wakes Stop() at once.
    // (Also the pace of the fsync interval, held-chunk expiry and snapshot requests.)
    dds_return_t rc = dds_waitset_wait(waitset_, triggered.data(), triggered.size(), DDS_MSECS(50));
    if (rc < 0 || stopping_.load()) break;
    bool guard = false;
    dds_take_guardcondition(guard_, &guard);
    TakeAll();
    core_->ExpireHolds();
    core_->MaybeAck();
    int64_t requested = 0;
    {
      std::lock_guard<std::mutex> lock(snap_mu_);
      requested = snap_requested_;
    }
    if (requested > snap_completed_unlocked_) {
      absl::Status s = core_->Snapshot();
      core_->MaybeAck();
      std::lock_guard<std::mutex> lock(snap_mu_);
      snap_status_ = s;
      snap_completed_ = snap_completed_unlocked_ = requested;
      snap_done_.notify_all();
    }
  }
  // Whoever waits for a snapshot gets an answer.
  std::lock_guard<std::mutex> lock(snap_mu_);
  if (snap_requested_ > snap_completed_) {
    snap_status_ = absl::CancelledError("the ingest stopped before the snapshot");
    snap_completed_ = snap_requested_;
    snap_done_.notify_all();
  }
}

void ExperienceIngest::TakeAll() {
  const int max = options_.max_samples_per_take;
  std::vector<void*> samples(max, nullptr);
  std::vector<dds_sample_info_t> infos(max);
  while (!stopping_.load()) {
    samples[0] = nullptr;  // a null first pointer asks for the reader's loan
    dds_return_t n = dds_take(reader_, samples.data(), infos.data(), max, max);
    if (n <= 0) return;
    for (int i = 0; i < n; ++i) {
      if (infos[i].valid_data) {
        ProcessChunk(*static_cast<const rpl_ExperienceChunk*>(samples[i]));
      }
    }
    dds_return_loan(reader_, samples.data(), n);
    core_->MaybeAck();  // one fsync (every_chunk) for the batch, then its acks
    if (n < max) return;
  }
}

void ExperienceIngest::ProcessChunk(const rpl_ExperienceChunk& chunk) {
  if (const std::optional<RejectReason> reason = ValidateChunk(chunk, options_.obs_size)) {
    core_->Reject(*reason);
    return;
  }
  LoggedChunk c;
  c.vehicle_id.assign(chunk.vehicle_id, strnlen(chunk.vehicle_id, sizeof(chunk.vehicle_id)));
  c.episode = chunk.episode;
  c.first_step = chunk.first_step;
  c.obs_size = options_.obs_size;
  const uint32_t n = chunk.steps._length;
  c.observations.resize(static_cast<size_t>(n) * c.obs_size);
  c.action_torque.resize(n);
  c.reward.resize(n);
  c.log_prob.resize(n);
  c.action_gear.resize(n);
  c.done.resize(n);
  c.plant_steps.resize(n);
  for (uint32_t i = 0; i < n; ++i) {
    const rpl_ExperienceStep& s = chunk.steps._buffer[i];
    std::memcpy(&c.observations[static_cast<size_t>(i) * c.obs_size], s.observation._buffer,
                sizeof(float) * c.obs_size);
    c.action_torque[i] = s.action_torque;
    c.action_gear[i] = s.action_gear;
    c.reward[i] = s.reward;
    c.log_prob[i] = s.log_prob;
    c.done[i] = s.done ? 1 : 0;
    c.plant_steps[i] = static_cast<uint8_t>(s.plant_steps);
  }
  core_->Offer(std::move(c));
}

void ExperienceIngest::PublishAck(const std::string& id, uint64_t next_step) {
  if (ack_writer_ <= 0) return;
  rpl_ExperienceAck ack;
  std::memset(&ack, 0, sizeof(ack));
  std::memcpy(ack.vehicle_id, id.data(), std::min(id.size(), sizeof(ack.vehicle_id) - 1));
  ack.next_step = next_step;
  dds_write(ack_writer_, &ack);  // KEEP_LAST 1: never blocks for long; a lost one is superseded
}

absl::Status ExperienceIngest::Snapshot() {
  if (!thread_.joinable() || stopped_) return core_->Snapshot();
  std::unique_lock<std::mutex> lock(snap_mu_);
  const int64_t want = ++snap_requested_;
  if (guard_ > 0) dds_set_guardcondition(guard_, true);
  snap_done_.wait(lock, [&] { return snap_completed_ >= want; });
  return snap_status_;
}

}  // namespace rpl::replay
