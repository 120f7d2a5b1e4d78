#include "replay/ingest_core.h"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <optional>
#include <sstream>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "common/atomic_file.h"

namespace rpl::replay {
namespace {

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
    case RejectReason::kPlantSteps:
      return "plant_steps";
    case RejectReason::kNumReasons:
      break;
  }
  return "unknown";
}

IngestCore::VehicleState& IngestCore::Vehicle(const std::string& id, uint64_t first_step,
                                              uint64_t episode, IngestCounters* delta) {
  auto it = vehicles_.find(id);
  if (it == vehicles_.end()) {
    it = vehicles_.emplace(id, VehicleState(options_.sequence_length, layout_.width())).first;
    it->second.next_step = first_step;
    it->second.episode = episode;
    delta->vehicles += 1;
  }
  return it->second;
}

void IngestCore::OfferChunk(LoggedChunk c, IngestCounters* delta, VehicleCounters* vdelta) {
  VehicleState& v = Vehicle(c.vehicle_id, c.first_step, c.episode, delta);
  const uint64_t first = c.first_step, n = c.steps();
  if (first + n <= v.next_step) {
    delta->duplicate_chunks += 1;
    delta->duplicate_steps += static_cast<int64_t>(n);
    vdelta->duplicate_steps += static_cast<int64_t>(n);
    return;
  }
  if (first < v.next_step) {
    const uint64_t skip = v.next_step - first;
    delta->duplicate_steps += static_cast<int64_t>(skip);
    vdelta->duplicate_steps += static_cast<int64_t>(skip);
    c.DropFront(skip);
  }
  const absl::Time now = absl::Now();
  if (c.first_step > v.next_step && options_.max_held_chunks > 0) {
    // Perhaps overtook a resend of the steps in between: wait for them a while.
    auto [it, inserted] = v.held.try_emplace(c.first_step, Held{std::move(c), now});
    if (!inserted && it->second.chunk.steps() < c.steps()) it->second.chunk = std::move(c);
    DrainHeld(v, delta, vdelta, now);
    return;
  }
  Accept(v, c, /*recovering=*/false, delta, vdelta);
  DrainHeld(v, delta, vdelta, now);
}

void IngestCore::DrainHeld(VehicleState& v, IngestCounters* delta, VehicleCounters* vdelta,
                           absl::Time now) {
  while (!v.held.empty()) {
    auto it = v.held.begin();
    LoggedChunk& c = it->second.chunk;
    const uint64_t end = c.first_step + c.steps();
    if (end <= v.next_step) {  // resent and taken meanwhile
      delta->duplicate_steps += static_cast<int64_t>(c.steps());
      vdelta->duplicate_steps += static_cast<int64_t>(c.steps());
      v.held.erase(it);
      continue;
    }
    const bool expired = now - it->second.since >= options_.hold_timeout ||
                         static_cast<int>(v.held.size()) > options_.max_held_chunks;
    if (c.first_step > v.next_step && !expired) return;
    if (c.first_step < v.next_step) {
      const uint64_t skip = v.next_step - c.first_step;
      delta->duplicate_steps += static_cast<int64_t>(skip);
      vdelta->duplicate_steps += static_cast<int64_t>(skip);
      c.DropFront(skip);
    }
    LoggedChunk taken = std::move(c);
    v.held.erase(it);
    Accept(v, taken, /*recovering=*/false, delta, vdelta);
  }
}

void IngestCore::ExpireHolds() {
  const absl::Time now = absl::Now();
  for (auto& [id, v] : vehicles_) {
    if (v.held.empty() || now - v.held.begin()->second.since < options_.hold_timeout) continue;
    IngestCounters delta;
    VehicleCounters vdelta;
    DrainHeld(v, &delta, &vdelta, now);
    AddCounters(id, delta, vdelta);
  }
}

void IngestCore::Accept(VehicleState& v, const LoggedChunk& c, bool recovering,
                        IngestCounters* delta, VehicleCounters* vdelta) {
  const uint64_t n = c.steps();
  if (n == 0) return;
  if (log_ != nullptr && !recovering) {
    if (absl::Status s = log_->Append(c); !s.ok()) {
      // Kept in memory but never acknowledged from now on (the actors keep what they wrote):
      // see log_errors.
      log_broken_ = true;
      delta->log_errors += 1;
      std::fprintf(stderr, "rpl-replay: durability log: %s\n", std::string(s.message()).c_str());
    } else {
      delta->log_records += 1;
    }
  }
  if (c.first_step > v.next_step) {
    delta->gaps += 1;
    AddSaturating(&delta->missing_steps, StepCount(c.first_step - v.next_step));
    AddSaturating(&vdelta->missing_steps, StepCount(c.first_step - v.next_step));
    v.adder.Clear();
  }
  if (c.episode != v.episode) {
    v.adder.Clear();
    v.episode = c.episode;
  }
  std::vector<Sequence> ready;
  const int os = c.obs_size;
  for (uint64_t i = 0; i < n; ++i) {
    const float* obs = c.observations.data() + i * os;
    if (c.done[i]) {
      EncodeFinalStep(layout_, obs, options_.discount, row_.data());
    } else {
      // A decision interval of k control steps: the discount to the power k.
      EncodeStep(layout_, obs, c.action_torque[i], c.action_gear[i], c.reward[i],
                 std::pow(options_.discount, i < c.plant_steps.size() ? c.plant_steps[i] : 1),
                 c.log_prob[i], row_.data());
    }
    Sequence seq;
    if (v.adder.Add(row_.data(), &seq)) {
      seq.source = c.vehicle_id;
      ready.push_back(std::move(seq));
    }
    if (c.done[i]) v.adder.Clear();
  }
  v.next_step = c.first_step + n;
  if (recovering) {
    delta->recovered_chunks += 1;
    delta->recovered_steps += static_cast<int64_t>(n);
  } else {
    delta->chunks_accepted += 1;
    delta->steps_accepted += static_cast<int64_t>(n);
  }
  vdelta->steps_accepted += static_cast<int64_t>(n);
  InsertSequences(ready, recovering, delta);
}

void IngestCore::InsertSequences(std::vector<Sequence>& ready, bool recovering,
                                 IngestCounters* delta) {
  // Outside the counters' lock: an insert may wait for the rate limiter.
  for (Sequence& seq : ready) {
    absl::Status s;
    if (recovering) {
      s = table_->InsertUnlimited(std::move(seq));
    } else {
      s = table_->Insert(seq, absl::Milliseconds(100));
      // Blocked by the rate limiter: acknowledge what is logged first, so that the actors'
      // resend buffers drain while the stream waits.
      if (absl::IsDeadlineExceeded(s)) MaybeAck();
      while (absl::IsDeadlineExceeded(s) && !stopping_.load()) {
        s = table_->Insert(seq, absl::Milliseconds(100));
      }
      // Logged steps must reach the table, or a snapshot after the stop would lose them.
      if (absl::IsDeadlineExceeded(s) && log_ != nullptr) s = table_->InsertUnlimited(seq);
    }
    if (s.ok()) {
      ++delta->sequences_inserted;
    } else {
      ++delta->insert_failures;
    }
  }
}

void IngestCore::AddCounters(const std::string& id, const IngestCounters& d,
                             const VehicleCounters& vd) {
  int64_t held = 0;
  for (const auto& [vid, v] : vehicles_) held += static_cast<int64_t>(v.held.size());
  {
    std::lock_guard<std::mutex> lock(mu_);
    IngestCounters& c = counters_;
    c.chunks_received += d.chunks_received;
    c.chunks_accepted += d.chunks_accepted;
    c.chunks_rejected += d.chunks_rejected;
    for (int r = 0; r < kNumRejectReasons; ++r) c.rejected_by_reason[r] += d.rejected_by_reason[r];
    c.steps_accepted += d.steps_accepted;
    c.sequences_inserted += d.sequences_inserted;
    c.insert_failures += d.insert_failures;
    c.gaps += d.gaps;
    AddSaturating(&c.missing_steps, d.missing_steps);
    c.duplicate_chunks += d.duplicate_chunks;
    AddSaturating(&c.duplicate_steps, d.duplicate_steps);
    c.vehicles += d.vehicles;
    c.held_chunks = held;
    c.acks_published += d.acks_published;
    c.log_records += d.log_records;
    c.log_errors += d.log_errors;
    c.snapshots += d.snapshots;
    c.recovered_chunks += d.recovered_chunks;
    c.recovered_steps += d.recovered_steps;
    if (log_ != nullptr) c.log_bytes = log_->bytes();
    if (!id.empty()) {
      VehicleCounters& vc = vehicle_counters_[id];
      vc.steps_accepted += vd.steps_accepted;
      AddSaturating(&vc.missing_steps, vd.missing_steps);
      AddSaturating(&vc.duplicate_steps, vd.duplicate_steps);
      auto it = vehicles_.find(id);
      if (it != vehicles_.end()) vc.next_step = it->second.next_step;
    }
  }
  received_.notify_all();
}

void IngestCore::MaybeAck() {
  if (log_broken_) return;
  if (log_ != nullptr && !log_->synced()) {
    if (!log_->SyncDue(absl::Now())) return;
    if (absl::Status s = log_->Sync(); !s.ok()) {
      std::fprintf(stderr, "rpl-replay: durability log: %s\n", std::string(s.message()).c_str());
      log_broken_ = true;
      IngestCounters d;
      d.log_errors = 1;
      AddCounters("", d, {});
      return;
    }
  }
  IngestCounters d;
  for (auto& [id, v] : vehicles_) {
    if (v.ack_sent && v.acked == v.next_step) continue;
    if (ack_) ack_(id, v.next_step);
    v.acked = v.next_step;
    v.ack_sent = true;
    d.acks_published += 1;
  }
  if (d.acks_published > 0) AddCounters("", d, {});
}

namespace {

constexpr char kStateMagic[4] = {'R', 'P', 'L', 'I'};
constexpr uint32_t kStateVersion = 1;

template <typename T>
void PutValue(std::string* out, T v) {
  out->append(reinterpret_cast<const char*>(&v), sizeof(v));
}

template <typename T>
bool GetValue(absl::string_view b, size_t* at, T* v) {
  if (b.size() - *at < sizeof(T)) return false;
  std::memcpy(v, b.data() + *at, sizeof(T));
  *at += sizeof(T);
  return true;
}

}  // namespace

absl::Status IngestCore::Snapshot() {
  if (log_ == nullptr) {
    return absl::FailedPreconditionError("no durability dir: the ingest has no log to snapshot");
  }
  const absl::Time start = absl::Now();
  absl::StatusOr<uint64_t> number = log_->Rotate();
  if (!number.ok()) return number.status();
  const SnapshotFiles files = log_->SnapshotPaths(*number);
  std::string state(kStateMagic, 4);
  PutValue<uint32_t>(&state, kStateVersion);
  PutValue<uint64_t>(&state, *number);
  PutValue<int64_t>(&state, table_->inserts());
  PutValue<uint32_t>(&state, static_cast<uint32_t>(vehicles_.size()));
  std::map<std::string, VehicleCounters> vc = vehicle_counters();
  for (const auto& [id, v] : vehicles_) {
    PutValue<uint8_t>(&state, static_cast<uint8_t>(id.size()));
    state += id;
    PutValue<uint64_t>(&state, v.next_step);
    PutValue<uint64_t>(&state, v.episode);
    const VehicleCounters& c = vc[id];
    PutValue<int64_t>(&state, c.steps_accepted);
    PutValue<int64_t>(&state, c.missing_steps);
    PutValue<int64_t>(&state, c.duplicate_steps);
    const std::vector<float>& rows = v.adder.pending();
    PutValue<uint32_t>(&state, static_cast<uint32_t>(rows.size()));
    state.append(reinterpret_cast<const char*>(rows.data()), rows.size() * sizeof(float));
  }
  PutValue<uint32_t>(&state, Crc32c(state.data(), state.size()));
  if (absl::Status s = WriteFileAtomically(files.ingest_path, state); !s.ok()) return s;
  if (absl::Status s = table_->Save(files.table_path); !s.ok()) return s;
  if (absl::Status s = log_->RemoveBefore(*number); !s.ok()) return s;
  IngestCounters d;
  d.snapshots = 1;
  AddCounters("", d, {});
  std::fprintf(stderr, "rpl-replay: snapshot %s (%lld sequences, %zu vehicles, %.0f ms)\n",
               files.table_path.c_str(), static_cast<long long>(table_->size()), vehicles_.size(),
               absl::ToDoubleMilliseconds(absl::Now() - start));
  return absl::OkStatus();
}

absl::Status IngestCore::Recover() {
  if (options_.log.dir.empty()) return absl::OkStatus();
  const absl::Time start = absl::Now();
  absl::StatusOr<std::unique_ptr<ExperienceLog>> log = ExperienceLog::Open(options_.log);
  if (!log.ok()) return log.status();
  log_ = std::move(*log);
  uint64_t first_segment = 0;
  std::map<std::string, VehicleCounters> restored;
  if (std::optional<SnapshotFiles> snap = log_->LatestSnapshot()) {
    const std::string& path = snap->ingest_path;
    std::ifstream in(path, std::ios::binary);
    if (!in) return absl::InternalError(absl::StrCat(path, ": cannot open"));
    std::ostringstream buf;
    buf << in.rdbuf();
    const std::string bytes = std::move(buf).str();
    auto bad = [&](const std::string& what) {
      return absl::DataLossError(absl::StrCat(path, ": ", what));
    };
    if (bytes.size() < 28 || bytes.compare(0, 4, kStateMagic, 4) != 0)
      return bad("not a state file");
    uint32_t crc = 0;
    std::memcpy(&crc, bytes.data() + bytes.size() - 4, 4);
    if (Crc32c(bytes.data(), bytes.size() - 4) != crc) return bad("checksum mismatch");
    const absl::string_view b(bytes.data(), bytes.size() - 4);
    size_t at = 4;
    uint32_t version = 0, count = 0;
    uint64_t number = 0;
    int64_t inserts = 0;
    if (!GetValue(b, &at, &version) || version != kStateVersion) {
      return bad(
          absl::StrCat("format version ", version, " (this build reads ", kStateVersion, ")"));
    }
    if (!GetValue(b, &at, &number) || !GetValue(b, &at, &inserts) || !GetValue(b, &at, &count)) {
      return bad("header cut short");
    }
    if (number != snap->number) return bad(absl::StrCat("holds snapshot number ", number));
    if (inserts != table_->inserts()) {
      return absl::FailedPreconditionError(
          absl::StrCat(path, ": the snapshot had ", inserts, " inserts but the table holds ",
                       table_->inserts(), ": load the table from ", snap->table_path));
    }
    const int width = layout_.width();
    for (uint32_t k = 0; k < count; ++k) {
      uint8_t len = 0;
      if (!GetValue(b, &at, &len) || len == 0 || b.size() - at < len)
        return bad("vehicle cut short");
      const std::string id(b.substr(at, len));
      at += len;
      VehicleState v(options_.sequence_length, width);
      VehicleCounters c;
      uint32_t floats = 0;
      if (!GetValue(b, &at, &v.next_step) || !GetValue(b, &at, &v.episode) ||
          !GetValue(b, &at, &c.steps_accepted) || !GetValue(b, &at, &c.missing_steps) ||
          !GetValue(b, &at, &c.duplicate_steps) || !GetValue(b, &at, &floats)) {
        return bad(absl::StrCat("vehicle ", id, " cut short"));
      }
      if (floats % width != 0 ||
          floats / width >= static_cast<uint32_t>(options_.sequence_length) ||
          b.size() - at < floats * sizeof(float)) {
        return bad(absl::StrCat("vehicle ", id, ": partial sequence of ", floats, " floats"));
      }
      std::vector<float> rows(floats);
      // floats may be 0 (no partial sequence): rows.data() is then null, which memcpy must not get.
      if (floats > 0) std::memcpy(rows.data(), b.data() + at, floats * sizeof(float));
      at += floats * sizeof(float);
      v.adder.Restore(std::move(rows));
      c.next_step = v.next_step;
      vehicles_.emplace(id, std::move(v));
      restored[id] = c;
    }
    if (at != b.size()) return bad("trailing bytes");
    first_segment = snap->number;
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    vehicle_counters_ = restored;
    counters_.vehicles = static_cast<int64_t>(restored.size());
  }
  LogRecoveryStats stats;
  absl::Status replayed = log_->Replay(
      first_segment,
      [&](const LoggedChunk& chunk) -> absl::Status {
        if (chunk.obs_size != options_.obs_size) {
          return absl::FailedPreconditionError(
              absl::StrCat("a chunk of ", chunk.obs_size, "-float observations; this service has ",
                           options_.obs_size));
        }
        IngestCounters delta;
        VehicleCounters vdelta;
        VehicleState& v = Vehicle(chunk.vehicle_id, chunk.first_step, chunk.episode, &delta);
        LoggedChunk c = chunk;
        if (c.first_step < v.next_step) c.DropFront(v.next_step - c.first_step);
        Accept(v, c, /*recovering=*/true, &delta, &vdelta);
        AddCounters(chunk.vehicle_id, delta, vdelta);
        return absl::OkStatus();
      },
      &stats);
  if (!replayed.ok()) return replayed;
  const double seconds = absl::ToDoubleSeconds(absl::Now() - start);
  IngestCounters c = counters();
  {
    std::lock_guard<std::mutex> lock(mu_);
    counters_.torn_tail_bytes = stats.torn_tail_bytes;
    counters_.recovery_seconds = seconds;
    counters_.log_bytes = log_->bytes();
  }
  std::fprintf(stderr,
               "rpl-replay: recovered %zu vehicles from %s: snapshot %llu, %lld log records "
               "(%lld steps) in %lld segments, torn tail %lld bytes, %.3f s\n",
               vehicles_.size(), options_.log.dir.c_str(),
               static_cast<unsigned long long>(first_segment),
               static_cast<long long>(stats.records), static_cast<long long>(c.recovered_steps),
               static_cast<long long>(stats.segments),
               static_cast<long long>(stats.torn_tail_bytes), seconds);
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<Table>> LoadSnapshotTable(const std::string& log_dir,
                                                         const TableOptions& options) {
  ExperienceLogOptions lo;
  lo.dir = log_dir;
  absl::StatusOr<std::unique_ptr<ExperienceLog>> log = ExperienceLog::Open(lo);
  if (!log.ok()) return log.status();
  std::optional<SnapshotFiles> snap = (*log)->LatestSnapshot();
  if (!snap) return std::unique_ptr<Table>();
  return Table::Load(snap->table_path, options);
}

IngestCounters IngestCore::counters() const {
  std::lock_guard<std::mutex> lock(mu_);
  return counters_;
}

std::map<std::string, VehicleCounters> IngestCore::vehicle_counters() const {
  std::lock_guard<std::mutex> lock(mu_);
  return vehicle_counters_;
}

bool IngestCore::WaitForChunks(int64_t n, absl::Duration timeout) const {
  std::unique_lock<std::mutex> lock(mu_);
  return received_.wait_for(lock, absl::ToChronoNanoseconds(timeout),
                            [&] { return counters_.chunks_received >= n; });
}

IngestCore::IngestCore(const IngestCoreOptions& options, Table* table, AckFn ack)
    : options_(options),
      layout_{options.obs_size},
      table_(table),
      ack_(std::move(ack)),
      row_(layout_.width()) {}

void IngestCore::Reject(RejectReason reason) {
  IngestCounters delta;
  delta.chunks_received = 1;
  delta.chunks_rejected = 1;
  delta.rejected_by_reason[static_cast<int>(reason)] = 1;
  AddCounters("", delta, {});
}

void IngestCore::Offer(LoggedChunk chunk) {
  IngestCounters delta;
  VehicleCounters vdelta;
  delta.chunks_received = 1;
  const std::string id = chunk.vehicle_id;
  OfferChunk(std::move(chunk), &delta, &vdelta);
  AddCounters(id, delta, vdelta);
}

void IngestCore::Sync() {
  if (log_ == nullptr) return;
  if (absl::Status s = log_->Sync(); !s.ok()) {
    std::fprintf(stderr, "rpl-replay: %s\n", std::string(s.message()).c_str());
  }
}

}  // namespace rpl::replay
