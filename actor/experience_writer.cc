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
  return absl::OkStatus();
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
  Buffer& b = buffers_[vehicle_id];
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
  while (!pending_.empty()) {
    absl::Status s = WriteChunk(pending_.front());
    if (absl::IsInvalidArgument(s)) pending_.pop_front();  // it can never be written
    if (!s.ok()) return s;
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
