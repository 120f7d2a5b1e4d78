// The replay service's write-ahead log of accepted experience, and its snapshots.
//
// A data directory holds:
//   - segment files "experience-NNNNNNNNNNNNNNNNNNNN.log" (20-digit number, increasing): a
//     sequence of records, each framed as
//       u32 payload length (little-endian) | u32 CRC-32C of (length bytes + payload) | payload
//     where the payload is one accepted chunk (EncodeLoggedChunk). A segment is only appended
//     to; a new one starts at Rotate() and when it reaches segment_bytes.
//   - snapshots "snapshot-N.table" (replay::Table's checkpoint format) and "snapshot-N.ingest"
//     (the ingest's per-vehicle state, written by ExperienceIngest): a snapshot N covers every
//     segment numbered below N, so recovery loads the newest complete snapshot (both files) and
//     replays segments N, N+1, ...
//
// Recovery (Replay()) reads the segments in order. A record cut short at the end of the last
// segment (a torn write: the process died mid-append) is truncated away, logged and counted;
// any other unreadable record (a bad length or checksum with more data after it, or in an
// earlier segment) is an error naming the file and the offset, and nothing is deleted.
//
// Not thread-safe: one thread (the ingest's) uses a log.
#ifndef RPL_REPLAY_EXPERIENCE_LOG_H_
#define RPL_REPLAY_EXPERIENCE_LOG_H_

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"

namespace rpl::replay {

// The longest decision interval a transition may span (policy::ControllerConfig's bound).
inline constexpr int kMaxPlantSteps = 50;

// CRC-32C (Castagnoli) of `data`, continuing from `crc` (0 to start).
uint32_t Crc32c(const void* data, size_t n, uint32_t crc = 0);

// The steps of one accepted chunk that the ingest needs to rebuild its rows: what
// EncodeStep / EncodeFinalStep read.
struct LoggedChunk {
  std::string vehicle_id;
  uint64_t episode = 0;
  uint64_t first_step = 0;
  int obs_size = 0;
  std::vector<float> observations;  // steps() * obs_size, step-major
  std::vector<float> action_torque, reward, log_prob;
  std::vector<int32_t> action_gear;
  std::vector<uint8_t> done;
  // Control steps per transition (the decision interval, 1..kMaxPlantSteps); 1 each in chunks
  // logged before decision intervals.
  std::vector<uint8_t> plant_steps;

  size_t steps() const { return done.size(); }
  // Drops the first `n` steps (n <= steps()); first_step moves on by n.
  void DropFront(size_t n);
};

std::string EncodeLoggedChunk(const LoggedChunk& chunk);
// DataLoss naming what is wrong when `bytes` is not an encoded chunk.
absl::StatusOr<LoggedChunk> DecodeLoggedChunk(absl::string_view bytes);

// When the owner of the log (the ingest) fsyncs, and so when it may acknowledge.
enum class FsyncPolicy {
  kEveryChunk,  // before any chunk is acknowledged it is fdatasync'ed (group commit: one
                // fdatasync for the chunks appended since the last one): survives kill -9 and
                // power loss
  kInterval,    // fdatasync at most every fsync_interval, acks after it: survives kill -9 of
                // the process; a power loss may lose the acks of the last interval
};

struct ExperienceLogOptions {
  // The data directory; created when missing. No default (must be set).
  std::string dir;
  // When appended records are fsync'ed. Default kEveryChunk.
  FsyncPolicy fsync = FsyncPolicy::kEveryChunk;
  // With kInterval: the longest time between an append and its fsync, > 0. Default 100 ms.
  absl::Duration fsync_interval = absl::Milliseconds(100);
  // A segment is closed and a new one started when it reaches this size, >= 4096. Default
  // 64 MiB.
  int64_t segment_bytes = 64 << 20;

  // InvalidArgument naming the first bad field and its value.
  absl::Status Validate() const;
};

// What Replay() found.
struct LogRecoveryStats {
  int64_t segments = 0;
  int64_t records = 0;
  int64_t bytes = 0;
  int64_t torn_tail_bytes = 0;  // cut away from the last segment (0: its end was clean)
};

// A snapshot found in the directory.
struct SnapshotFiles {
  uint64_t number = 0;  // covers the segments below this number
  std::string table_path, ingest_path;
};

class ExperienceLog {
 public:
  // Opens (creating) options.dir and lists its segments. Appends go to a new segment numbered
  // after every existing segment and snapshot, so a torn tail is never appended to. Errors:
  // InvalidArgument (bad options), Internal naming the directory.
  static absl::StatusOr<std::unique_ptr<ExperienceLog>> Open(const ExperienceLogOptions& options);
  ~ExperienceLog();
  ExperienceLog(const ExperienceLog&) = delete;
  ExperienceLog& operator=(const ExperienceLog&) = delete;

  // The newest snapshot whose two files both exist; nullopt if none.
  std::optional<SnapshotFiles> LatestSnapshot() const;
  // The paths of snapshot `number`.
  SnapshotFiles SnapshotPaths(uint64_t number) const;

  // Calls `fn` on every record of the segments numbered >= `first_segment`, oldest first
  // (see the file comment for torn tails and corruption). Stops at the first error of `fn`.
  absl::Status Replay(uint64_t first_segment,
                      const std::function<absl::Status(const LoggedChunk&)>& fn,
                      LogRecoveryStats* stats);

  // Appends one record (rotating at segment_bytes); it is durable after Sync(). Errors:
  // Internal naming the file (then the log should not be used further).
  absl::Status Append(const LoggedChunk& chunk);
  // Fsyncs the current segment if anything was appended since the last sync.
  absl::Status Sync();
  // True when everything appended has been fsync'ed.
  bool synced() const { return !dirty_; }
  // True when something is unsynced and, with kInterval, older than fsync_interval.
  bool SyncDue(absl::Time now) const;
  // Closes the current segment and starts a new one; returns its number, which a snapshot
  // taken now should carry.
  absl::StatusOr<uint64_t> Rotate();
  // Removes the segments and snapshots numbered below `number` (after snapshot `number` is
  // complete). Internal naming a file that cannot be removed.
  absl::Status RemoveBefore(uint64_t number);

  // Bytes in the segment files now, records appended since Open().
  int64_t bytes() const { return bytes_; }
  int64_t records_appended() const { return records_appended_; }
  const ExperienceLogOptions& options() const { return options_; }

 private:
  explicit ExperienceLog(const ExperienceLogOptions& options) : options_(options) {}
  absl::Status Scan();
  absl::Status OpenSegment(uint64_t number);
  std::string SegmentPath(uint64_t number) const;

  const ExperienceLogOptions options_;
  std::vector<uint64_t> segments_;  // existing segment numbers, ascending
  uint64_t max_number_ = 0;         // highest segment or snapshot number seen
  int fd_ = -1;
  uint64_t current_ = 0;  // the segment appended to (valid when fd_ >= 0)
  int64_t current_bytes_ = 0;
  int64_t bytes_ = 0;
  int64_t records_appended_ = 0;
  bool dirty_ = false;
  absl::Time dirty_since_;
};

}  // namespace rpl::replay

#endif  // RPL_REPLAY_EXPERIENCE_LOG_H_
