#include "common/atomic_dir.h"

#include <fcntl.h>
#include <stdio.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <system_error>

#include "absl/strings/str_cat.h"

namespace rpl {
namespace {

namespace fs = std::filesystem;

std::string Trimmed(const std::string& dir) {
  std::string d = dir;
  while (d.size() > 1 && d.back() == '/') d.pop_back();
  return d;
}

std::string ParentOf(const std::string& dir) {
  const fs::path p = fs::path(dir).parent_path();
  return p.empty() ? std::string(".") : p.string();
}

absl::Status Errno(const std::string& path, const char* what, int err) {
  return absl::InternalError(absl::StrCat(path, ": ", what, ": ", std::strerror(err)));
}

// fsync of a file or directory by path.
absl::Status SyncPath(const std::string& path, bool directory) {
  const int fd = ::open(path.c_str(), (directory ? O_RDONLY | O_DIRECTORY : O_RDONLY) | O_CLOEXEC);
  if (fd < 0) return Errno(path, "cannot open to fsync", errno);
  if (::fsync(fd) != 0) {
    const int err = errno;
    ::close(fd);
    return Errno(path, "fsync failed", err);
  }
  ::close(fd);
  return absl::OkStatus();
}

// Every regular file under `dir` (recursively), then every directory, `dir` last.
absl::Status SyncTree(const std::string& dir) {
  std::error_code ec;
  for (fs::recursive_directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    const bool is_dir = it->is_directory(ec);
    if (ec) break;
    if (!is_dir && !it->is_regular_file(ec)) continue;
    if (absl::Status s = SyncPath(it->path().string(), is_dir); !s.ok()) return s;
  }
  if (ec) return absl::InternalError(absl::StrCat(dir, ": cannot list: ", ec.message()));
  return SyncPath(dir, true);
}

absl::Status RemoveTree(const std::string& path) {
  std::error_code ec;
  fs::remove_all(path, ec);
  if (ec) return absl::InternalError(absl::StrCat(path, ": cannot remove: ", ec.message()));
  return absl::OkStatus();
}

}  // namespace

std::string StagingDirectory(const std::string& dir) { return Trimmed(dir) + ".next"; }

absl::Status ReplaceDirectoryAtomically(
    const std::string& dir_in, const std::function<absl::Status(const std::string&)>& write,
    const ReplaceDirectoryOptions& options) {
  const std::string dir = Trimmed(dir_in);
  const std::string next = StagingDirectory(dir);
  const std::string old = dir + ".old";
  const std::string parent = ParentOf(dir);
  auto step = [&](ReplaceStep s) {
    if (options.after_step) options.after_step(s);
  };
  auto fail = [&](absl::Status s) {
    std::error_code ec;
    fs::remove_all(next, ec);
    return s;
  };

  if (absl::Status s = RemoveTree(next); !s.ok()) return s;
  std::error_code ec;
  fs::create_directories(next, ec);
  if (ec) return fail(absl::InternalError(absl::StrCat(next, ": cannot create: ", ec.message())));
  step(ReplaceStep::kStagingCreated);
  if (absl::Status s = write(next); !s.ok()) return fail(s);
  step(ReplaceStep::kStagingWritten);
  if (absl::Status s = SyncTree(next); !s.ok()) return fail(s);
  step(ReplaceStep::kStagingSynced);

  const bool exists = fs::is_directory(dir, ec);
  if (!exists) {
    if (::rename(next.c_str(), dir.c_str()) != 0) {
      return fail(Errno(dir, "cannot rename the new set into place", errno));
    }
  } else {
    bool exchanged = false;
    if (!options.no_exchange) {
      if (::renameat2(AT_FDCWD, next.c_str(), AT_FDCWD, dir.c_str(), RENAME_EXCHANGE) == 0) {
        exchanged = true;
      } else if (errno != EINVAL && errno != ENOSYS) {
        return fail(Errno(dir, "cannot exchange with the new set (renameat2)", errno));
      }
    }
    if (!exchanged) {
      // No exchange on this file system: DIR.old holds the old set while DIR is missing.
      if (absl::Status s = RemoveTree(old); !s.ok()) return fail(s);
      if (::rename(dir.c_str(), old.c_str()) != 0) {
        return fail(Errno(dir, "cannot rename to .old", errno));
      }
      if (::rename(next.c_str(), dir.c_str()) != 0) {
        const int err = errno;
        ::rename(old.c_str(), dir.c_str());
        return fail(Errno(dir, "cannot rename the new set into place", err));
      }
    }
  }
  if (absl::Status s = SyncPath(parent, true); !s.ok()) return s;
  step(ReplaceStep::kSwapped);
  if (absl::Status s = RemoveTree(next); !s.ok()) return s;
  if (absl::Status s = RemoveTree(old); !s.ok()) return s;
  if (absl::Status s = SyncPath(parent, true); !s.ok()) return s;
  step(ReplaceStep::kOldRemoved);
  return absl::OkStatus();
}

absl::StatusOr<std::string> RecoverDirectory(const std::string& dir_in) {
  const std::string dir = Trimmed(dir_in);
  const std::string next = StagingDirectory(dir);
  const std::string old = dir + ".old";
  std::string done;
  std::error_code ec;
  if (fs::exists(next, ec)) {
    if (absl::Status s = RemoveTree(next); !s.ok()) return s;
    done = absl::StrCat("removed ", next, " (left by an interrupted replacement)");
  }
  if (fs::exists(old, ec)) {
    if (!fs::exists(dir, ec)) {
      if (::rename(old.c_str(), dir.c_str()) != 0) {
        return Errno(old, "cannot rename back", errno);
      }
      absl::StrAppend(&done, done.empty() ? "" : "; ", "renamed ", old, " back to ", dir,
                      " (left by an interrupted replacement)");
    } else {
      if (absl::Status s = RemoveTree(old); !s.ok()) return s;
      absl::StrAppend(&done, done.empty() ? "" : "; ", "removed ", old,
                      " (left by an interrupted replacement)");
    }
  }
  if (!done.empty()) {
    if (absl::Status s = SyncPath(ParentOf(dir), true); !s.ok()) return s;
  }
  return done;
}

}  // namespace rpl
