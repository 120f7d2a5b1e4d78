// The vehicle side of the experience stream: buffers each vehicle's steps and publishes them as
// ExperienceChunk samples (proto/dds/experience.idl) on topic "rpl_experience", RELIABLE and
// KEEP_ALL, numbering every vehicle's steps 0, 1, 2, ... over its whole life.
//
// A chunk holds up to `chunk_steps` consecutive steps of one vehicle, all from one episode and
// one policy version: Add() writes the vehicle's buffer when it is full, when a step has `done`
// set (the episode's final state), and before a step of another episode or policy version.
// The writer does not validate the steps (the replay service does, and tests rely on being able
// to send bad data).
//
// The writer's durability is VOLATILE: a reader that is not matched when a chunk is written
// never sees it. The first write therefore waits up to `match_timeout` for a matched reader.
//
// Not thread-safe: one thread uses a writer (an actor process steps its vehicles in one
// thread). Distinct writers may be used from distinct threads.
#ifndef RPL_ACTOR_EXPERIENCE_WRITER_H_
#define RPL_ACTOR_EXPERIENCE_WRITER_H_

#include <array>
#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"

namespace rpl::actor {

// One step, field for field as ExperienceStep in proto/dds/experience.idl (see there for the
// meaning of each field).
struct ExperienceStepRecord {
  std::vector<float> observation;  // 4 (RL) or 6 (RPL) floats, as BuildObservation writes them
  float source_torque_nm = 0.0f;
  int source_gear_change = 0;
  float applied_torque_nm = 0.0f;
  int applied_gear_change = 0;
  float action_torque = 0.0f;  // normalised
  int action_gear = 1;         // 0..2
  float log_prob = 0.0f;
  float reward = 0.0f;
  std::array<float, 5> reward_terms{};  // each in [0, 1], fleet_sim's RewardTerm order
  bool done = false;                    // the episode's final state
};

// One chunk as written, field for field as ExperienceChunk.
struct ExperienceChunkRecord {
  std::string vehicle_id;
  uint64_t episode = 0;
  uint64_t first_step = 0;
  uint64_t policy_version = 0;
  std::vector<ExperienceStepRecord> steps;
};

struct ExperienceWriterOptions {
  // DDS domain of the fleet, 0..230. Default 0.
  int domain_id = 0;
  // Topic of the chunks. Default "rpl_experience".
  std::string topic = "rpl_experience";
  // Steps per chunk (K), 1..4096. At 0.2 s a step, 25 steps are 5 s of driving. Default 25.
  int chunk_steps = 25;
  // How long the first write waits for a matched reader; <= 0: not at all. Default 10 s.
  absl::Duration match_timeout = absl::Seconds(10);
  // How long a write may block when the readers are behind (reliable flow control). Default 10 s.
  absl::Duration max_blocking = absl::Seconds(10);

  // InvalidArgument naming the first bad field and its value.
  absl::Status Validate() const;
};

class ExperienceWriter {
 public:
  // Creates a participant on options.domain_id, the topic and the writer. Errors:
  // InvalidArgument (bad options), Unavailable naming the DDS call that failed.
  static absl::StatusOr<std::unique_ptr<ExperienceWriter>> Create(
      const ExperienceWriterOptions& options);

  ExperienceWriter(const ExperienceWriter&) = delete;
  ExperienceWriter& operator=(const ExperienceWriter&) = delete;
  // Deletes the participant and everything under it; buffered steps not yet written, and
  // written chunks not yet acknowledged, may be lost (call Flush() and WaitForAcks() first).
  ~ExperienceWriter();

  // Buffers one step of `vehicle_id` (1..64 bytes) and writes a chunk when one is complete (see
  // above). The step gets the vehicle's next step number and is kept whatever happens: a
  // complete chunk that cannot be written now stays pending, in order, for WritePending(),
  // Flush() or the next Add(). Errors: InvalidArgument (bad vehicle id; the step is not taken),
  // DeadlineExceeded (no reader matched within match_timeout, or a write blocked for
  // max_blocking because the readers are behind: back-pressure), Unavailable (the write
  // failed).
  absl::Status Add(const std::string& vehicle_id, uint64_t episode, uint64_t policy_version,
                   const ExperienceStepRecord& step);
  // Writes the pending chunks, oldest first. Errors as Add(); what is not written stays pending.
  absl::Status WritePending();
  // True while complete chunks wait to be written.
  bool has_pending() const { return !pending_.empty(); }
  // Writes the pending chunks, then every vehicle's buffered steps as (short) chunks. Errors as
  // Add().
  absl::Status Flush();
  // Writes `chunk` exactly as given (its numbering included), bypassing the buffers; waits for
  // the first match as Add(). Errors: InvalidArgument (a vehicle id over 64 bytes, no steps or
  // more than 4096, an observation over 16 floats), and as Add().
  absl::Status WriteChunk(const ExperienceChunkRecord& chunk);
  // Waits until every matched reader has acknowledged everything written. DeadlineExceeded at
  // the timeout.
  absl::Status WaitForAcks(absl::Duration timeout);

  // Waits up to `timeout` for at least one matched reader; true if there is one.
  bool WaitForReader(absl::Duration timeout);
  int matched_readers() const;

  // The number the vehicle's next added step will get (0 for a vehicle not seen yet).
  uint64_t next_step(const std::string& vehicle_id) const;
  int64_t chunks_written() const { return chunks_written_; }
  int64_t steps_written() const { return steps_written_; }

 private:
  struct Buffer {
    uint64_t episode = 0;
    uint64_t policy_version = 0;
    uint64_t next_step = 0;  // number of the next step added
    std::vector<ExperienceStepRecord> steps;
  };

  explicit ExperienceWriter(const ExperienceWriterOptions& options) : options_(options) {}
  absl::Status Init();
  absl::Status WriteBuffer(const std::string& vehicle_id, Buffer* buffer);

  const ExperienceWriterOptions options_;
  int32_t participant_ = 0, topic_ = 0, writer_ = 0;
  bool matched_once_ = false;
  std::map<std::string, Buffer> buffers_;
  std::deque<ExperienceChunkRecord> pending_;  // complete chunks not written yet, in order
  int64_t chunks_written_ = 0, steps_written_ = 0;
};

}  // namespace rpl::actor

#endif  // RPL_ACTOR_EXPERIENCE_WRITER_H_
