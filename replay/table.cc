#include "replay/table.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <bit>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <utility>

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/string_view.h"
#include "common/atomic_file.h"
#include "common/status_macros.h"

namespace rpl::replay {
namespace {

// magic, format version, file size, spec length, spec width, inserts, samples, evictions,
// next key, sequence count.
constexpr size_t kHeaderBytes = 4 + 4 + 8 + 4 + 4 + 8 + 8 + 8 + 8 + 8;
constexpr size_t kChecksumBytes = 8;

uint64_t Fnv1a64(absl::string_view bytes) {
  uint64_t h = 14695981039346656037ull;
  for (char c : bytes) {
    h ^= static_cast<unsigned char>(c);
    h *= 1099511628211ull;
  }
  return h;
}

void PutU32(uint32_t x, std::string* out) {
  for (int i = 0; i < 4; ++i) out->push_back(static_cast<char>((x >> (8 * i)) & 0xff));
}
void PutU64(uint64_t x, std::string* out) {
  for (int i = 0; i < 8; ++i) out->push_back(static_cast<char>((x >> (8 * i)) & 0xff));
}
void SetU64(uint64_t x, size_t at, std::string* out) {
  for (int i = 0; i < 8; ++i) (*out)[at + i] = static_cast<char>((x >> (8 * i)) & 0xff);
}

// Bounds-checked little-endian reader; errors name the source, byte offset and field.
class Reader {
 public:
  Reader(absl::string_view bytes, absl::string_view source) : bytes_(bytes), source_(source) {}

  size_t offset() const { return offset_; }
  size_t remaining() const { return bytes_.size() - offset_; }

  absl::Status Need(size_t n, absl::string_view field) const {
    if (n <= remaining()) return absl::OkStatus();
    return absl::DataLossError(absl::StrCat(source_, ": truncated at byte ", offset_, " of ",
                                            bytes_.size(), ": need ", n, " bytes for ", field, ", ",
                                            remaining(), " left"));
  }
  absl::StatusOr<uint32_t> U32(absl::string_view field) {
    RETURN_IF_ERROR(Need(4, field));
    uint32_t x = 0;
    for (int i = 0; i < 4; ++i)
      x |= static_cast<uint32_t>(static_cast<unsigned char>(bytes_[offset_ + i])) << (8 * i);
    offset_ += 4;
    return x;
  }
  absl::StatusOr<uint64_t> U64(absl::string_view field) {
    RETURN_IF_ERROR(Need(8, field));
    uint64_t x = 0;
    for (int i = 0; i < 8; ++i)
      x |= static_cast<uint64_t>(static_cast<unsigned char>(bytes_[offset_ + i])) << (8 * i);
    offset_ += 8;
    return x;
  }
  // A u64 that must fit an int64_t.
  absl::StatusOr<int64_t> Count(absl::string_view field) {
    const size_t at = offset_;
    ASSIGN_OR_RETURN(uint64_t x, U64(field));
    if (x > static_cast<uint64_t>(std::numeric_limits<int64_t>::max())) {
      return Error(at, absl::StrCat(field, " (", x, ") is out of range"));
    }
    return static_cast<int64_t>(x);
  }
  absl::StatusOr<absl::string_view> Bytes(size_t n, absl::string_view field) {
    RETURN_IF_ERROR(Need(n, field));
    absl::string_view out = bytes_.substr(offset_, n);
    offset_ += n;
    return out;
  }
  absl::Status Error(size_t at, absl::string_view what) const {
    return absl::DataLossError(absl::StrCat(source_, ": at byte ", at, ": ", what));
  }

 private:
  absl::string_view bytes_;
  absl::string_view source_;
  size_t offset_ = 0;
};

struct Snapshot {
  SequenceSpec spec;
  int64_t inserts = 0;
  int64_t samples = 0;
  int64_t evictions = 0;
  uint64_t next_key = 1;
  std::vector<std::shared_ptr<const Sequence>> items;  // oldest first
};

std::string Serialize(const Snapshot& snap) {
  const size_t floats = static_cast<size_t>(snap.spec.length) * snap.spec.width;
  std::string out;
  out.reserve(kHeaderBytes + snap.items.size() * (12 + 4 * floats) + kChecksumBytes);
  out.append(kCheckpointMagic, 4);
  PutU32(kCheckpointFormatVersion, &out);
  const size_t size_at = out.size();
  PutU64(0, &out);  // file size, set below
  PutU32(static_cast<uint32_t>(snap.spec.length), &out);
  PutU32(static_cast<uint32_t>(snap.spec.width), &out);
  PutU64(static_cast<uint64_t>(snap.inserts), &out);
  PutU64(static_cast<uint64_t>(snap.samples), &out);
  PutU64(static_cast<uint64_t>(snap.evictions), &out);
  PutU64(snap.next_key, &out);
  PutU64(snap.items.size(), &out);
  for (const auto& item : snap.items) {
    PutU64(item->key, &out);
    PutU32(static_cast<uint32_t>(item->source.size()), &out);
    out.append(item->source);
    for (float v : item->data) PutU32(std::bit_cast<uint32_t>(v), &out);
  }
  SetU64(out.size() + kChecksumBytes, size_at, &out);
  PutU64(Fnv1a64(out), &out);
  return out;
}

// Parses and checks a checkpoint against `options`; see Table::Load for the errors.
absl::StatusOr<Snapshot> Parse(absl::string_view bytes, absl::string_view source,
                               const TableOptions& options) {
  const size_t magic_bytes = std::min<size_t>(4, bytes.size());
  if (bytes.size() < 4 || bytes.substr(0, 4) != absl::string_view(kCheckpointMagic, 4)) {
    return absl::DataLossError(absl::StrCat(source, ": not an rpl replay checkpoint (magic \"",
                                            absl::CHexEscape(bytes.substr(0, magic_bytes)),
                                            "\", expected \"RPLR\")"));
  }
  Reader r(bytes, source);
  r.Bytes(4, "magic").IgnoreError();
  ASSIGN_OR_RETURN(const uint32_t version, r.U32("format version"));
  if (version != kCheckpointFormatVersion) {
    return absl::UnimplementedError(
        absl::StrCat(source, ": unsupported replay checkpoint format version ", version,
                     " (this build reads version ", kCheckpointFormatVersion, ")"));
  }
  ASSIGN_OR_RETURN(const uint64_t file_size, r.U64("file size"));
  if (file_size != bytes.size()) {
    return absl::DataLossError(absl::StrCat(
        source, ": file size mismatch: the header says ", file_size, " bytes, the file has ",
        bytes.size(), file_size > bytes.size() ? " (truncated)" : " (trailing bytes or corrupt)"));
  }
  if (bytes.size() < kHeaderBytes + kChecksumBytes) {
    return absl::DataLossError(absl::StrCat(source, ": truncated: ", bytes.size(),
                                            " bytes is less than the minimum of ",
                                            kHeaderBytes + kChecksumBytes));
  }
  const size_t checksum_at = bytes.size() - kChecksumBytes;
  uint64_t stored = 0;
  for (int i = 0; i < 8; ++i)
    stored |= static_cast<uint64_t>(static_cast<unsigned char>(bytes[checksum_at + i])) << (8 * i);
  const uint64_t computed = Fnv1a64(bytes.substr(0, checksum_at));
  if (stored != computed) {
    return absl::DataLossError(absl::StrFormat(
        "%s: checksum mismatch: stored %016x, computed %016x over %d bytes (file corrupt)", source,
        stored, computed, checksum_at));
  }
  Reader body(bytes.substr(0, checksum_at), source);
  body.Bytes(16, "magic, version and size").IgnoreError();

  Snapshot snap;
  ASSIGN_OR_RETURN(const uint32_t length, body.U32("spec length"));
  ASSIGN_OR_RETURN(const uint32_t width, body.U32("spec width"));
  if (length != static_cast<uint32_t>(options.spec.length) ||
      width != static_cast<uint32_t>(options.spec.width)) {
    return absl::FailedPreconditionError(
        absl::StrCat(source, ": the checkpoint's spec (length ", length, ", width ", width,
                     ") differs from the table's (length ", options.spec.length, ", width ",
                     options.spec.width, ")"));
  }
  snap.spec = options.spec;
  ASSIGN_OR_RETURN(snap.inserts, body.Count("inserts"));
  ASSIGN_OR_RETURN(snap.samples, body.Count("samples"));
  ASSIGN_OR_RETURN(snap.evictions, body.Count("evictions"));
  ASSIGN_OR_RETURN(snap.next_key, body.U64("next key"));
  const size_t count_at = body.offset();
  ASSIGN_OR_RETURN(const int64_t count, body.Count("sequence count"));
  if (count > options.max_size) {
    return absl::FailedPreconditionError(
        absl::StrCat(source, ": the checkpoint holds ", count,
                     " sequences, more than the table's max_size (", options.max_size, ")"));
  }
  const size_t floats = static_cast<size_t>(options.spec.length) * options.spec.width;
  const size_t min_item_bytes = 8 + 4 + 4 * floats;
  if (static_cast<uint64_t>(count) > body.remaining() / min_item_bytes) {
    return body.Error(count_at,
                      absl::StrCat("sequence count ", count, " needs at least ", min_item_bytes,
                                   " bytes each, only ", body.remaining(), " bytes follow"));
  }
  if (snap.inserts < count) {
    return body.Error(count_at, absl::StrCat("inserts (", snap.inserts,
                                             ") is less than the sequence count (", count, ")"));
  }
  snap.items.reserve(static_cast<size_t>(count));
  uint64_t previous_key = 0;
  for (int64_t i = 0; i < count; ++i) {
    const std::string what = absl::StrCat("sequence ", i);
    auto item = std::make_shared<Sequence>();
    const size_t key_at = body.offset();
    ASSIGN_OR_RETURN(item->key, body.U64(absl::StrCat(what, " key")));
    if (item->key <= previous_key || item->key >= snap.next_key) {
      return body.Error(key_at, absl::StrCat(what, ": key ", item->key,
                                             " is not in increasing order below next key ",
                                             snap.next_key, " (previous ", previous_key, ")"));
    }
    previous_key = item->key;
    const size_t source_at = body.offset();
    ASSIGN_OR_RETURN(const uint32_t source_bytes, body.U32(absl::StrCat(what, " source size")));
    if (source_bytes > kMaxSourceBytes) {
      return body.Error(source_at, absl::StrCat(what, ": source size ", source_bytes,
                                                " exceeds the limit of ", kMaxSourceBytes));
    }
    ASSIGN_OR_RETURN(absl::string_view src,
                     body.Bytes(source_bytes, absl::StrCat(what, " source")));
    item->source = std::string(src);
    item->length = options.spec.length;
    item->width = options.spec.width;
    const size_t data_at = body.offset();
    ASSIGN_OR_RETURN(absl::string_view data, body.Bytes(4 * floats, absl::StrCat(what, " data")));
    item->data.resize(floats);
    for (size_t j = 0; j < floats; ++j) {
      uint32_t bits = 0;
      for (int b = 0; b < 4; ++b)
        bits |= static_cast<uint32_t>(static_cast<unsigned char>(data[4 * j + b])) << (8 * b);
      item->data[j] = std::bit_cast<float>(bits);
    }
    absl::Status valid = ValidateSequence(*item, options.spec);
    if (!valid.ok()) return body.Error(data_at, absl::StrCat(what, ": ", valid.message()));
    snap.items.push_back(std::move(item));
  }
  if (body.remaining() != 0) {
    return body.Error(body.offset(),
                      absl::StrCat(body.remaining(), " unexpected bytes before the checksum"));
  }
  return snap;
}

}  // namespace

absl::Status TableOptions::Validate() const {
  if (max_size < 1) {
    return absl::InvalidArgumentError(absl::StrCat("max_size (", max_size, ") has to be >= 1"));
  }
  RETURN_IF_ERROR(spec.Validate());
  absl::Status limiter = rate_limiter.Validate();
  if (!limiter.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("rate_limiter.", limiter.message()));
  }
  if (rate_limiter.min_size_to_sample > max_size) {
    return absl::InvalidArgumentError(
        absl::StrCat("rate_limiter.min_size_to_sample (", rate_limiter.min_size_to_sample,
                     ") has to be <= max_size (", max_size, "), or sampling never starts"));
  }
  return absl::OkStatus();
}

Table::Table(const TableOptions& options)
    : options_(options), rate_limiter_(options.rate_limiter), rng_(options.seed) {}

Table::~Table() { Close(); }

absl::StatusOr<std::unique_ptr<Table>> Table::Create(const TableOptions& options) {
  RETURN_IF_ERROR(options.Validate());
  return std::unique_ptr<Table>(new Table(options));
}

absl::StatusOr<std::unique_ptr<Table>> Table::Load(const std::string& path,
                                                   const TableOptions& options) {
  RETURN_IF_ERROR(options.Validate());
  ASSIGN_OR_RETURN(const std::string bytes, ReadFileToString(path, "replay checkpoint"));
  ASSIGN_OR_RETURN(Snapshot snap, Parse(bytes, path, options));
  std::unique_ptr<Table> table(new Table(options));
  {
    std::lock_guard<std::mutex> lock(table->mu_);
    for (auto& item : snap.items) {
      const uint64_t key = item->key;
      table->sampler_.Insert(key).IgnoreError();  // keys are unique: checked by Parse
      table->remover_.Insert(key).IgnoreError();
      table->items_.emplace(key, std::move(item));
    }
    table->rate_limiter_.Restore(snap.inserts, snap.samples);
    table->next_key_ = snap.next_key;
    table->evictions_ = snap.evictions;
  }
  return table;
}

template <typename Predicate>
bool Table::WaitFor(std::unique_lock<std::mutex>& lock, std::condition_variable& cv,
                    absl::Duration timeout, Predicate ready) {
  // Beyond a century is "for ever" (and would overflow the clock's representation).
  if (timeout >= absl::Hours(24 * 365 * 100)) {
    cv.wait(lock, ready);
    return true;
  }
  const auto deadline = std::chrono::steady_clock::now() +
                        absl::ToChronoNanoseconds(std::max(timeout, absl::ZeroDuration()));
  return cv.wait_until(lock, deadline, ready);
}

absl::Status Table::Insert(Sequence sequence, absl::Duration timeout) {
  return InsertImpl(std::move(sequence), timeout, /*wait=*/true);
}

absl::Status Table::TryInsert(Sequence sequence) {
  return InsertImpl(std::move(sequence), absl::ZeroDuration(), /*wait=*/false);
}

absl::Status Table::InsertUnlimited(Sequence sequence) {
  return InsertImpl(std::move(sequence), absl::ZeroDuration(), /*wait=*/false, /*limit=*/false);
}

absl::StatusOr<std::vector<Sequence>> Table::Sample(int n, absl::Duration timeout) {
  return SampleImpl(n, timeout, /*wait=*/true);
}

absl::StatusOr<std::vector<Sequence>> Table::TrySample(int n) {
  return SampleImpl(n, absl::ZeroDuration(), /*wait=*/false);
}

absl::Status Table::InsertImpl(Sequence sequence, absl::Duration timeout, bool wait, bool limit) {
  RETURN_IF_ERROR(ValidateSequence(sequence, options_.spec));
  auto item = std::make_shared<Sequence>(std::move(sequence));
  std::unique_lock<std::mutex> lock(mu_);
  if (closed_) return absl::FailedPreconditionError("insert into a closed replay table");
  auto can_insert = [this, limit]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    return !limit || closed_ || rate_limiter_.CanInsert(static_cast<int64_t>(items_.size()), 1);
  };
  if (!can_insert()) {
    if (!wait) {
      return absl::ResourceExhaustedError(
          absl::StrCat("the rate limiter blocks inserts (inserts ", rate_limiter_.inserts(),
                       ", samples ", rate_limiter_.samples(), ", size ", items_.size(), ")"));
    }
    ++waiting_inserters_;
    const bool ready = WaitFor(lock, insert_allowed_, timeout, can_insert);
    --waiting_inserters_;
    if (closed_) return absl::CancelledError("the replay table was closed during an insert");
    if (!ready) {
      return absl::DeadlineExceededError(
          absl::StrCat("the rate limiter blocked the insert for ", absl::FormatDuration(timeout),
                       " (inserts ", rate_limiter_.inserts(), ", samples ", rate_limiter_.samples(),
                       ", size ", items_.size(), ")"));
    }
  }
  StoreLocked(std::move(item));
  sample_allowed_.notify_all();
  return absl::OkStatus();
}

void Table::StoreLocked(std::shared_ptr<Sequence> item) {
  if (static_cast<int64_t>(items_.size()) >= options_.max_size) {
    absl::StatusOr<uint64_t> oldest = remover_.Sample(&rng_);  // FIFO: rng unused
    if (oldest.ok()) {
      remover_.Delete(*oldest).IgnoreError();
      sampler_.Delete(*oldest).IgnoreError();
      items_.erase(*oldest);
      ++evictions_;
    }
  }
  const uint64_t key = next_key_++;
  item->key = key;
  sampler_.Insert(key).IgnoreError();  // fresh key: cannot exist
  remover_.Insert(key).IgnoreError();
  items_.emplace(key, std::move(item));
  rate_limiter_.RecordInsert(1);
}

absl::StatusOr<std::vector<Sequence>> Table::SampleImpl(int n, absl::Duration timeout, bool wait) {
  std::vector<std::shared_ptr<const Sequence>> picked;
  {
    std::unique_lock<std::mutex> lock(mu_);
    RETURN_IF_ERROR(rate_limiter_.CheckSampleBatch(n));
    if (closed_) return absl::FailedPreconditionError("sample from a closed replay table");
    auto can_sample = [this, n]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
      return closed_ || rate_limiter_.CanSample(static_cast<int64_t>(items_.size()), n);
    };
    if (!can_sample()) {
      if (!wait) {
        return absl::ResourceExhaustedError(absl::StrCat(
            "the rate limiter blocks sampling ", n, " (inserts ", rate_limiter_.inserts(),
            ", samples ", rate_limiter_.samples(), ", size ", items_.size(), ")"));
      }
      ++waiting_samplers_;
      const bool ready = WaitFor(lock, sample_allowed_, timeout, can_sample);
      --waiting_samplers_;
      if (closed_) return absl::CancelledError("the replay table was closed during a sample");
      if (!ready) {
        return absl::DeadlineExceededError(
            absl::StrCat("the rate limiter blocked sampling ", n, " for ",
                         absl::FormatDuration(timeout), " (inserts ", rate_limiter_.inserts(),
                         ", samples ", rate_limiter_.samples(), ", size ", items_.size(), ")"));
      }
    }
    picked.reserve(static_cast<size_t>(n));
    for (int i = 0; i < n; ++i) {
      ASSIGN_OR_RETURN(const uint64_t key, sampler_.Sample(&rng_));
      picked.push_back(items_.at(key));
    }
    rate_limiter_.RecordSample(n);
    insert_allowed_.notify_all();
  }
  // Copy outside the lock; the shared pointers keep evicted sequences alive.
  std::vector<Sequence> out;
  out.reserve(picked.size());
  for (const auto& item : picked) out.push_back(*item);
  return out;
}

void Table::Close() {
  std::unique_lock<std::mutex> lock(mu_);
  closed_ = true;
  insert_allowed_.notify_all();
  sample_allowed_.notify_all();
}

int64_t Table::size() const {
  std::unique_lock<std::mutex> lock(mu_);
  return static_cast<int64_t>(items_.size());
}

int64_t Table::inserts() const {
  std::unique_lock<std::mutex> lock(mu_);
  return rate_limiter_.inserts();
}

int64_t Table::samples() const {
  std::unique_lock<std::mutex> lock(mu_);
  return rate_limiter_.samples();
}

TableInfo Table::Info() const {
  std::unique_lock<std::mutex> lock(mu_);
  TableInfo info;
  info.size = static_cast<int64_t>(items_.size());
  info.max_size = options_.max_size;
  info.inserts = rate_limiter_.inserts();
  info.samples = rate_limiter_.samples();
  info.evictions = evictions_;
  info.waiting_inserters = waiting_inserters_;
  info.waiting_samplers = waiting_samplers_;
  info.closed = closed_;
  return info;
}

absl::Status Table::Save(const std::string& path) const {
  Snapshot snap;
  {
    std::unique_lock<std::mutex> lock(mu_);
    snap.spec = options_.spec;
    snap.inserts = rate_limiter_.inserts();
    snap.samples = rate_limiter_.samples();
    snap.evictions = evictions_;
    snap.next_key = next_key_;
    snap.items.reserve(items_.size());
    for (const auto& [key, item] : items_) snap.items.push_back(item);
  }
  return WriteFileAtomically(path, Serialize(snap));
}

}  // namespace rpl::replay
