// The replay service's DDS reader: takes ExperienceChunk samples (proto/dds/experience.idl) from
// topic "rpl_experience", validates each one, keeps per-vehicle step accounting, turns the steps
// into rows of the replay layout (replay/step_layout.h, the same rows as the in-process
// training loop) and inserts overlapping sequences into a replay::Table, one SequenceAdder per
// vehicle.
//
// Per vehicle the ingest expects the next step number (first_step of the next chunk):
//   - a chunk that starts there is accepted whole;
//   - one that starts later is accepted and the steps in between are counted missing (a gap;
//     the vehicle's partial sequence is dropped, since sequences hold consecutive steps only);
//   - one that starts earlier repeats steps already taken: those are counted as duplicates and
//     dropped, the rest (if any) accepted.
// The first chunk seen from a vehicle sets its expectation (earlier steps are not counted
// missing: the ingest may start after the fleet). A new episode number, or a step with `done`,
// ends the vehicle's partial sequence. A chunk that fails validation is rejected whole and
// counted by reason; it changes no vehicle's state (so its steps show up as a gap later).
//
// Thread-safe: counters() and WaitForChunks() may be called from any thread while the reader
// thread runs. Stop() (or the destructor) stops the thread and deletes every DDS entity.
#ifndef RPL_REPLAY_DDS_INGEST_H_
#define RPL_REPLAY_DDS_INGEST_H_

#include <array>
#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "replay/sequence_adder.h"
#include "replay/step_layout.h"
#include "replay/table.h"

struct rpl_ExperienceChunk;  // generated from proto/dds/experience.idl

namespace rpl::replay {

// Why a chunk was rejected.
enum class RejectReason : int {
  kVehicleId,        // empty vehicle id
  kChunkSize,        // no steps (or more than rpl_kMaxChunkSteps)
  kStepNumber,       // first_step + steps overflows 64 bits
  kObservationSize,  // an observation of another length than IngestOptions::obs_size
  kNonFinite,        // a NaN or infinite float (observation, torques, action, log-prob, reward)
  kGearIndex,        // action_gear outside 0..2
  kGearChange,       // source or applied gear change outside -1..+1
  kRewardTerm,       // a reward term outside [0, 1]
  kNumReasons
};
inline constexpr int kNumRejectReasons = static_cast<int>(RejectReason::kNumReasons);
// "vehicle_id", "chunk_size", "step_number", "observation_size", "non_finite", "gear_index",
// "gear_change", "reward_term": label values for metrics.
const char* RejectReasonName(RejectReason reason);

// The first problem of `chunk` for a service whose observations have `obs_size` floats, or
// nullopt if the chunk is valid.
std::optional<RejectReason> ValidateChunk(const rpl_ExperienceChunk& chunk, int obs_size);

struct IngestOptions {
  // DDS domain of the fleet, 0..230. Default 0.
  int domain_id = 0;
  // Topic of the chunks. Default "rpl_experience".
  std::string topic = "rpl_experience";
  // Floats per observation: 4 (RL agent) or 6 (RPL agent). Default 6.
  int obs_size = 6;
  // Steps per stored sequence, >= 2; must match the table's spec.length (and the table's
  // spec.width must be obs_size + 5). Default 16.
  int sequence_length = 16;
  // Discount stored in every row (the learner's gamma), in (0, 1]. Default 0.99.
  double discount = 0.99;
  // Most samples taken from the reader at once, >= 1. Default 64.
  int max_samples_per_take = 64;
  // Most chunks the DDS reader holds that the ingest has not taken yet, >= 1. When the ingest
  // falls behind (a table insert waits for the rate limiter), the reader refuses further
  // chunks, reliable delivery makes the writers resend them, and their writes block: the
  // back-pressure that slows the vehicles to the learner's pace. Default 1024.
  int max_pending_chunks = 1024;

  // InvalidArgument naming the first bad field and its value.
  absl::Status Validate() const;
};

// Counts since Create(), read together.
struct IngestCounters {
  int64_t chunks_received = 0;  // valid-data samples taken from the reader
  int64_t chunks_accepted = 0;  // chunks that contributed at least one step
  int64_t chunks_rejected = 0;  // chunks that failed validation (sum of rejected_by_reason)
  std::array<int64_t, kNumRejectReasons> rejected_by_reason{};  // by RejectReason
  int64_t steps_accepted = 0;                                   // steps turned into rows
  int64_t sequences_inserted = 0;
  int64_t insert_failures = 0;   // sequences the table refused (closed, or Stop() while blocked)
  int64_t gaps = 0;              // chunks that started after the expected step
  int64_t missing_steps = 0;     // steps skipped by those gaps (saturates at INT64_MAX)
  int64_t duplicate_chunks = 0;  // chunks whose steps had all been taken already
  int64_t duplicate_steps = 0;   // steps dropped as already taken (whole or partial
                                 // overlaps; saturates at INT64_MAX)
  int64_t vehicles = 0;          // distinct vehicle ids seen in valid chunks

  int64_t rejected(RejectReason r) const { return rejected_by_reason[static_cast<int>(r)]; }
};

// One vehicle's accounting since Create(): what the integration test compares with the steps
// the vehicle says it published.
struct VehicleCounters {
  int64_t steps_accepted = 0;   // steps turned into rows
  int64_t missing_steps = 0;    // steps skipped by gaps (saturates at INT64_MAX)
  int64_t duplicate_steps = 0;  // steps dropped as already taken (saturates at INT64_MAX)
  uint64_t next_step = 0;       // the step number expected next
};

class ExperienceIngest {
 public:
  // Creates a participant on options.domain_id, the topic and a RELIABLE, KEEP_ALL reader, and
  // starts the reader thread, which inserts into `table` (not owned; it must outlive this
  // object). Errors: InvalidArgument (bad options, or a table whose spec is not
  // {sequence_length, obs_size + 5}); Unavailable naming the DDS call that failed.
  static absl::StatusOr<std::unique_ptr<ExperienceIngest>> Create(const IngestOptions& options,
                                                                  Table* table);

  ExperienceIngest(const ExperienceIngest&) = delete;
  ExperienceIngest& operator=(const ExperienceIngest&) = delete;
  ~ExperienceIngest();  // Stop()

  // Wakes and joins the reader thread (a blocked table insert gives up within 100 ms and is
  // counted as an insert failure), then deletes the participant and everything under it.
  // Samples not yet taken are lost. Idempotent.
  void Stop();

  IngestCounters counters() const;
  // Per vehicle id (valid chunks only), read together.
  std::map<std::string, VehicleCounters> vehicle_counters() const;
  // Waits until `n` chunks have been received (valid or not); false at the timeout.
  bool WaitForChunks(int64_t n, absl::Duration timeout) const;
  // Readers currently matched with writers of the topic (0 or more).
  int matched_writers() const;

 private:
  // fuzz/dds_chunk_fuzz.cc: runs ProcessChunk on an ingest without DDS entities.
  friend class ExperienceIngestFuzzPeer;
  struct VehicleState {
    explicit VehicleState(int length, int width) : adder(length, width) {}
    uint64_t next_step = 0;
    uint64_t episode = 0;
    SequenceAdder adder;
  };

  ExperienceIngest(const IngestOptions& options, Table* table);
  absl::Status Init();
  void Run();
  // Takes everything the reader holds.
  void TakeAll();
  void ProcessChunk(const rpl_ExperienceChunk& chunk);
  void InsertSequence(Sequence sequence);

  const IngestOptions options_;
  const StepLayout layout_;
  Table* const table_;
  int32_t participant_ = 0, topic_ = 0, reader_ = 0, read_condition_ = 0, guard_ = 0, waitset_ = 0;
  std::thread thread_;
  std::atomic<bool> stopping_{false};
  bool stopped_ = false;  // Stop() has run; touched only by Stop() and the destructor

  // Touched by the reader thread only.
  std::map<std::string, VehicleState> vehicles_;
  std::vector<float> row_;

  mutable std::mutex mu_;
  mutable std::condition_variable received_;
  IngestCounters counters_ ABSL_GUARDED_BY(mu_);
  std::map<std::string, VehicleCounters> vehicle_counters_ ABSL_GUARDED_BY(mu_);
};

}  // namespace rpl::replay

#endif  // RPL_REPLAY_DDS_INGEST_H_
