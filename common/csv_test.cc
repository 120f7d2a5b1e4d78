#include "common/csv.h"

#include <filesystem>
#include <fstream>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl {
namespace {

using ::testing::HasSubstr;

std::string WriteFile(const std::string& name, const std::string& text) {
  std::string p = (std::filesystem::path(::testing::TempDir()) / ("csv_test_" + name)).string();
  std::ofstream(p) << text;
  return p;
}

TEST(CsvTest, ReadsHeaderAndRows) {
  std::string p = WriteFile("ok.csv", "a,b\n1,2.5\n3,-4e-1\r\n\n");
  auto t = ReadNumericCsv(p, {"a", "b"});
  ASSERT_TRUE(t.ok()) << t.status();
  ASSERT_EQ(t->rows.size(), 2u);
  EXPECT_DOUBLE_EQ(t->rows[1][1], -0.4);
  EXPECT_EQ(t->Column("b"), 1);
  EXPECT_EQ(t->Column("c"), -1);
}

TEST(CsvTest, BadNumberNamesFileLineAndColumn) {
  std::string p = WriteFile("bad.csv", "a,b\n1,2\n3,fast\n");
  auto t = ReadNumericCsv(p, {"a", "b"});
  ASSERT_FALSE(t.ok());
  EXPECT_THAT(std::string(t.status().message()), HasSubstr(p + ":3: column 'b' value 'fast'"));
}

TEST(CsvTest, WrongHeaderIsRejected) {
  std::string p = WriteFile("hdr.csv", "x,y\n1,2\n");
  auto t = ReadNumericCsv(p, {"a", "b"});
  ASSERT_FALSE(t.ok());
  EXPECT_THAT(std::string(t.status().message()), HasSubstr(":1: header is 'x,y', expected 'a,b'"));
}

TEST(CsvTest, WrongColumnCountNamesLine) {
  std::string p = WriteFile("cols.csv", "a,b\n1,2\n1,2,3\n");
  auto t = ReadNumericCsv(p, {"a", "b"});
  ASSERT_FALSE(t.ok());
  EXPECT_THAT(std::string(t.status().message()), HasSubstr(":3: expected 2 columns, got 3"));
}

TEST(CsvTest, BlankLineInsideDataIsAnError) {
  std::string p = WriteFile("blank.csv", "a\n1\n\n2\n");
  auto t = ReadNumericCsv(p, {"a"});
  ASSERT_FALSE(t.ok());
  EXPECT_THAT(std::string(t.status().message()), HasSubstr(":3: empty line"));
}

TEST(CsvTest, MissingFileIsNotFound) {
  auto t = ReadNumericCsv("/nonexistent/x.csv", {"a"});
  EXPECT_TRUE(absl::IsNotFound(t.status()));
}

TEST(CsvTest, HeaderOnlyIsAnError) {
  std::string p = WriteFile("empty.csv", "a,b\n");
  EXPECT_FALSE(ReadNumericCsv(p, {"a", "b"}).ok());
}

}  // namespace
}  // namespace rpl
