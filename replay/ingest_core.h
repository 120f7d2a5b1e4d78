// The replay service's ingest core, without DDS: per-vehicle step accounting, out-of-order
// holds, the write-ahead log, snapshots, recovery and acknowledgements, over chunks of steps
// (LoggedChunk) that the transport has validated. ExperienceIngest (replay/dds_ingest.h) reads
// the chunks from DDS and publishes the acks; the rules below are its documented behaviour
// (see that header's comment for the whole contract).
//
// Per vehicle the core expects the next step number; a chunk that starts there is accepted, one
// that starts earlier loses its repeated steps (duplicates), one that starts later is held for
// the steps in between (up to max_held_chunks, for up to hold_timeout) and then accepted with a
// gap. Accepted steps become rows of the replay layout (replay/step_layout.h) and overlapping
// sequences go into the table, one SequenceAdder per vehicle. With a log, every accepted chunk
// is appended before it reaches the table and an ack is due once it is fsync'ed; without one,
// once it is inserted.
//
// Threads: one thread (the transport's reader) calls everything but counters(),
// vehicle_counters(), WaitForChunks() and set_stopping(), which any thread may call.
#ifndef RPL_REPLAY_INGEST_CORE_H_
#define RPL_REPLAY_INGEST_CORE_H_

#include <array>
#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "replay/experience_log.h"
#include "replay/sequence_adder.h"
#include "replay/step_layout.h"
#include "replay/table.h"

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
  kPlantSteps,       // plant_steps outside 1..50, or not 1 on a done step
  kNumReasons
};
inline constexpr int kNumRejectReasons = static_cast<int>(RejectReason::kNumReasons);
// "vehicle_id", "chunk_size", "step_number", "observation_size", "non_finite", "gear_index",
// "gear_change", "reward_term", "plant_steps": label values for metrics.
const char* RejectReasonName(RejectReason reason);

struct IngestCoreOptions {
  int obs_size = 6;          // floats per observation
  int sequence_length = 16;  // steps per stored sequence (the table's spec.length)
  double discount = 0.99;    // stored in every row, raised to a step's plant_steps
  ExperienceLogOptions log;  // log.dir empty: no log, no snapshots, no recovery
  int max_held_chunks = 256;
  absl::Duration hold_timeout = absl::Seconds(10);
};

// Counts since the core was made, read together.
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
  int64_t held_chunks = 0;       // out-of-order chunks held now
  int64_t acks_published = 0;    // ExperienceAck samples written
  // Durability (zero without a log).
  int64_t log_bytes = 0;          // bytes in the log's segment files now
  int64_t log_records = 0;        // records appended since Create()
  int64_t log_errors = 0;         // appends or fsyncs that failed (those steps are not acked)
  int64_t snapshots = 0;          // snapshots written since Create()
  int64_t recovered_chunks = 0;   // log records replayed at Create()
  int64_t recovered_steps = 0;    // steps (transitions) in them
  int64_t torn_tail_bytes = 0;    // cut from the log's end at Create() (a torn last write)
  double recovery_seconds = 0.0;  // time Create() took to load the state and replay the log

  int64_t rejected(RejectReason r) const { return rejected_by_reason[static_cast<int>(r)]; }
};

// One vehicle's accounting since Create() (with a log: since the data directory was new,
// restored by recovery): what the integration test compares with the steps
// the vehicle says it published.
struct VehicleCounters {
  int64_t steps_accepted = 0;   // steps turned into rows
  int64_t missing_steps = 0;    // steps skipped by gaps (saturates at INT64_MAX)
  int64_t duplicate_steps = 0;  // steps dropped as already taken (saturates at INT64_MAX)
  uint64_t next_step = 0;       // the step number expected next
};

// The table of the newest complete snapshot in `log_dir` (Table::Load with `options`), or
// nullptr when there is none (start from an empty table or a checkpoint). Errors as
// Table::Load, and Internal naming the directory.
absl::StatusOr<std::unique_ptr<Table>> LoadSnapshotTable(const std::string& log_dir,
                                                         const TableOptions& options);

class IngestCore {
 public:
  // Publishes one vehicle's acknowledgement: every step below next_step is durable.
  using AckFn = std::function<void(const std::string& vehicle_id, uint64_t next_step)>;

  // `table` (not owned) must outlive the core and have the spec {sequence_length,
  // obs_size + 5}; the caller checks. Call Recover() before the first chunk.
  IngestCore(const IngestCoreOptions& options, Table* table, AckFn ack);
  IngestCore(const IngestCore&) = delete;
  IngestCore& operator=(const IngestCore&) = delete;

  // With options.log.dir: opens the log, restores the per-vehicle state of the newest snapshot
  // (the table must be the one LoadSnapshotTable returned, or a fresh one when it returned
  // nullptr) and replays the log after it. Errors: DataLoss naming the file and offset of a
  // corrupt record, FailedPrecondition when the table does not match the snapshot's state or a
  // record has another observation size, Internal for I/O errors. Without a log: nothing.
  absl::Status Recover();

  // A chunk that failed the transport's validation: counted, no vehicle's state changes.
  void Reject(RejectReason reason);
  // A valid chunk (obs_size floats per observation, steps > 0, first_step + steps in range).
  void Offer(LoggedChunk chunk);
  // Accepts held chunks whose hold_timeout has passed.
  void ExpireHolds();
  // Fsyncs when due and acks the vehicles whose durable step moved.
  void MaybeAck();
  // Writes a snapshot and removes the log segments and older snapshots it covers.
  // FailedPrecondition without a log; Internal naming a file.
  absl::Status Snapshot();
  // Fsyncs the log (if any); an error is printed, not returned (the stop goes on).
  void Sync();
  // From now on a table insert blocked by the rate limiter stops waiting (with a log it is
  // completed past the limiter, since its steps are logged).
  void set_stopping() { stopping_.store(true); }

  IngestCounters counters() const;
  std::map<std::string, VehicleCounters> vehicle_counters() const;
  // Waits until `n` chunks have been received (valid or not); false at the timeout.
  bool WaitForChunks(int64_t n, absl::Duration timeout) const;

 private:
  struct Held {
    LoggedChunk chunk;
    absl::Time since;
  };
  struct VehicleState {
    explicit VehicleState(int length, int width) : adder(length, width) {}
    uint64_t next_step = 0;
    uint64_t episode = 0;
    SequenceAdder adder;
    std::map<uint64_t, Held> held;  // by first_step
    uint64_t acked = 0;             // next_step of the last ack published
    bool ack_sent = false;
  };

  // The vehicle's state, created (expecting `first_step`) when new.
  VehicleState& Vehicle(const std::string& id, uint64_t first_step, uint64_t episode,
                        IngestCounters* delta);
  // Drops what was taken already, holds the chunk when it starts later, else logs and applies
  // it and then what it unblocks.
  void OfferChunk(LoggedChunk chunk, IngestCounters* delta, VehicleCounters* vdelta);
  // Logs (unless recovering) and applies the chunk, which starts at or after v.next_step.
  void Accept(VehicleState& v, const LoggedChunk& chunk, bool recovering, IngestCounters* delta,
              VehicleCounters* vdelta);
  // Accepts the vehicle's held chunks that are due: those no longer after a gap, and (past
  // hold_timeout / max_held_chunks) the oldest despite its gap.
  void DrainHeld(VehicleState& v, IngestCounters* delta, VehicleCounters* vdelta, absl::Time now);
  // Inserts into the table: past the rate limiter when recovering (or stopping with a log).
  void InsertSequences(std::vector<Sequence>& ready, bool recovering, IngestCounters* delta);
  void AddCounters(const std::string& id, const IngestCounters& d, const VehicleCounters& vd);

  const IngestCoreOptions options_;
  const StepLayout layout_;
  Table* const table_;
  const AckFn ack_;
  std::unique_ptr<ExperienceLog> log_;  // null without options.log.dir
  bool log_broken_ = false;             // an append or fsync failed: no more acks
  std::atomic<bool> stopping_{false};
  std::map<std::string, VehicleState> vehicles_;
  std::vector<float> row_;

  mutable std::mutex mu_;
  mutable std::condition_variable received_;
  IngestCounters counters_ ABSL_GUARDED_BY(mu_);
  std::map<std::string, VehicleCounters> vehicle_counters_ ABSL_GUARDED_BY(mu_);
};

}  // namespace rpl::replay

#endif  // RPL_REPLAY_INGEST_CORE_H_
