// Where the project's data files (drive cycles, engine map, gearboxes) are found.
#ifndef RPL_COMMON_DATA_DIR_H_
#define RPL_COMMON_DATA_DIR_H_

#include <string>

namespace rpl {

// The data directory: $RPL_DATA_DIR if set, else the source tree's data/ recorded at build
// time, else "data" (relative to the working directory).
std::string DataDir();

// Resolves a file name from a config or the command line: a path that exists as given is
// returned unchanged; otherwise, if it is relative, DataDir()/path is returned when that
// exists. Otherwise `path` is returned unchanged so that the caller's open fails naming it.
std::string ResolveDataPath(const std::string& path);

}  // namespace rpl

#endif  // RPL_COMMON_DATA_DIR_H_
