#include "common/atomic_file.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>

#include "absl/strings/str_cat.h"

namespace rpl {
namespace {

std::string DirectoryOf(const std::string& path) {
  const size_t slash = path.rfind('/');
  if (slash == std::string::npos) return ".";
  return slash == 0 ? "/" : path.substr(0, slash);
}

std::string Prefixed(absl::string_view what, const std::string& path) {
  return what.empty() ? path : absl::StrCat(what, " ", path);
}

}  // namespace

absl::Status WriteFileAtomically(const std::string& path, absl::string_view bytes, mode_t mode) {
  static std::atomic<uint64_t> counter{0};
  const std::string tmp = absl::StrCat(path, ".tmp.", ::getpid(), ".", counter++);
  auto fail = [&](absl::string_view step, int fd) {
    const int err = errno;
    if (fd >= 0) ::close(fd);
    ::unlink(tmp.c_str());
    return absl::InternalError(absl::StrCat(path, ": ", step, ": ", std::strerror(err)));
  };
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, mode);
  if (fd < 0) {
    const int err = errno;
    return absl::Status(
        err == ENOENT ? absl::StatusCode::kNotFound : absl::StatusCode::kInternal,
        absl::StrCat(path, ": cannot create temporary file ", tmp, ": ", std::strerror(err)));
  }
  // The umask narrows the mode open() gives; an old temporary file of the same name keeps its own.
  if (::fchmod(fd, mode) != 0) return fail("chmod", fd);
  const char* p = bytes.data();
  size_t left = bytes.size();
  while (left > 0) {
    const ssize_t n = ::write(fd, p, left);
    if (n < 0) {
      if (errno == EINTR) continue;
      return fail("write", fd);
    }
    p += n;
    left -= static_cast<size_t>(n);
  }
  if (::fsync(fd) != 0) return fail("fsync", fd);
  if (::close(fd) != 0) return fail("close", -1);
  if (::rename(tmp.c_str(), path.c_str()) != 0) return fail("rename", -1);
  // The rename is durable only once the directory is: without this a published version can
  // vanish on power loss and its number be reused.
  const std::string dir = DirectoryOf(path);
  const int dir_fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir_fd < 0) {
    return absl::InternalError(
        absl::StrCat(path, ": cannot open its directory to sync it: ", std::strerror(errno)));
  }
  // EINVAL: a file system that cannot sync directories (the rename is as durable as it gets).
  if (::fsync(dir_fd) != 0 && errno != EINVAL) {
    const int err = errno;
    ::close(dir_fd);
    return absl::InternalError(
        absl::StrCat(path, ": cannot sync its directory: ", std::strerror(err)));
  }
  ::close(dir_fd);
  return absl::OkStatus();
}

absl::StatusOr<std::string> ReadFileToString(const std::string& path, absl::string_view what) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    const int err = errno;
    if (err == ENOENT)
      return absl::NotFoundError(absl::StrCat(Prefixed(what, path), ": no such file"));
    if (err == EACCES) {
      return absl::PermissionDeniedError(
          absl::StrCat(Prefixed(what, path), ": cannot open: ", std::strerror(err)));
    }
    return absl::InternalError(
        absl::StrCat(Prefixed(what, path), ": cannot open: ", std::strerror(err)));
  }
  std::string out;
  struct stat st;
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    const bool dir = S_ISDIR(st.st_mode);
    ::close(fd);
    return absl::InvalidArgumentError(
        absl::StrCat(Prefixed(what, path),
                     dir ? ": is a directory, not a regular file" : ": not a regular file"));
  }
  if (st.st_size > 0) out.reserve(static_cast<size_t>(st.st_size));
  char buf[1 << 16];
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof(buf));
    if (n < 0) {
      if (errno == EINTR) continue;
      const int err = errno;
      ::close(fd);
      return absl::InternalError(
          absl::StrCat(Prefixed(what, path), ": cannot read: ", std::strerror(err)));
    }
    if (n == 0) break;
    out.append(buf, static_cast<size_t>(n));
  }
  ::close(fd);
  return out;
}

}  // namespace rpl
