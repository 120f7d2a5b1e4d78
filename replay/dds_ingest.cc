#include "replay/dds_ingest.h"

#include <cmath>
#include <cstring>
#include <limits>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "dds/dds.h"
#include "experience.h"
#include "experience_topic.h"

namespace rpl::replay {
namespace {

using ::rpl::dds::DdsError;

bool Finite(float v) { return std::isfinite(v); }

// A vehicle may claim any 64-bit step number, so step differences (gaps, overlaps) are clamped
// to the counters' int64 range, and the counters saturate there, rather than wrapping negative.
int64_t StepCount(uint64_t n) {
  return n > static_cast<uint64_t>(std::numeric_limits<int64_t>::max())
             ? std::numeric_limits<int64_t>::max()
             : static_cast<int64_t>(n);
}
void AddSaturating(int64_t* counter, int64_t n) {
  *counter = n > std::numeric_limits<int64_t>::max() - *counter
                 ? std::numeric_limits<int64_t>::max()
                 : *counter + n;
}

}  // namespace

const char* RejectReasonName(RejectReason reason) {
  switch (reason) {
    case RejectReason::kVehicleId:
      return "vehicle_id";
    case RejectReason::kChunkSize:
      return "chunk_size";
    case RejectReason::kStepNumber:
      return "step_number";
    case RejectReason::kObservationSize:
      return "observation_size";
    case RejectReason::kNonFinite:
      return "non_finite";
    case RejectReason::kGearIndex:
      return "gear_index";
    case RejectReason::kGearChange:
      return "gear_change";
    case RejectReason::kRewardTerm:
      return "reward_term";
    case RejectReason::kNumReasons:
      break;
  }
  return "unknown";
}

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
  }
  return std::nullopt;
}

absl::Status IngestOptions::Validate() const {
  if (domain_id < 0 || domain_id > 230) {
    return absl::InvalidArgumentError(
        absl::StrCat("domain_id (", domain_id, ") has to be in 0..230"));
  }
  if (topic.empty()) return absl::InvalidArgumentError("topic has to be non-empty");
  if (obs_size != 4 && obs_size != 6) {
    return absl::InvalidArgumentError(absl::StrCat("obs_size (", obs_size, ") has to be 4 or 6"));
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
  return absl::OkStatus();
}

ExperienceIngest::ExperienceIngest(const IngestOptions& options, Table* table)
    : options_(options), layout_{options.obs_size}, table_(table), row_(layout_.width()) {}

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
  ingest->thread_ = std::thread([p = ingest.get()] { p->Run(); });
  return ingest;
}

absl::Status ExperienceIngest::Init() {
  dds_qos_t* qos = nullptr;
  if (absl::Status st = dds::OpenExperienceTopic(options_.domain_id, options_.topic,
                                                 DDS_SECS(10), &participant_, &topic_, &qos);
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
  return absl::OkStatus();
}

ExperienceIngest::~ExperienceIngest() { Stop(); }

void ExperienceIngest::Stop() {
  if (stopped_) return;
  stopped_ = true;
  stopping_.store(true);
  if (guard_ > 0) dds_set_guardcondition(guard_, true);
  if (thread_.joinable()) thread_.join();
  if (participant_ > 0) dds_delete(participant_);  // and everything created under it
  participant_ = topic_ = reader_ = read_condition_ = guard_ = waitset_ = 0;
}

IngestCounters ExperienceIngest::counters() const {
  std::lock_guard<std::mutex> lock(mu_);
  return counters_;
}

std::map<std::string, VehicleCounters> ExperienceIngest::vehicle_counters() const {
  std::lock_guard<std::mutex> lock(mu_);
  return vehicle_counters_;
}

bool ExperienceIngest::WaitForChunks(int64_t n, absl::Duration timeout) const {
  std::unique_lock<std::mutex> lock(mu_);
  return received_.wait_for(lock, absl::ToChronoNanoseconds(timeout),
                            [&] { return counters_.chunks_received >= n; });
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
    dds_return_t rc = dds_waitset_wait(waitset_, triggered.data(), triggered.size(), DDS_SECS(1));
    if (rc < 0 || stopping_.load()) break;
    TakeAll();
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
    if (n < max) return;
  }
}

void ExperienceIngest::ProcessChunk(const rpl_ExperienceChunk& chunk) {
  IngestCounters delta;
  delta.chunks_received = 1;
  std::vector<Sequence> ready;
  std::string id;  // set for a valid chunk
  uint64_t next_step = 0;
  const std::optional<RejectReason> reason = ValidateChunk(chunk, options_.obs_size);
  if (reason) {
    delta.chunks_rejected = 1;
    delta.rejected_by_reason[static_cast<int>(*reason)] = 1;
  } else {
    id.assign(chunk.vehicle_id, strnlen(chunk.vehicle_id, sizeof(chunk.vehicle_id)));
    const uint64_t first = chunk.first_step, n = chunk.steps._length;
    auto it = vehicles_.find(id);
    if (it == vehicles_.end()) {
      it = vehicles_.emplace(id, VehicleState(options_.sequence_length, layout_.width())).first;
      it->second.next_step = first;
      it->second.episode = chunk.episode;
      delta.vehicles = 1;
    }
    VehicleState& v = it->second;
    uint64_t skip = 0;
    if (first + n <= v.next_step) {
      delta.duplicate_chunks = 1;
      delta.duplicate_steps = StepCount(n);
      skip = n;
    } else if (first < v.next_step) {
      skip = v.next_step - first;
      delta.duplicate_steps = StepCount(skip);
    } else if (first > v.next_step) {
      delta.gaps = 1;
      delta.missing_steps = StepCount(first - v.next_step);
      v.adder.Clear();
    }
    if (skip < n) {
      if (chunk.episode != v.episode) {
        v.adder.Clear();
        v.episode = chunk.episode;
      }
      for (uint64_t i = skip; i < n; ++i) {
        const rpl_ExperienceStep& s = chunk.steps._buffer[i];
        if (s.done) {
          EncodeFinalStep(layout_, s.observation._buffer, options_.discount, row_.data());
        } else {
          EncodeStep(layout_, s.observation._buffer, s.action_torque, s.action_gear, s.reward,
                     options_.discount, s.log_prob, row_.data());
        }
        Sequence seq;
        if (v.adder.Add(row_.data(), &seq)) {
          seq.source = id;
          ready.push_back(std::move(seq));
        }
        if (s.done) v.adder.Clear();
      }
      v.next_step = first + n;
      delta.chunks_accepted = 1;
      delta.steps_accepted = static_cast<int64_t>(n - skip);
    }
    next_step = v.next_step;
  }
  // Insert outside the counters' lock: an insert may wait for the rate limiter.
  for (Sequence& seq : ready) {
    absl::Status s;
    do {
      s = table_->Insert(seq, absl::Milliseconds(100));
    } while (absl::IsDeadlineExceeded(s) && !stopping_.load());
    if (s.ok()) {
      ++delta.sequences_inserted;
    } else {
      ++delta.insert_failures;
    }
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    IngestCounters& c = counters_;
    c.chunks_received += delta.chunks_received;
    c.chunks_accepted += delta.chunks_accepted;
    c.chunks_rejected += delta.chunks_rejected;
    for (int r = 0; r < kNumRejectReasons; ++r)
      c.rejected_by_reason[r] += delta.rejected_by_reason[r];
    c.steps_accepted += delta.steps_accepted;
    c.sequences_inserted += delta.sequences_inserted;
    c.insert_failures += delta.insert_failures;
    c.gaps += delta.gaps;
    AddSaturating(&c.missing_steps, delta.missing_steps);
    c.duplicate_chunks += delta.duplicate_chunks;
    AddSaturating(&c.duplicate_steps, delta.duplicate_steps);
    c.vehicles += delta.vehicles;
    if (!id.empty()) {
      VehicleCounters& vc = vehicle_counters_[id];
      vc.steps_accepted += delta.steps_accepted;
      AddSaturating(&vc.missing_steps, delta.missing_steps);
      AddSaturating(&vc.duplicate_steps, delta.duplicate_steps);
      vc.next_step = next_step;
    }
  }
  received_.notify_all();
}

}  // namespace rpl::replay
