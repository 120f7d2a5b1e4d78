// Helpers shared by the libFuzzer targets of this folder (docs/fuzzing.md).
#ifndef RPL_FUZZ_FUZZ_UTIL_H_
#define RPL_FUZZ_FUZZ_UTIL_H_

#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>

namespace rpl::fuzz {

// A directory of this process's own ($TMPDIR or /tmp, then rpl_fuzz_PID), created on first
// use: the file-reading decoders get their input written there.
inline const std::string& ScratchDir() {
  static const std::string dir = [] {
    const char* tmp = std::getenv("TMPDIR");
    std::filesystem::path d = std::filesystem::path(tmp != nullptr && *tmp ? tmp : "/tmp") /
                              ("rpl_fuzz_" + std::to_string(getpid()));
    std::filesystem::create_directories(d);
    // Removed at a normal exit (a crash leaves it, beside the input that caused it).
    static const std::string to_remove = d.string();
    std::atexit([] {
      std::error_code ec;
      std::filesystem::remove_all(to_remove, ec);
    });
    return d.string();
  }();
  return dir;
}

// Writes `bytes` to ScratchDir()/name (replacing it) and returns the path.
inline std::string WriteScratch(const std::string& name, std::string_view bytes) {
  std::string path = ScratchDir() + "/" + name;
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  out.close();
  if (!out) {
    std::fprintf(stderr, "fuzz: cannot write %s\n", path.c_str());
    std::abort();
  }
  return path;
}

// Splits `input` at the first line that is exactly `marker` (e.g. "--- full_load.csv ---"):
// what comes before it and what comes after. Without the marker, `second` is `fallback`.
struct Parts {
  std::string_view first, second;
  bool split = false;
};
inline Parts SplitAtMarker(std::string_view input, std::string_view marker) {
  const std::string line = "\n" + std::string(marker) + "\n";
  const size_t at = input.find(line);
  if (at == std::string_view::npos) return {input, {}, false};
  return {input.substr(0, at + 1), input.substr(at + line.size()), true};
}

// The path of a shipped data file (data/ of the source tree).
inline std::string DataFile(const std::string& relative) {
  return std::string(RPL_SOURCE_DIR) + "/data/" + relative;
}

// Reads a whole file, or aborts (a missing seed file is a broken build, not a finding).
inline std::string ReadFileOrDie(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    std::fprintf(stderr, "fuzz: cannot read %s\n", path.c_str());
    std::abort();
  }
  return std::string(std::istreambuf_iterator<char>(in), {});
}

// With RPL_FUZZ_VERBOSE=1 in the environment, prints why an input was rejected (to see what
// a seed reaches: `RPL_FUZZ_VERBOSE=1 build-fuzz/fuzz/fuzz_NAME fuzz/corpus/NAME/*`).
inline void Explain(std::string_view why) {
  static const bool verbose = std::getenv("RPL_FUZZ_VERBOSE") != nullptr;
  if (verbose) std::fprintf(stderr, "fuzz: rejected: %.*s\n", static_cast<int>(why.size()), why.data());
}

// Aborts with `what` when `ok` is false: a broken invariant of a decoder (libFuzzer reports it
// as a crash and keeps the input).
inline void Check(bool ok, const char* what) {
  if (!ok) {
    std::fprintf(stderr, "fuzz: invariant broken: %s\n", what);
    std::abort();
  }
}

// `bytes` with its last 8 bytes replaced by the little-endian FNV-1a 64 of the bytes before
// them: the trailer of the weight, replay checkpoint and learner state formats. Targets decode
// an input as it is and, again, with its checksum made right, so that mutations get past the
// checksum to the content checks behind it. Inputs of fewer than 8 bytes are returned as is.
inline std::string WithFixedChecksum(std::string_view bytes) {
  std::string out(bytes);
  if (out.size() < 8) return out;
  uint64_t h = 14695981039346656037ull;
  for (size_t i = 0; i < out.size() - 8; ++i) {
    h ^= static_cast<unsigned char>(out[i]);
    h *= 1099511628211ull;
  }
  for (int i = 0; i < 8; ++i) out[out.size() - 8 + i] = static_cast<char>((h >> (8 * i)) & 0xff);
  return out;
}

}  // namespace rpl::fuzz

#endif  // RPL_FUZZ_FUZZ_UTIL_H_
