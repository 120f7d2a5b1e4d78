#include "actor/experience_writer.h"

#include <chrono>
#include <cstring>
#include <thread>
#include <utility>

#include "absl/strings/str_cat.h"
#include "dds/dds.h"
#include "experience.h"
#include "experience_topic.h"

namespace rpl::actor {
namespace {

using ::rpl::dds::DdsError;

dds_duration_t ToDds(absl::Duration d) {
  if (d == absl::InfiniteDuration()) return DDS_INFINITY;
  if (d <= absl::ZeroDuration()) return 0;
  return absl::ToInt64Nanoseconds(d);
}

constexpr size_t kMaxVehicleIdBytes = sizeof(rpl_ExperienceChunk{}.vehicle_id) - 1;

}  // namespace

absl::Status ExperienceWriterOptions::Validate() const {
  if (domain_id < 0 || domain_id > 230) {
    return absl::InvalidArgumentError(
        absl::StrCat("domain_id (", domain_id, ") has to be in 0..230"));
  }
  if (topic.empty()) return absl::InvalidArgumentError("topic has to be non-empty");
  if (chunk_steps < 1 || chunk_steps > rpl_kMaxChunkSteps) {
    return absl::InvalidArgumentError(
        absl::StrCat("chunk_steps (", chunk_steps, ") has to be in 1..", rpl_kMaxChunkSteps));
  }
  if (resend_buffer_steps < 0 || (resend_buffer_steps > 0 && resend_buffer_steps < chunk_steps)) {
    return absl::InvalidArgumentError(absl::StrCat("resend_buffer_steps (", resend_buffer_steps,
                                                   ") has to be 0 or >= chunk_steps (",
                                                   chunk_steps, ")"));
  }
  if (resend_stall <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError(
        absl::StrCat("resend_stall (", absl::FormatDuration(resend_stall), ") has to be > 0"));
  }
  if (max_blocking < absl::ZeroDuration()) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_blocking (", absl::FormatDuration(max_blocking), ") has to be >= 0"));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<ExperienceWriter>> ExperienceWriter::Create(
    const ExperienceWriterOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  std::unique_ptr<ExperienceWriter> w(new ExperienceWriter(options));
  if (absl::Status s = w->Init(); !s.ok()) return s;
  return w;
}

absl::Status ExperienceWriter::Init() {
  dds_qos_t* qos = nullptr;
  if (absl::Status st = dds::OpenExperienceTopic(options_.domain_id, options_.topic,
                                                 ToDds(options_.max_blocking), &participant_,
                                                 &topic_, &qos);
      !st.ok()) {
    return st;
  }
  writer_ = dds_create_writer(participant_, topic_, qos, nullptr);
  dds_delete_qos(qos);
  if (writer_ < 0) return DdsError("dds_create_writer", writer_);
  if (!resend()) return absl::OkStatus();
  dds_qos_t* ack_qos = nullptr;
  if (absl::Status st = dds::CreateAckTopic(participant_, dds::AckTopicName(options_.topic),
                                            &ack_topic_, &ack_qos);
      !st.ok()) {
    return st;
  }
  ack_reader_ = dds_create_reader(participant_, ack_topic_, ack_qos, nullptr);
  dds_delete_qos(ack_qos);
  if (ack_reader_ < 0) return DdsError("dds_create_reader", ack_reader_);
  return absl::OkStatus();
}

uint64_t ExperienceWriter::acked_step(const std::string& vehicle_id) const {
  auto it = acked_.find(vehicle_id);
  return it == acked_.end() ? 0 : it->second;
}

void ExperienceWriter::PollAcks() {
  if (ack_reader_ <= 0) return;
  constexpr int kMax = 64;
  void* samples[kMax];
  dds_sample_info_t infos[kMax];
  bool progress = false;
  while (true) {
    samples[0] = nullptr;
    const dds_return_t n = dds_take(ack_reader_, samples, infos, kMax, kMax);
    if (n <= 0) break;
    for (int i = 0; i < n; ++i) {
      if (!infos[i].valid_data) continue;
      const auto* ack = static_cast<const rpl_ExperienceAck*>(samples[i]);
      const std::string id(ack->vehicle_id, strnlen(ack->vehicle_id, sizeof(ack->vehicle_id)));
      uint64_t& a = acked_[id];
      // A replay service that lost its data directory may ack less: resend from there.
      a = ack->next_step;
      auto it = unacked_.find(id);
      if (it == unacked_.end()) continue;
      auto& q = it->second;
      while (!q.empty() && q.front().first_step + q.front().steps.size() <= a) {
        unacked_steps_ -= static_cast<int64_t>(q.front().steps.size());
        q.pop_front();
        progress = true;
      }
    }
    dds_return_loan(ack_reader_, samples, n);
    if (n < kMax) break;
  }
  if (progress) last_ack_progress_ = absl::Now();
}

void ExperienceWriter::CheckResend() {
  dds_publication_matched_status_t st;
  if (dds_get_publication_matched_status(writer_, &st) < 0) return;
  const bool rematch = st.total_count != matched_total_ && st.current_count > 0;
  if (st.current_count > 0) matched_total_ = st.total_count;
  const absl::Time now = absl::Now();
  if (unacked_steps_ == 0) {
    last_ack_progress_ = now;
    return;
  }
  // Stalled: a reader is matched and has taken everything written (so it is not merely behind,
  // which back-pressure handles), yet some of it is not acknowledged.
  const bool stalled = st.current_count > 0 && now - last_ack_progress_ >= options_.resend_stall &&
                       dds_wait_for_acks(writer_, 0) == DDS_RETCODE_OK;
  if (!rematch && !stalled) return;
  resend_queue_.clear();
  for (const auto& [id, q] : unacked_) {
    if (q.empty()) continue;
    if (rematch) {
      // A new reader (a restarted replay service) may lack any of them.
      for (const ExperienceChunkRecord& c : q) resend_queue_.push_back(c);
    } else {
      // A stall: the oldest unacknowledged chunk is what holds the vehicle's ack back (the
      // replay service holds later ones until it arrives).
      resend_queue_.push_back(q.front());
    }
  }
  last_ack_progress_ = now;
}

absl::Status ExperienceWriter::WriteResends() {
  while (!resend_queue_.empty()) {
    const ExperienceChunkRecord& c = resend_queue_.front();
    if (c.first_step + c.steps.size() > acked_step(c.vehicle_id)) {
      if (absl::Status s = WriteChunk(c); !s.ok()) return s;
      resent_steps_ += static_cast<int64_t>(c.steps.size());
    }
    resend_queue_.pop_front();
  }
  return absl::OkStatus();
}

bool ExperienceWriter::WaitForAckWriter(absl::Duration timeout) {
  if (ack_reader_ <= 0) return false;
  const absl::Time deadline = absl::Now() + timeout;
  dds_subscription_matched_status_t st;
  while (dds_get_subscription_matched_status(ack_reader_, &st) >= 0 && st.current_count == 0) {
    if (absl::Now() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  const absl::Time settle = absl::Now() + absl::Milliseconds(100);
  while (absl::Now() < settle) {
    PollAcks();
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  PollAcks();
  return true;
}

absl::Status ExperienceWriter::Service() {
  if (!resend()) return absl::OkStatus();
  PollAcks();
  CheckResend();
  return WriteResends();
}

absl::Status ExperienceWriter::WaitForDurable(absl::Duration timeout) {
  if (!resend()) return absl::OkStatus();
  const absl::Time deadline = absl::Now() + timeout;
  while (true) {
    if (absl::Status s = Service(); !s.ok() && !absl::IsDeadlineExceeded(s)) return s;
    if (unacked_steps_ == 0 && pending_.empty()) return absl::OkStatus();
    if (absl::Now() >= deadline) {
      return absl::DeadlineExceededError(absl::StrCat(
          unacked_steps_, " experience steps not acknowledged by the replay service within ",
          absl::FormatDuration(timeout)));
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

ExperienceWriter::~ExperienceWriter() {
  if (participant_ > 0) dds_delete(participant_);
}

int ExperienceWriter::matched_readers() const {
  dds_publication_matched_status_t st;
  if (writer_ <= 0 || dds_get_publication_matched_status(writer_, &st) < 0) return 0;
  return static_cast<int>(st.current_count);
}

bool ExperienceWriter::WaitForReader(absl::Duration timeout) {
  const absl::Time deadline = absl::Now() + timeout;
  while (matched_readers() == 0) {
    if (absl::Now() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return true;
}

uint64_t ExperienceWriter::next_step(const std::string& vehicle_id) const {
  auto it = buffers_.find(vehicle_id);
  return it == buffers_.end() ? 0 : it->second.next_step;
}

absl::Status ExperienceWriter::Add(const std::string& vehicle_id, uint64_t episode,
                                   uint64_t policy_version, const ExperienceStepRecord& step) {
  if (vehicle_id.empty() || vehicle_id.size() > kMaxVehicleIdBytes) {
    return absl::InvalidArgumentError(
        absl::StrCat("vehicle id '", vehicle_id, "' has to be 1..", kMaxVehicleIdBytes, " bytes"));
  }
  auto [bit, fresh] = buffers_.try_emplace(vehicle_id);
  Buffer& b = bit->second;
  if (fresh && resend()) {
    // A restarted actor: continue after what the replay service already holds.
    PollAcks();
    b.next_step = acked_step(vehicle_id);
  }
  absl::Status written;
  if (!b.steps.empty() && (b.episode != episode || b.policy_version != policy_version)) {
    written = WriteBuffer(vehicle_id, &b);  // the buffer is pending now, written or not
  }
  if (b.steps.empty()) {
    b.episode = episode;
    b.policy_version = policy_version;
  }
  b.steps.push_back(step);
  ++b.next_step;
  if (!written.ok()) return written;
  if (step.done || static_cast<int>(b.steps.size()) >= options_.chunk_steps) {
    return WriteBuffer(vehicle_id, &b);
  }
  return absl::OkStatus();
}

absl::Status ExperienceWriter::Flush() {
  if (absl::Status s = WritePending(); !s.ok()) return s;
  for (auto& [id, b] : buffers_) {
    if (b.steps.empty()) continue;
    if (absl::Status s = WriteBuffer(id, &b); !s.ok()) return s;
  }
  return absl::OkStatus();
}

absl::Status ExperienceWriter::WriteBuffer(const std::string& vehicle_id, Buffer* b) {
  ExperienceChunkRecord chunk;
  chunk.vehicle_id = vehicle_id;
  chunk.episode = b->episode;
  chunk.policy_version = b->policy_version;
  chunk.first_step = b->next_step - b->steps.size();
  chunk.steps = std::move(b->steps);
  b->steps.clear();
  pending_.push_back(std::move(chunk));
  return WritePending();
}

absl::Status ExperienceWriter::WritePending() {
  if (absl::Status s = Service(); !s.ok()) return s;
  while (!pending_.empty()) {
    ExperienceChunkRecord& next = pending_.front();
    const int64_t n = static_cast<int64_t>(next.steps.size());
    if (resend() && unacked_steps_ > 0 && unacked_steps_ + n > options_.resend_buffer_steps) {
      // Full: wait for acks (back-pressure), resending when the replay service came back.
      const absl::Time deadline = absl::Now() + options_.max_blocking;
      while (unacked_steps_ > 0 && unacked_steps_ + n > options_.resend_buffer_steps) {
        if (absl::Now() >= deadline) {
          return absl::DeadlineExceededError(absl::StrCat(
              "the resend buffer is full (", unacked_steps_, " steps not acknowledged, limit ",
              options_.resend_buffer_steps, "): waiting for the replay service (back-pressure)"));
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
        if (absl::Status s = Service(); !s.ok()) return s;
      }
    }
    absl::Status s = WriteChunk(next);
    if (absl::IsInvalidArgument(s)) pending_.pop_front();  // it can never be written
    if (!s.ok()) return s;
    if (resend()) {
      if (unacked_steps_ == 0) last_ack_progress_ = absl::Now();
      unacked_steps_ += n;
      unacked_[next.vehicle_id].push_back(std::move(next));
    }
    pending_.pop_front();
  }
  return absl::OkStatus();
}

absl::Status ExperienceWriter::WriteChunk(const ExperienceChunkRecord& chunk) {
  if (chunk.vehicle_id.size() > kMaxVehicleIdBytes) {
    return absl::InvalidArgumentError(
        absl::StrCat("vehicle id '", chunk.vehicle_id, "' is over ", kMaxVehicleIdBytes, " bytes"));
  }
  if (chunk.steps.empty() || chunk.steps.size() > static_cast<size_t>(rpl_kMaxChunkSteps)) {
    return absl::InvalidArgumentError(absl::StrCat("a chunk has to hold 1..", rpl_kMaxChunkSteps,
                                                   " steps, not ", chunk.steps.size()));
  }
  if (!matched_once_) {
    if (!WaitForReader(options_.match_timeout)) {
      return absl::DeadlineExceededError(
          absl::StrCat("no reader of topic '", options_.topic, "' matched within ",
                       absl::FormatDuration(options_.match_timeout)));
    }
    matched_once_ = true;
  }
  rpl_ExperienceChunk sample;
  std::memset(&sample, 0, sizeof(sample));
  std::memcpy(sample.vehicle_id, chunk.vehicle_id.data(), chunk.vehicle_id.size());
  sample.episode = chunk.episode;
  sample.first_step = chunk.first_step;
  sample.policy_version = chunk.policy_version;
  std::vector<rpl_ExperienceStep> steps(chunk.steps.size());
  for (size_t i = 0; i < steps.size(); ++i) {
    const ExperienceStepRecord& r = chunk.steps[i];
    if (r.observation.size() > static_cast<size_t>(rpl_kMaxObservationSize)) {
      return absl::InvalidArgumentError(absl::StrCat("step ", i, ": observation of ",
                                                     r.observation.size(), " floats is over ",
                                                     rpl_kMaxObservationSize));
    }
    rpl_ExperienceStep& s = steps[i];
    std::memset(&s, 0, sizeof(s));
    s.observation._maximum = s.observation._length = static_cast<uint32_t>(r.observation.size());
    s.observation._buffer = const_cast<float*>(r.observation.data());
    s.observation._release = false;
    s.source_torque_nm = r.source_torque_nm;
    s.source_gear_change = r.source_gear_change;
    s.applied_torque_nm = r.applied_torque_nm;
    s.applied_gear_change = r.applied_gear_change;
    s.action_torque = r.action_torque;
    s.action_gear = r.action_gear;
    s.log_prob = r.log_prob;
    s.reward = r.reward;
    for (int k = 0; k < rpl_kNumRewardTerms; ++k) s.reward_terms[k] = r.reward_terms[k];
    s.plant_steps = static_cast<uint16_t>(r.plant_steps);
    s.done = r.done;
  }
  sample.steps._maximum = sample.steps._length = static_cast<uint32_t>(steps.size());
  sample.steps._buffer = steps.data();
  sample.steps._release = false;
  if (dds_return_t rc = dds_write(writer_, &sample); rc == DDS_RETCODE_TIMEOUT) {
    return absl::DeadlineExceededError(
        absl::StrCat("dds_write blocked for ", absl::FormatDuration(options_.max_blocking),
                     ": the replay service is behind (back-pressure)"));
  } else if (rc < 0) {
    return DdsError("dds_write", rc);
  }
  ++chunks_written_;
  steps_written_ += static_cast<int64_t>(steps.size());
  return absl::OkStatus();
}

absl::Status ExperienceWriter::WaitForAcks(absl::Duration timeout) {
  dds_return_t rc = dds_wait_for_acks(writer_, ToDds(timeout));
  if (rc == DDS_RETCODE_TIMEOUT) return absl::DeadlineExceededError("readers did not acknowledge");
  if (rc < 0) return DdsError("dds_wait_for_acks", rc);
  return absl::OkStatus();
}

}  // namespace rpl::actor
