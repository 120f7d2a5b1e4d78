#include "common/yaml_config.h"

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl {
namespace {

using ::testing::HasSubstr;

TEST(YamlConfigTest, ReadsNestedValuesAndKeepsDefaults) {
  auto doc = YamlDocument::LoadString("a: 1.5\nsub:\n  n: 3\n  names: [x, y]\n", "t.yaml");
  ASSERT_TRUE(doc.ok()) << doc.status();
  double a = 0, b = 7;
  int n = 0;
  std::vector<std::string> names;
  YamlSection root = doc->root();
  root.Read("a", &a);
  root.Read("b", &b);
  YamlSection sub = root.Section("sub");
  sub.Read("n", &n);
  sub.Read("names", &names);
  EXPECT_TRUE(doc->Finish().ok()) << doc->Finish();
  EXPECT_EQ(a, 1.5);
  EXPECT_EQ(b, 7);  // absent: unchanged
  EXPECT_EQ(n, 3);
  EXPECT_EQ(names, (std::vector<std::string>{"x", "y"}));
}

TEST(YamlConfigTest, UnknownKeyNamesDottedPathAndLine) {
  auto doc = YamlDocument::LoadString("sub:\n  n: 3\n  typo: 4\n", "t.yaml");
  ASSERT_TRUE(doc.ok());
  int n = 0;
  doc->root().Section("sub").Read("n", &n);
  absl::Status s = doc->Finish();
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.message(), "t.yaml:3: unknown key 'sub.typo'");
}

TEST(YamlConfigTest, WrongTypeNamesFieldAndLine) {
  auto doc = YamlDocument::LoadString("x: 1\nmass_kg: heavy\n", "t.yaml");
  ASSERT_TRUE(doc.ok());
  double m = 0, x = 0;
  doc->root().Read("x", &x);
  doc->root().Read("mass_kg", &m);
  absl::Status s = doc->Finish();
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.message(), "t.yaml:2: mass_kg: expected a number, got 'heavy'");
}

TEST(YamlConfigTest, IntegerFieldRejectsFraction) {
  auto doc = YamlDocument::LoadString("runs: 2.5\n", "t.yaml");
  ASSERT_TRUE(doc.ok());
  int runs = 0;
  doc->root().Read("runs", &runs);
  EXPECT_THAT(std::string(doc->Finish().message()), HasSubstr("runs: expected an integer"));
}

TEST(YamlConfigTest, SectionThatIsNotAMappingIsAnError) {
  auto doc = YamlDocument::LoadString("vehicle: 3\n", "t.yaml");
  ASSERT_TRUE(doc.ok());
  doc->root().Section("vehicle");
  EXPECT_THAT(std::string(doc->Finish().message()), HasSubstr("vehicle: expected a mapping"));
}

TEST(YamlConfigTest, SyntaxErrorNamesLine) {
  auto doc = YamlDocument::LoadString("a: 1\nb: [1, 2\n", "t.yaml");
  ASSERT_FALSE(doc.ok());
  EXPECT_THAT(std::string(doc.status().message()), HasSubstr("t.yaml:"));
}

TEST(YamlConfigTest, TopLevelMustBeAMapping) {
  auto doc = YamlDocument::LoadString("- 1\n- 2\n", "t.yaml");
  ASSERT_FALSE(doc.ok());
  EXPECT_THAT(std::string(doc.status().message()), HasSubstr("top level must be a mapping"));
}

TEST(YamlConfigTest, EmptyDocumentIsEmptyMapping) {
  auto doc = YamlDocument::LoadString("", "t.yaml");
  ASSERT_TRUE(doc.ok());
  EXPECT_TRUE(doc->Finish().ok());
}

TEST(YamlConfigTest, MissingFileIsNotFound) {
  EXPECT_TRUE(absl::IsNotFound(YamlDocument::LoadFile("/nonexistent.yaml").status()));
}

// The validation idiom: a Validate() message that starts with the dotted field is pointed at
// the field's line; an absent field gets the file; OK stays OK.
TEST(YamlConfigTest, AtFieldPointsAValidationMessageAtItsLine) {
  auto doc = YamlDocument::LoadString("a: 1\ndds:\n  domain_id: 231\n", "t.yaml");
  ASSERT_TRUE(doc.ok());
  YamlSection root = doc->root();
  EXPECT_TRUE(root.AtField(absl::OkStatus()).ok());
  absl::Status s = root.AtField(absl::InvalidArgumentError("dds.domain_id: 231 is outside 0..230"));
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(s.message(), "t.yaml:3: dds.domain_id: 231 is outside 0..230");
  EXPECT_EQ(
      root.AtField(absl::InvalidArgumentError("mpo.discount (2) is outside (0, 1]")).message(),
      "t.yaml: mpo.discount (2) is outside (0, 1]");
  EXPECT_EQ(root.AtField(absl::InvalidArgumentError("a: too big")).message(),
            "t.yaml:1: a: too big");
}

}  // namespace
}  // namespace rpl
