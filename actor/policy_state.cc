#include "actor/policy_state.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "common/atomic_file.h"
#include "common/sha256.h"

namespace rpl::actor {
namespace {

namespace fs = std::filesystem;

constexpr char kMagic[] = "rpl-actor-policy-state 1";
constexpr int kHeaderLines = 6;

bool IsHex64(const std::string& s) {
  if (s.size() != 64) return false;
  for (char c : s) {
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
  }
  return true;
}

// "KEY VALUE" → VALUE, or nullopt.
std::optional<std::string> Field(const std::string& line, const std::string& key) {
  if (line.size() <= key.size() + 1 || line.compare(0, key.size(), key) != 0 ||
      line[key.size()] != ' ') {
    return std::nullopt;
  }
  return line.substr(key.size() + 1);
}

// fsync of a directory, so that a rename in it survives a power cut.
absl::Status SyncDirectory(const std::string& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) {
    return absl::InternalError(absl::StrCat(dir, ": cannot open: ", std::strerror(errno)));
  }
  const int rc = ::fsync(fd);
  const int err = errno;
  ::close(fd);
  if (rc != 0)
    return absl::InternalError(absl::StrCat(dir, ": fsync failed: ", std::strerror(err)));
  return absl::OkStatus();
}

}  // namespace

std::string PolicyStatePath(const std::string& state_dir) {
  return (fs::path(state_dir) / kPolicyStateFileName).string();
}

absl::Status PrepareStateDir(const std::string& state_dir) {
  std::error_code ec;
  if (fs::exists(state_dir, ec) && !fs::is_directory(state_dir, ec)) {
    return absl::FailedPreconditionError(
        absl::StrCat("state_dir ", state_dir, ": exists and is not a directory"));
  }
  fs::create_directories(state_dir, ec);
  if (ec) {
    return absl::FailedPreconditionError(
        absl::StrCat("state_dir ", state_dir, ": cannot create: ", ec.message()));
  }
  if (::access(state_dir.c_str(), W_OK | X_OK) != 0) {
    return absl::FailedPreconditionError(
        absl::StrCat("state_dir ", state_dir, ": not writable: ", std::strerror(errno)));
  }
  // WriteFileAtomically's temporary files ("applied_policy.state.tmp.PID") of a killed writer.
  const std::string tmp_prefix = absl::StrCat(kPolicyStateFileName, ".tmp.");
  for (const fs::directory_entry& e : fs::directory_iterator(state_dir, ec)) {
    if (e.path().filename().string().rfind(tmp_prefix, 0) == 0) fs::remove(e.path(), ec);
  }
  return absl::OkStatus();
}

absl::Status SavePolicyState(const std::string& state_dir, const rpl::v1::PolicyVersion& message) {
  const std::string path = PolicyStatePath(state_dir);
  if (message.version() == 0 || message.weights().empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": refusing to record a version without a number or weights"));
  }
  std::string body;
  if (!message.SerializeToString(&body)) {
    return absl::InternalError(
        absl::StrCat(path, ": cannot serialize policy version ", message.version()));
  }
  const std::string header = absl::StrCat(
      kMagic, "\nversion ", message.version(), "\nweights_sha256 ", message.weights_sha256(),
      "\nmessage_bytes ", body.size(), "\nmessage_sha256 ", Sha256Hex(body), "\n");
  const std::string file = absl::StrCat(header, "header_sha256 ", Sha256Hex(header), "\n", body);
  if (absl::Status s = WriteFileAtomically(path, file); !s.ok()) return s;
  return SyncDirectory(state_dir);
}

StoredPolicyState LoadPolicyState(const std::string& state_dir) {
  StoredPolicyState out;
  const std::string path = PolicyStatePath(state_dir);
  std::error_code ec;
  if (!fs::exists(path, ec)) return out;
  out.found = true;
  auto damaged = [&](const std::string& what) {
    out.problem = absl::DataLossError(absl::StrCat(path, ": ", what));
    return out;
  };
  std::string bytes;
  {
    std::ifstream in(path, std::ios::binary);
    if (!in) return damaged(absl::StrCat("cannot open: ", std::strerror(errno)));
    std::ostringstream s;
    s << in.rdbuf();
    if (in.bad()) return damaged("read error");
    bytes = s.str();
  }
  // The six header lines.
  std::vector<std::string> lines;
  size_t at = 0;
  while (static_cast<int>(lines.size()) < kHeaderLines) {
    const size_t nl = bytes.find('\n', at);
    if (nl == std::string::npos || nl - at > 200) {
      return damaged(absl::StrCat("not a policy state file (header line ", lines.size() + 1,
                                  " is missing or damaged)"));
    }
    lines.push_back(bytes.substr(at, nl - at));
    at = nl + 1;
  }
  if (lines[0] != kMagic) {
    return damaged(absl::StrCat("not a policy state file (first line '", lines[0], "', expected '",
                                kMagic, "')"));
  }
  const std::optional<std::string> header_sha = Field(lines[5], "header_sha256");
  size_t header_end = 0;  // the five lines the digest covers, their '\n' included
  for (int i = 0; i < kHeaderLines - 1; ++i) header_end += lines[i].size() + 1;
  if (!header_sha || Sha256Hex(absl::string_view(bytes).substr(0, header_end)) != *header_sha) {
    return damaged(
        "the header is damaged (its header_sha256 does not match): the applied "
        "version number is unknown");
  }
  const std::optional<std::string> version = Field(lines[1], "version");
  const std::optional<std::string> weights_sha = Field(lines[2], "weights_sha256");
  const std::optional<std::string> size = Field(lines[3], "message_bytes");
  const std::optional<std::string> message_sha = Field(lines[4], "message_sha256");
  uint64_t v = 0, n = 0;
  if (!version || !absl::SimpleAtoi(*version, &v) || v == 0 || !weights_sha ||
      !IsHex64(*weights_sha) || !size || !absl::SimpleAtoi(*size, &n) || !message_sha ||
      !IsHex64(*message_sha)) {
    return damaged("the header's fields are malformed");
  }
  out.header_ok = true;
  out.version = v;
  out.weights_sha256 = *weights_sha;
  const absl::string_view body = absl::string_view(bytes).substr(at);
  if (body.size() != n) {
    return damaged(absl::StrCat(body.size() < n ? "truncated" : "trailing bytes",
                                ": the header says ", n, " message bytes, the file holds ",
                                body.size(), " (policy version ", v, ")"));
  }
  if (Sha256Hex(body) != *message_sha) {
    return damaged(absl::StrCat("the stored message of policy version ", v,
                                " is damaged (message_sha256 mismatch)"));
  }
  rpl::v1::PolicyVersion m;
  if (!m.ParseFromArray(body.data(), static_cast<int>(body.size()))) {
    return damaged(absl::StrCat("the stored message of policy version ", v, " does not parse"));
  }
  if (m.version() != v || m.weights_sha256() != *weights_sha) {
    return damaged(absl::StrCat("the header says version ", v, " sha256 ", *weights_sha,
                                ", the stored message holds version ", m.version(), " sha256 ",
                                m.weights_sha256()));
  }
  out.message = std::move(m);
  return out;
}

}  // namespace rpl::actor
