#include "common/atomic_file.h"

#include <sys/stat.h>
#include <unistd.h>

#include <filesystem>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

class AtomicFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(::testing::TempDir()) / ("atomic_file_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string Path(const std::string& name) const { return (dir_ / name).string(); }
  fs::path dir_;
};

TEST_F(AtomicFileTest, WritesReplacesAndLeavesNoTemporaryFile) {
  const std::string p = Path("state.bin");
  ASSERT_TRUE(WriteFileAtomically(p, std::string("first\0bytes", 11)).ok());
  auto got = ReadFileToString(p);
  ASSERT_TRUE(got.ok()) << got.status();
  EXPECT_EQ(*got, std::string("first\0bytes", 11));
  ASSERT_TRUE(WriteFileAtomically(p, "second").ok());
  EXPECT_EQ(*ReadFileToString(p), "second");
  ASSERT_TRUE(WriteFileAtomically(p, "").ok());
  EXPECT_EQ(*ReadFileToString(p), "");
  int files = 0;
  for (const auto& e : fs::directory_iterator(dir_)) {
    EXPECT_EQ(e.path().filename(), "state.bin");
    ++files;
  }
  EXPECT_EQ(files, 1);
}

TEST_F(AtomicFileTest, TheModeIsTheOneAskedForWhateverTheUmask) {
  const mode_t old = ::umask(0077);
  ASSERT_TRUE(WriteFileAtomically(Path("cert.pem"), "c", 0644).ok());
  ::umask(old);
  ASSERT_TRUE(WriteFileAtomically(Path("key.pem"), "k", 0600).ok());
  struct stat st;
  ASSERT_EQ(::stat(Path("cert.pem").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0644u);
  ASSERT_EQ(::stat(Path("key.pem").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0600u);
}

TEST_F(AtomicFileTest, AMissingDirectoryIsNotFoundAndNamesTheFile) {
  const std::string p = Path("no/such/dir/file");
  absl::Status s = WriteFileAtomically(p, "x");
  EXPECT_EQ(s.code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(std::string(s.message()), HasSubstr(p));
}

TEST_F(AtomicFileTest, AFailedWriteKeepsTheOldContent) {
  const std::string p = Path("kept");
  ASSERT_TRUE(WriteFileAtomically(p, "old").ok());
  // A directory where the file's temporary name would go cannot be opened for writing; a
  // path whose directory is a file cannot be created at all.
  absl::Status s = WriteFileAtomically(Path("kept/inner"), "new");
  EXPECT_FALSE(s.ok());
  EXPECT_THAT(std::string(s.message()), HasSubstr("kept/inner"));
  EXPECT_EQ(*ReadFileToString(p), "old");
}

TEST_F(AtomicFileTest, ReadingNamesWhatIsMissingOrWrong) {
  auto missing = ReadFileToString(Path("absent.key"), "signing key");
  EXPECT_EQ(missing.status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(missing.status().message(), "signing key " + Path("absent.key") + ": no such file");
  auto dir = ReadFileToString(dir_.string());
  EXPECT_FALSE(dir.ok());
  EXPECT_THAT(std::string(dir.status().message()), HasSubstr("is a directory"));
  EXPECT_EQ(dir.status().code(), absl::StatusCode::kInvalidArgument);
  if (::geteuid() != 0) {  // root reads any file
    const std::string locked = Path("locked");
    ASSERT_TRUE(WriteFileAtomically(locked, "x", 0000).ok());
    EXPECT_EQ(ReadFileToString(locked).status().code(), absl::StatusCode::kPermissionDenied);
  }
}

}  // namespace
}  // namespace rpl
