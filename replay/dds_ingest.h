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
// Out of order: a chunk of a known vehicle that starts after the expected step is first held
// (up to max_held_chunks per vehicle, for up to hold_timeout) in case the steps in between
// arrive (an actor resends its unacknowledged chunks after a reconnect, and a new chunk may
// overtake them); only then is the gap accepted.
//
// Durability (options.log.dir set): every accepted step is appended to a write-ahead log
// (replay/experience_log.h) before it goes into the table; Snapshot() writes the table and the
// per-vehicle state (next step, episode, partial sequence, counters) and removes the segments
// it covers. Create() recovers: it expects the table loaded from the newest snapshot
// (LoadSnapshotTable), restores the per-vehicle state and replays the log after it, so
// duplicates arriving after a restart are dropped and counted, not inserted twice.
//
// Acknowledgements: per vehicle, the ingest publishes ExperienceAck {vehicle_id, next_step}
// (topic AckTopicName(topic)) once every step below next_step is durable: fsync'ed per
// log.fsync, or, without a log, inserted in memory.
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
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "replay/experience_log.h"
#include "replay/ingest_core.h"
#include "replay/sequence_adder.h"
#include "replay/step_layout.h"
#include "replay/table.h"

struct rpl_ExperienceChunk;  // generated from proto/dds/experience.idl

namespace rpl::replay {

// The first problem of `chunk` for a service whose observations have `obs_size` floats, or
// nullopt if the chunk is valid.
std::optional<RejectReason> ValidateChunk(const rpl_ExperienceChunk& chunk, int obs_size);

struct IngestOptions {
  // DDS domain of the fleet, 0..230. Default 0.
  int domain_id = 0;
  // Topic of the chunks. Default "rpl_experience".
  std::string topic = "rpl_experience";
  // Floats per observation (policy/controller.h ObservationSize): 4 / 6 for the RL / RPL agent
  // on the paper state, 7 / 9 on the eco_assist state. Default 6 (rpl-replay sets it from its
  // agent and observation keys).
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
  // The write-ahead log and snapshots; log.dir empty (the default): none, accepted experience
  // lives in memory only (and acks are sent once it is inserted).
  ExperienceLogOptions log;
  // Most out-of-order chunks held per vehicle, >= 0 (0: a gap is accepted at once). Default 256.
  int max_held_chunks = 256;
  // How long a held chunk waits for the steps before it, > 0; longer than the actors'
  // resend_stall. Default 10 s.
  absl::Duration hold_timeout = absl::Seconds(10);

  // InvalidArgument naming the first bad field and its value.
  absl::Status Validate() const;
  // The fields the ingest core reads.
  IngestCoreOptions core() const;
};

class ExperienceIngest {
 public:
  // Creates a participant on options.domain_id, the topic and a RELIABLE, KEEP_ALL reader and
  // the ack writer, recovers from options.log.dir when set (`table` must then be the one
  // LoadSnapshotTable returned, or a fresh one when it returned nullptr), publishes the acks
  // and starts the reader thread, which inserts into `table` (not owned; it must outlive this
  // object). Errors: InvalidArgument (bad options, or a table whose spec is not
  // {sequence_length, obs_size + 5}); Unavailable naming the DDS call that failed; from
  // recovery DataLoss naming the log file and offset of a corrupt record, FailedPrecondition
  // when the table does not match the snapshot's state, Internal for I/O errors.
  static absl::StatusOr<std::unique_ptr<ExperienceIngest>> Create(const IngestOptions& options,
                                                                  Table* table);

  ExperienceIngest(const ExperienceIngest&) = delete;
  ExperienceIngest& operator=(const ExperienceIngest&) = delete;
  ~ExperienceIngest();  // Stop()

  // Wakes and joins the reader thread (a blocked table insert gives up within 100 ms and is
  // counted as an insert failure), then deletes the participant and everything under it.
  // Samples not yet taken are lost (never acknowledged, so the actors resend them). With a
  // log, a blocked insert is completed past the rate limiter instead (its steps are logged)
  // and the log is fsync'ed. Idempotent.
  void Stop();

  // Writes a snapshot (see above) and removes the log segments and older snapshots it covers.
  // While the reader thread runs, it does so between chunks and this call waits; after Stop()
  // it runs here. Errors: FailedPrecondition without a log; Internal naming a file.
  absl::Status Snapshot();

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

  ExperienceIngest(const IngestOptions& options, Table* table);
  absl::Status Init();
  void Run();
  // Takes everything the reader holds.
  void TakeAll();
  // Validates a sample and hands it to the core.
  void ProcessChunk(const rpl_ExperienceChunk& chunk);
  void PublishAck(const std::string& id, uint64_t next_step);

  const IngestOptions options_;
  int32_t participant_ = 0, topic_ = 0, reader_ = 0, read_condition_ = 0, guard_ = 0, waitset_ = 0;
  int32_t ack_topic_ = 0, ack_writer_ = 0;
  std::unique_ptr<IngestCore> core_;  // touched by the reader thread while it runs
  std::thread thread_;
  std::atomic<bool> stopping_{false};
  bool stopped_ = false;  // Stop() has run; touched only by Stop() and the destructor

  // Snapshot requests to the reader thread.
  std::mutex snap_mu_;
  std::condition_variable snap_done_;
  int64_t snap_requested_ ABSL_GUARDED_BY(snap_mu_) = 0;
  int64_t snap_completed_ ABSL_GUARDED_BY(snap_mu_) = 0;
  absl::Status snap_status_ ABSL_GUARDED_BY(snap_mu_);
  int64_t snap_completed_unlocked_ = 0;  // the reader thread's copy of snap_completed_
};

}  // namespace rpl::replay

#endif  // RPL_REPLAY_DDS_INGEST_H_
