#include "replay/experience_log.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace rpl::replay {
namespace {

namespace fs = std::filesystem;

// The high bit of a logged chunk's observation-size byte: each step carries a plant-steps byte.
constexpr uint8_t kPlantStepsFlag = 0x80;

constexpr size_t kFrameBytes = 8;
constexpr uint32_t kMaxRecordBytes = 64u << 20;
constexpr char kSegmentPrefix[] = "experience-";
constexpr char kSegmentSuffix[] = ".log";
constexpr char kSnapshotPrefix[] = "snapshot-";

std::array<uint32_t, 256> MakeCrcTable() {
  std::array<uint32_t, 256> t{};
  for (uint32_t i = 0; i < 256; ++i) {
    uint32_t c = i;
    for (int k = 0; k < 8; ++k) c = (c & 1) ? (c >> 1) ^ 0x82F63B78u : c >> 1;
    t[i] = c;
  }
  return t;
}

// The number in "PREFIX<digits>SUFFIX", or nullopt.
std::optional<uint64_t> NumberOf(const std::string& name, absl::string_view prefix,
                                 absl::string_view suffix) {
  if (name.size() <= prefix.size() + suffix.size()) return std::nullopt;
  if (name.compare(0, prefix.size(), prefix.data(), prefix.size()) != 0) return std::nullopt;
  if (name.compare(name.size() - suffix.size(), suffix.size(), suffix.data(), suffix.size()) != 0)
    return std::nullopt;
  const std::string digits =
      name.substr(prefix.size(), name.size() - prefix.size() - suffix.size());
  if (digits.find_first_not_of("0123456789") != std::string::npos) return std::nullopt;
  uint64_t n = 0;
  if (!absl::SimpleAtoi(digits, &n)) return std::nullopt;
  return n;
}

std::string Errno(const std::string& what) {
  return absl::StrCat(what, ": ", std::strerror(errno));
}

absl::Status SyncDir(const std::string& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd < 0) return absl::InternalError(Errno(absl::StrCat(dir, ": cannot open")));
  const int rc = ::fsync(fd);
  ::close(fd);
  if (rc != 0) return absl::InternalError(Errno(absl::StrCat(dir, ": fsync failed")));
  return absl::OkStatus();
}

template <typename T>
void Put(std::string* out, T v) {
  out->append(reinterpret_cast<const char*>(&v), sizeof(v));
}

class Reader {
 public:
  explicit Reader(absl::string_view b) : b_(b) {}
  template <typename T>
  bool Get(T* v) {
    if (b_.size() - at_ < sizeof(T)) return false;
    std::memcpy(v, b_.data() + at_, sizeof(T));
    at_ += sizeof(T);
    return true;
  }
  bool GetBytes(size_t n, std::string* s) {
    if (b_.size() - at_ < n) return false;
    s->assign(b_.data() + at_, n);
    at_ += n;
    return true;
  }
  bool done() const { return at_ == b_.size(); }

 private:
  absl::string_view b_;
  size_t at_ = 0;
};

}  // namespace

uint32_t Crc32c(const void* data, size_t n, uint32_t crc) {
  static const std::array<uint32_t, 256> kTable = MakeCrcTable();
  const auto* p = static_cast<const uint8_t*>(data);
  crc = ~crc;
  for (size_t i = 0; i < n; ++i) crc = kTable[(crc ^ p[i]) & 0xff] ^ (crc >> 8);
  return ~crc;
}

void LoggedChunk::DropFront(size_t n) {
  n = std::min(n, steps());
  first_step += n;
  observations.erase(observations.begin(), observations.begin() + n * obs_size);
  action_torque.erase(action_torque.begin(), action_torque.begin() + n);
  reward.erase(reward.begin(), reward.begin() + n);
  log_prob.erase(log_prob.begin(), log_prob.begin() + n);
  action_gear.erase(action_gear.begin(), action_gear.begin() + n);
  done.erase(done.begin(), done.begin() + n);
  plant_steps.erase(plant_steps.begin(), plant_steps.begin() + n);
}

std::string EncodeLoggedChunk(const LoggedChunk& c) {
  std::string out;
  const uint32_t n = static_cast<uint32_t>(c.steps());
  out.reserve(32 + c.vehicle_id.size() + n * (4 * c.obs_size + 17));
  Put<uint8_t>(&out, static_cast<uint8_t>(c.vehicle_id.size()));
  out.append(c.vehicle_id);
  Put<uint64_t>(&out, c.episode);
  Put<uint64_t>(&out, c.first_step);
  Put<uint32_t>(&out, n);
  // The high bit of the observation-size byte: a plant-steps byte follows each step. Chunks of
  // one-step transitions are written without it, as before decision intervals, so that logs
  // written by either version read back with both.
  const bool intervals =
      std::any_of(c.plant_steps.begin(), c.plant_steps.end(), [](uint8_t k) { return k != 1; });
  Put<uint8_t>(&out, static_cast<uint8_t>(c.obs_size | (intervals ? kPlantStepsFlag : 0)));
  for (uint32_t i = 0; i < n; ++i) {
    out.append(reinterpret_cast<const char*>(c.observations.data() + i * c.obs_size),
               sizeof(float) * c.obs_size);
    Put<float>(&out, c.action_torque[i]);
    Put<int32_t>(&out, c.action_gear[i]);
    Put<float>(&out, c.reward[i]);
    Put<float>(&out, c.log_prob[i]);
    Put<uint8_t>(&out, c.done[i]);
    if (intervals) Put<uint8_t>(&out, c.plant_steps[i]);
  }
  return out;
}

absl::StatusOr<LoggedChunk> DecodeLoggedChunk(absl::string_view bytes) {
  Reader r(bytes);
  LoggedChunk c;
  uint8_t id_len = 0, obs = 0;
  uint32_t n = 0;
  if (!r.Get(&id_len) || id_len == 0 || id_len > 64 || !r.GetBytes(id_len, &c.vehicle_id) ||
      !r.Get(&c.episode) || !r.Get(&c.first_step) || !r.Get(&n) || !r.Get(&obs)) {
    return absl::DataLossError("malformed chunk header");
  }
  const bool intervals = (obs & kPlantStepsFlag) != 0;
  obs = static_cast<uint8_t>(obs & ~kPlantStepsFlag);
  if (n == 0 || n > 4096 || obs > 16) {
    return absl::DataLossError(absl::StrCat("chunk of ", n, " steps of ", int{obs}, " floats"));
  }
  c.obs_size = obs;
  c.observations.resize(static_cast<size_t>(n) * obs);
  c.action_torque.resize(n);
  c.reward.resize(n);
  c.log_prob.resize(n);
  c.action_gear.resize(n);
  c.done.resize(n);
  c.plant_steps.assign(n, 1);
  for (uint32_t i = 0; i < n; ++i) {
    for (int k = 0; k < obs; ++k) {
      if (!r.Get(&c.observations[i * obs + k])) return absl::DataLossError("chunk cut short");
    }
    if (!r.Get(&c.action_torque[i]) || !r.Get(&c.action_gear[i]) || !r.Get(&c.reward[i]) ||
        !r.Get(&c.log_prob[i]) || !r.Get(&c.done[i]) || (intervals && !r.Get(&c.plant_steps[i]))) {
      return absl::DataLossError("chunk cut short");
    }
    if (c.plant_steps[i] < 1 || c.plant_steps[i] > kMaxPlantSteps) {
      return absl::DataLossError(absl::StrCat("step ", i, " spans ", int{c.plant_steps[i]},
                                              " control steps (1..", kMaxPlantSteps, ")"));
    }
  }
  if (!r.done()) return absl::DataLossError("trailing bytes after the chunk");
  return c;
}

absl::Status ExperienceLogOptions::Validate() const {
  if (dir.empty()) return absl::InvalidArgumentError("durability dir has to be non-empty");
  if (fsync == FsyncPolicy::kInterval && fsync_interval <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "fsync_interval (", absl::FormatDuration(fsync_interval), ") has to be > 0"));
  }
  if (segment_bytes < 4096) {
    return absl::InvalidArgumentError(
        absl::StrCat("segment_bytes (", segment_bytes, ") has to be >= 4096"));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<ExperienceLog>> ExperienceLog::Open(
    const ExperienceLogOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  std::error_code ec;
  fs::create_directories(options.dir, ec);
  if (ec) {
    return absl::InternalError(
        absl::StrCat("durability dir ", options.dir, ": cannot create: ", ec.message()));
  }
  std::unique_ptr<ExperienceLog> log(new ExperienceLog(options));
  if (absl::Status s = log->Scan(); !s.ok()) return s;
  return log;
}

ExperienceLog::~ExperienceLog() {
  if (fd_ >= 0) {
    if (dirty_) ::fdatasync(fd_);
    ::close(fd_);
  }
}

absl::Status ExperienceLog::Scan() {
  std::error_code ec;
  segments_.clear();
  bytes_ = 0;
  for (fs::directory_iterator it(options_.dir, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    if (auto n = NumberOf(name, kSegmentPrefix, kSegmentSuffix)) {
      segments_.push_back(*n);
      max_number_ = std::max(max_number_, *n);
      std::error_code sec;
      const auto size = fs::file_size(it->path(), sec);
      if (!sec) bytes_ += static_cast<int64_t>(size);
    } else if (auto t = NumberOf(name, kSnapshotPrefix, ".table")) {
      max_number_ = std::max(max_number_, *t);
    } else if (auto g = NumberOf(name, kSnapshotPrefix, ".ingest")) {
      max_number_ = std::max(max_number_, *g);
    }
  }
  if (ec) {
    return absl::InternalError(
        absl::StrCat("durability dir ", options_.dir, ": cannot list: ", ec.message()));
  }
  std::sort(segments_.begin(), segments_.end());
  return absl::OkStatus();
}

std::string ExperienceLog::SegmentPath(uint64_t number) const {
  return (fs::path(options_.dir) /
          absl::StrFormat("%s%020u%s", kSegmentPrefix, number, kSegmentSuffix))
      .string();
}

SnapshotFiles ExperienceLog::SnapshotPaths(uint64_t number) const {
  const std::string base =
      (fs::path(options_.dir) / absl::StrFormat("%s%020u", kSnapshotPrefix, number)).string();
  return {number, base + ".table", base + ".ingest"};
}

std::optional<SnapshotFiles> ExperienceLog::LatestSnapshot() const {
  std::error_code ec;
  std::optional<SnapshotFiles> best;
  for (fs::directory_iterator it(options_.dir, ec), end; !ec && it != end; it.increment(ec)) {
    auto n = NumberOf(it->path().filename().string(), kSnapshotPrefix, ".table");
    if (!n || (best && best->number >= *n)) continue;
    SnapshotFiles f = SnapshotPaths(*n);
    std::error_code e2;
    if (fs::exists(f.ingest_path, e2)) best = f;
  }
  return best;
}

absl::Status ExperienceLog::Replay(uint64_t first_segment,
                                   const std::function<absl::Status(const LoggedChunk&)>& fn,
                                   LogRecoveryStats* stats) {
  *stats = {};
  for (size_t si = 0; si < segments_.size(); ++si) {
    const uint64_t number = segments_[si];
    if (number < first_segment) continue;
    const bool last = si + 1 == segments_.size();
    const std::string path = SegmentPath(number);
    std::ifstream in(path, std::ios::binary);
    if (!in) return absl::InternalError(absl::StrCat(path, ": cannot open"));
    std::ostringstream buf;
    buf << in.rdbuf();
    const std::string bytes = std::move(buf).str();
    ++stats->segments;
    size_t off = 0;
    while (off < bytes.size()) {
      std::string problem;
      bool torn = false;
      uint32_t len = 0, crc = 0;
      if (bytes.size() - off < kFrameBytes) {
        problem = "record header cut short";
        torn = true;
      } else {
        std::memcpy(&len, bytes.data() + off, 4);
        std::memcpy(&crc, bytes.data() + off + 4, 4);
        if (len == 0 || len > kMaxRecordBytes) {
          problem = absl::StrCat("record length ", len, " out of range");
        } else if (bytes.size() - off - kFrameBytes < len) {
          problem = absl::StrCat("record of ", len, " bytes cut short");
          torn = true;
        } else {
          const uint32_t want = Crc32c(bytes.data() + off + kFrameBytes, len,
                                       Crc32c(bytes.data() + off, 4));
          if (want != crc) {
            problem = "record checksum mismatch";
            // The last record of the file: a write that did not finish.
            torn = off + kFrameBytes + len == bytes.size();
          }
        }
      }
      if (!problem.empty()) {
        // Zeros to the end: the file system extended the file but the data never landed.
        const bool zeros = std::all_of(bytes.begin() + off, bytes.end(),
                                       [](char ch) { return ch == 0; });
        if (last && (torn || zeros)) {
          std::fprintf(stderr,
                       "rpl-replay: %s: torn tail at offset %zu (%s): truncating %zu bytes\n",
                       path.c_str(), off, problem.c_str(), bytes.size() - off);
          if (::truncate(path.c_str(), static_cast<off_t>(off)) != 0) {
            return absl::InternalError(Errno(absl::StrCat(path, ": cannot truncate to ", off)));
          }
          stats->torn_tail_bytes = static_cast<int64_t>(bytes.size() - off);
          bytes_ -= stats->torn_tail_bytes;
          break;
        }
        return absl::DataLossError(absl::StrCat(
            path, ": offset ", off, ": ", problem,
            " (corruption inside the log; nothing was deleted: repair or move the file)"));
      }
      auto chunk = DecodeLoggedChunk(absl::string_view(bytes).substr(off + kFrameBytes, len));
      if (!chunk.ok()) {
        return absl::DataLossError(
            absl::StrCat(path, ": offset ", off, ": ", chunk.status().message()));
      }
      if (absl::Status s = fn(*chunk); !s.ok()) {
        return absl::Status(s.code(), absl::StrCat(path, ": offset ", off, ": ", s.message()));
      }
      ++stats->records;
      off += kFrameBytes + len;
    }
    stats->bytes += static_cast<int64_t>(std::min(off, bytes.size()));
  }
  return absl::OkStatus();
}

absl::Status ExperienceLog::OpenSegment(uint64_t number) {
  if (fd_ >= 0) {
    if (absl::Status s = Sync(); !s.ok()) return s;
    ::close(fd_);
    fd_ = -1;
  }
  const std::string path = SegmentPath(number);
  fd_ = ::open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_APPEND | O_CLOEXEC, 0644);
  if (fd_ < 0) return absl::InternalError(Errno(absl::StrCat(path, ": cannot create")));
  current_ = number;
  current_bytes_ = 0;
  max_number_ = std::max(max_number_, number);
  segments_.push_back(number);
  return SyncDir(options_.dir);
}

absl::Status ExperienceLog::Append(const LoggedChunk& chunk) {
  if (fd_ < 0 || current_bytes_ >= options_.segment_bytes) {
    if (absl::Status s = OpenSegment(max_number_ + 1); !s.ok()) return s;
  }
  const std::string payload = EncodeLoggedChunk(chunk);
  std::string frame;
  frame.reserve(kFrameBytes + payload.size());
  const uint32_t len = static_cast<uint32_t>(payload.size());
  Put<uint32_t>(&frame, len);
  Put<uint32_t>(&frame, Crc32c(payload.data(), payload.size(), Crc32c(&len, 4)));
  frame += payload;
  size_t done = 0;
  while (done < frame.size()) {
    const ssize_t w = ::write(fd_, frame.data() + done, frame.size() - done);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return absl::InternalError(Errno(absl::StrCat(SegmentPath(current_), ": write")));
    done += static_cast<size_t>(w);
  }
  current_bytes_ += static_cast<int64_t>(frame.size());
  bytes_ += static_cast<int64_t>(frame.size());
  ++records_appended_;
  if (!dirty_) dirty_since_ = absl::Now();
  dirty_ = true;
  return absl::OkStatus();
}

absl::Status ExperienceLog::Sync() {
  if (!dirty_ || fd_ < 0) return absl::OkStatus();
  if (::fdatasync(fd_) != 0) {
    return absl::InternalError(Errno(absl::StrCat(SegmentPath(current_), ": fdatasync")));
  }
  dirty_ = false;
  return absl::OkStatus();
}

bool ExperienceLog::SyncDue(absl::Time now) const {
  if (!dirty_) return false;
  return options_.fsync == FsyncPolicy::kEveryChunk || now - dirty_since_ >= options_.fsync_interval;
}

absl::StatusOr<uint64_t> ExperienceLog::Rotate() {
  if (absl::Status s = OpenSegment(max_number_ + 1); !s.ok()) return s;
  return current_;
}

absl::Status ExperienceLog::RemoveBefore(uint64_t number) {
  std::error_code ec;
  std::vector<uint64_t> kept;
  for (uint64_t n : segments_) {
    if (n >= number) {
      kept.push_back(n);
      continue;
    }
    const std::string path = SegmentPath(n);
    std::error_code sec;
    const auto size = fs::file_size(path, sec);
    if (!fs::remove(path, ec) && ec) {
      return absl::InternalError(absl::StrCat(path, ": cannot remove: ", ec.message()));
    }
    if (!sec) bytes_ -= static_cast<int64_t>(size);
  }
  segments_ = std::move(kept);
  std::vector<fs::path> old_snapshots;
  for (fs::directory_iterator it(options_.dir, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    auto t = NumberOf(name, kSnapshotPrefix, ".table");
    auto g = NumberOf(name, kSnapshotPrefix, ".ingest");
    const std::optional<uint64_t> n = t ? t : g;
    if (n && *n < number) old_snapshots.push_back(it->path());
  }
  for (const fs::path& p : old_snapshots) {
    std::error_code rec;
    fs::remove(p, rec);
  }
  return SyncDir(options_.dir);
}

}  // namespace rpl::replay
