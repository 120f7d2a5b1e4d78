#include "common/find_binary.h"

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <system_error>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace rpl {

absl::StatusOr<std::string> FindBinary(const std::string& name, const std::string& component,
                                       const std::string& bin_dir) {
  namespace fs = std::filesystem;
  std::vector<fs::path> candidates;
  if (!bin_dir.empty()) candidates.push_back(fs::path(bin_dir) / name);
  if (const char* env = std::getenv("RPL_BIN_DIR")) candidates.push_back(fs::path(env) / name);
  std::error_code ec;
  const fs::path self = fs::read_symlink("/proc/self/exe", ec).parent_path();
  if (!ec) {
    candidates.push_back(self / name);
    candidates.push_back(self.parent_path() / component / name);
  }
  for (const fs::path& p : candidates) {
    if (access(p.c_str(), X_OK) == 0) return p.string();
  }
  std::vector<std::string> tried;
  for (const auto& p : candidates) tried.push_back(p.string());
  return absl::NotFoundError(absl::StrCat(name, " not found (tried ", absl::StrJoin(tried, ", "),
                                          "); build it or set RPL_BIN_DIR"));
}

}  // namespace rpl
