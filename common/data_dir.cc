#include "common/data_dir.h"

#include <cstdlib>
#include <filesystem>

namespace rpl {

std::string DataDir() {
  if (const char* env = std::getenv("RPL_DATA_DIR"); env != nullptr && *env != '\0') return env;
#ifdef RPL_DEFAULT_DATA_DIR
  if (std::filesystem::is_directory(RPL_DEFAULT_DATA_DIR)) return RPL_DEFAULT_DATA_DIR;
#endif
  return "data";
}

std::string ResolveDataPath(const std::string& path) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (fs::exists(path, ec)) return path;
  fs::path p(path);
  if (p.is_relative()) {
    fs::path in_data = fs::path(DataDir()) / p;
    if (fs::exists(in_data, ec)) return in_data.string();
  }
  return path;
}

}  // namespace rpl
