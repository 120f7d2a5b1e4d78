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
// Resend (resend_buffer_steps > 0): the replay service acknowledges, per vehicle, the steps it
// holds durably (ExperienceAck on topic AckTopicName(topic), TRANSIENT_LOCAL, so a late or
// reconnecting writer gets the latest at once). The writer keeps every written chunk until it
// is acknowledged, and writes the unacknowledged ones again, oldest first and before any new
// chunk, when a reader is matched anew (the publication-matched count went up: a restarted
// replay service, a healed network); when acks stalled for resend_stall although the reader
// took everything, each vehicle's oldest unacknowledged chunk is written again. When the kept
// chunks would exceed resend_buffer_steps the writer waits (back-pressure, as for a slow
// reader: Add / WritePending return DeadlineExceeded after max_blocking and the chunk stays
// pending); nothing is dropped. A vehicle first seen after an ack for it arrived (a restarted
// actor) continues numbering at the acknowledged step, so its new steps are not taken for
// duplicates.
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
  // ObservationSize(agent, sim.observation) floats, as BuildObservation writes them: 4 (RL) or
  // 6 (RPL) on the paper state, 7 or 9 on the eco_assist state.
  std::vector<float> observation;
  float source_torque_nm = 0.0f;
  int source_gear_change = 0;
  float applied_torque_nm = 0.0f;
  int applied_gear_change = 0;
  float action_torque = 0.0f;  // normalised
  int action_gear = 1;         // 0..2
  float log_prob = 0.0f;
  float reward = 0.0f;
  std::array<float, 5> reward_terms{};  // each in [0, 1], fleet_sim's RewardTerm order
  int plant_steps = 1;                  // the decision interval this transition spans, 1..50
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
  // Steps of written chunks kept until acknowledged, for resending; 0: none (no acks are
  // awaited, nothing is resent). >= 0 and, when > 0, >= chunk_steps. Default 0.
  int64_t resend_buffer_steps = 0;
  // With a resend buffer: unacknowledged chunks are resent when no ack arrived for this long
  // while a reader is matched, > 0. Default 3 s (the replay service holds an out-of-order chunk
  // for 10 s waiting for the steps before it).
  absl::Duration resend_stall = absl::Seconds(3);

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

  // With a resend buffer: polls the acks, resends as needed and waits until every written step
  // is acknowledged. DeadlineExceeded naming the unacknowledged steps at the timeout;
  // Unavailable when a resend fails.
  absl::Status WaitForDurable(absl::Duration timeout);
  // Reads the acks that arrived and resends if a reader matched anew or acks stalled (also done
  // by every Add and WritePending). Errors as WritePending.
  absl::Status Service();

  // With a resend buffer: waits up to `timeout` for the replay service's ack writer to match
  // and then briefly (100 ms) for its stored acks, so that the vehicles of a restarted actor
  // continue numbering after what the service holds. True if an ack writer matched.
  bool WaitForAckWriter(absl::Duration timeout);

  // Waits up to `timeout` for at least one matched reader; true if there is one.
  bool WaitForReader(absl::Duration timeout);
  int matched_readers() const;

  // The number the vehicle's next added step will get (0 for a vehicle not seen yet).
  uint64_t next_step(const std::string& vehicle_id) const;
  int64_t chunks_written() const { return chunks_written_; }
  int64_t steps_written() const { return steps_written_; }
  // Steps written again from the resend buffer (counted per write).
  int64_t resent_steps() const { return resent_steps_; }
  // Steps given up (never: a full buffer makes the writer wait). 0.
  int64_t dropped_steps() const { return 0; }
  // Steps written and not acknowledged yet (the resend buffer's fill).
  int64_t unacked_steps() const { return unacked_steps_; }
  // The replay service's last ack for the vehicle (its next expected step; 0: none yet).
  uint64_t acked_step(const std::string& vehicle_id) const;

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
  void PollAcks();
  void CheckResend();
  absl::Status WriteResends();
  bool resend() const { return options_.resend_buffer_steps > 0; }

  const ExperienceWriterOptions options_;
  int32_t participant_ = 0, topic_ = 0, writer_ = 0;
  bool matched_once_ = false;
  std::map<std::string, Buffer> buffers_;
  std::deque<ExperienceChunkRecord> pending_;  // complete chunks not written yet, in order
  int64_t chunks_written_ = 0, steps_written_ = 0;

  int32_t ack_topic_ = 0, ack_reader_ = 0;
  std::map<std::string, uint64_t> acked_;  // per vehicle: the replay's next expected step
  std::map<std::string, std::deque<ExperienceChunkRecord>> unacked_;  // written, oldest first
  std::deque<ExperienceChunkRecord> resend_queue_;  // to write again before any new chunk
  int64_t unacked_steps_ = 0, resent_steps_ = 0;
  uint32_t matched_total_ = 0;  // publication-matched total_count last seen
  absl::Time last_ack_progress_ = absl::InfinitePast();
};

}  // namespace rpl::actor

#endif  // RPL_ACTOR_EXPERIENCE_WRITER_H_
