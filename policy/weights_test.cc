#include "policy/weights.h"

#include <bit>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl::policy {
namespace {

using ::testing::AllOf;
using ::testing::HasSubstr;
using ::testing::StartsWith;

// A fresh directory under the test temp dir, removed by the destructor.
class TempDir {
 public:
  TempDir() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    path_ = std::filesystem::path(::testing::TempDir()) /
            (std::string("rpl_") + info->test_suite_name() + "_" + info->name());
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~TempDir() { std::filesystem::remove_all(path_); }
  std::string File(const std::string& name) const { return (path_ / name).string(); }
  std::vector<std::string> List() const {
    std::vector<std::string> names;
    for (const auto& e : std::filesystem::directory_iterator(path_)) {
      names.push_back(e.path().filename().string());
    }
    return names;
  }

 private:
  std::filesystem::path path_;
};

WeightSet MakeWeights() {
  WeightSet w;
  w.version = 0x0123456789abcdefull;
  w.metadata = {{"config_sha", "abc123"}, {"observation", "speed,grade,gear"}, {"empty", ""}};
  auto actor = Mlp::Create({4, 8, 2}, {.activation = Activation::kElu, .seed = 1});
  auto critic = Mlp::Create({6, 8, 8, 1}, {.seed = 2});
  EXPECT_TRUE(actor.ok() && critic.ok());
  // Non-zero biases, so that they are covered too.
  std::vector<float> p = critic->Parameters();
  for (size_t i = 0; i < p.size(); ++i) p[i] += 0.001f * static_cast<float>(i);
  EXPECT_TRUE(critic->SetParameters(p).ok());
  w.networks.emplace("actor", *std::move(actor));
  w.networks.emplace("critic", *std::move(critic));
  return w;
}

std::string Serialize(const WeightSet& w) {
  auto bytes = SerializeWeights(w);
  EXPECT_TRUE(bytes.ok()) << bytes.status();
  return bytes.ok() ? *bytes : std::string();
}

std::vector<uint32_t> Bits(const Mlp& net) {
  std::vector<uint32_t> bits;
  for (float f : net.Parameters()) bits.push_back(std::bit_cast<uint32_t>(f));
  return bits;
}

void ExpectSameWeights(const WeightSet& a, const WeightSet& b) {
  EXPECT_EQ(a.version, b.version);
  EXPECT_EQ(a.metadata, b.metadata);
  ASSERT_EQ(a.networks.size(), b.networks.size());
  for (const auto& [name, net] : a.networks) {
    auto it = b.networks.find(name);
    ASSERT_NE(it, b.networks.end()) << name;
    EXPECT_EQ(it->second.layer_sizes(), net.layer_sizes()) << name;
    EXPECT_EQ(it->second.activation(), net.activation()) << name;
    EXPECT_EQ(Bits(it->second), Bits(net)) << name;
  }
}

// Little-endian builders for hand-made files that follow policy/README.md.
void U32(uint32_t x, std::string* s) {
  for (int i = 0; i < 4; ++i) s->push_back(static_cast<char>(x >> (8 * i)));
}
void U64(uint64_t x, std::string* s) {
  for (int i = 0; i < 8; ++i) s->push_back(static_cast<char>(x >> (8 * i)));
}
void Str(const std::string& x, std::string* s) {
  U32(static_cast<uint32_t>(x.size()), s);
  s->append(x);
}
std::string Header() {
  std::string s = "RPLW";
  U32(1, &s);  // format version
  U64(7, &s);  // policy version
  U32(0, &s);  // metadata count
  return s;
}
std::string WithChecksum(std::string s) {
  U64(Fnv1a64(s), &s);
  return s;
}
void WriteFile(const std::string& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary) << bytes;
}

TEST(WeightsTest, Fnv1a64MatchesTheReferenceVectors) {
  EXPECT_EQ(Fnv1a64(""), 0xcbf29ce484222325ull);
  EXPECT_EQ(Fnv1a64("a"), 0xaf63dc4c8601ec8cull);
  EXPECT_EQ(Fnv1a64("foobar"), 0x85944171f73967e8ull);
}

TEST(WeightsTest, SaveAndLoadRoundTripIsBitExact) {
  TempDir dir;
  const WeightSet w = MakeWeights();
  const std::string path = dir.File("policy.rplw");
  ASSERT_TRUE(SaveWeights(path, w).ok());
  auto loaded = LoadWeights(path);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  ExpectSameWeights(w, *loaded);
  // Serialising the loaded set reproduces the file byte for byte.
  std::ifstream in(path, std::ios::binary);
  const std::string file((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_EQ(Serialize(*loaded), file);
}

TEST(WeightsTest, ParsesFromInMemoryBytes) {
  const WeightSet w = MakeWeights();
  auto parsed = ParseWeights(Serialize(w));
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  ExpectSameWeights(w, *parsed);
  const Mlp& actor = parsed->networks.at("actor");
  const Mlp::Matrix x = Mlp::Matrix::Random(4, 3);
  EXPECT_EQ(actor.Predict(x), w.networks.at("actor").Predict(x));
}

TEST(WeightsTest, HandBuiltFileFollowingTheDocumentedLayoutParses) {
  std::string s = "RPLW";
  U32(1, &s);
  U64(42, &s);
  U32(1, &s);  // one metadata pair
  Str("k", &s);
  Str("v", &s);
  U32(1, &s);  // one network
  Str("actor", &s);
  U32(1, &s);  // elu
  U32(2, &s);  // two layer sizes: 1 -> 1
  U32(1, &s);
  U32(1, &s);
  U64(2, &s);  // W (1x1), b (1)
  U32(std::bit_cast<uint32_t>(2.0f), &s);
  U32(std::bit_cast<uint32_t>(-0.5f), &s);
  auto w = ParseWeights(WithChecksum(s));
  ASSERT_TRUE(w.ok()) << w.status();
  EXPECT_EQ(w->version, 42u);
  EXPECT_EQ(w->metadata.at("k"), "v");
  const Mlp& net = w->networks.at("actor");
  EXPECT_EQ(net.activation(), Activation::kElu);
  EXPECT_EQ(net.Parameters(), (std::vector<float>{2.0f, -0.5f}));
  EXPECT_EQ(Serialize(*w), WithChecksum(s));
}

TEST(WeightsTest, AtomicSaveLeavesNoTemporaryFileBehind) {
  TempDir dir;
  const std::string path = dir.File("policy.rplw");
  WeightSet w = MakeWeights();
  ASSERT_TRUE(SaveWeights(path, w).ok());
  w.version = 8;
  ASSERT_TRUE(SaveWeights(path, w).ok());  // replaces the existing file
  EXPECT_EQ(dir.List(), (std::vector<std::string>{"policy.rplw"}));
  auto loaded = LoadWeights(path);
  ASSERT_TRUE(loaded.ok());
  EXPECT_EQ(loaded->version, 8u);
}

TEST(WeightsTest, FailedSaveLeavesTheExistingFileAndNoTemporaryFile) {
  TempDir dir;
  const std::string path = dir.File("policy.rplw");
  ASSERT_TRUE(SaveWeights(path, MakeWeights()).ok());
  WeightSet bad = MakeWeights();
  std::vector<float> p = bad.networks.at("actor").Parameters();
  p[3] = std::numeric_limits<float>::infinity();
  ASSERT_TRUE(bad.networks.at("actor").SetParameters(p).ok());
  absl::Status s = SaveWeights(path, bad);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(s.message()),
              AllOf(StartsWith(path), HasSubstr("'actor': parameter 3 is not finite")));
  EXPECT_EQ(dir.List(), (std::vector<std::string>{"policy.rplw"}));
  EXPECT_TRUE(LoadWeights(path).ok());
}

TEST(WeightsTest, SaveIntoAMissingDirectoryFailsNamingThePath) {
  TempDir dir;
  const std::string path = dir.File("no/such/dir/policy.rplw");
  absl::Status s = SaveWeights(path, MakeWeights());
  EXPECT_FALSE(s.ok());
  EXPECT_THAT(s.message(), HasSubstr(path));
  EXPECT_TRUE(dir.List().empty());
}

TEST(WeightsTest, MissingFileIsNotFound) {
  TempDir dir;
  auto w = LoadWeights(dir.File("absent.rplw"));
  EXPECT_EQ(w.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(w.status().message(), HasSubstr("weights file " + dir.File("absent.rplw") + ": no such file"));
}

TEST(WeightsTest, ADirectoryIsNotAWeightsFile) {
  TempDir dir;
  std::filesystem::create_directory(dir.File("sub"));
  EXPECT_THAT(LoadWeights(dir.File("sub")).status().message(), HasSubstr("not a regular file"));
}

TEST(WeightsTest, WrongMagicIsNotAnRplWeightsFile) {
  TempDir dir;
  const std::string path = dir.File("model.onnx");
  std::string bytes = Serialize(MakeWeights());
  bytes[0] = 'X';
  WriteFile(path, bytes);
  auto w = LoadWeights(path);
  EXPECT_EQ(w.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_THAT(std::string(w.status().message()),
              AllOf(StartsWith(path), HasSubstr("not an rpl weights file")));
  EXPECT_THAT(ParseWeights("PK\x03\x04 a zip").status().message(),
              HasSubstr("not an rpl weights file"));
  EXPECT_THAT(ParseWeights("R").status().message(), HasSubstr("truncated"));
  EXPECT_THAT(ParseWeights("").status().message(), HasSubstr("truncated at byte 0"));
}

TEST(WeightsTest, UnsupportedFormatVersionIsReported) {
  std::string bytes = Serialize(MakeWeights());
  bytes[4] = 99;
  auto w = ParseWeights(bytes, "server");
  EXPECT_EQ(w.status().code(), absl::StatusCode::kUnimplemented);
  EXPECT_THAT(w.status().message(), HasSubstr("server: unsupported weights format version 99"));
}

TEST(WeightsTest, AFlippedByteIsAChecksumMismatch) {
  const std::string good = Serialize(MakeWeights());
  // In a parameter, in the policy version, in a metadata key, and in the checksum itself.
  for (size_t at : {good.size() - 20, size_t{9}, size_t{30}, good.size() - 1}) {
    std::string bad = good;
    bad[at] ^= 0x10;
    auto w = ParseWeights(bad);
    EXPECT_EQ(w.status().code(), absl::StatusCode::kDataLoss) << at;
    EXPECT_THAT(w.status().message(), HasSubstr("checksum mismatch")) << at;
  }
}

TEST(WeightsTest, TruncationIsReportedWithTheByteAndEntry) {
  const std::string good = Serialize(MakeWeights());
  // Cut inside the critic's parameters (the last network, sorted by name).
  auto w = ParseWeights(good.substr(0, good.size() - 40), "cut.rplw");
  EXPECT_EQ(w.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_THAT(std::string(w.status().message()),
              AllOf(StartsWith("cut.rplw: truncated at byte "), HasSubstr("network 1 'critic'"),
                    HasSubstr("parameters")));
  // Cut off the checksum.
  EXPECT_THAT(ParseWeights(good.substr(0, good.size() - 8)).status().message(),
              HasSubstr("for checksum"));
  // Every strict prefix is an error, none a crash.
  for (size_t n = 0; n < good.size(); ++n) {
    auto p = ParseWeights(good.substr(0, n));
    ASSERT_FALSE(p.ok()) << n;
    EXPECT_THAT(p.status().message(), HasSubstr("truncated")) << n;
  }
}

TEST(WeightsTest, TrailingBytesAreRejected) {
  EXPECT_THAT(ParseWeights(Serialize(MakeWeights()) + "xyz").status().message(),
              HasSubstr("3 unexpected trailing bytes"));
}

TEST(WeightsTest, AbsurdLayerSizesAreRejectedBeforeAllocating) {
  std::string s = Header();
  U32(1, &s);
  Str("huge", &s);
  U32(0, &s);
  U32(3, &s);
  U32(100000, &s);
  U32(100000, &s);
  U32(2, &s);
  U64(10000300002ull, &s);
  auto w = ParseWeights(WithChecksum(s));
  EXPECT_EQ(w.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_THAT(w.status().message(),
              AllOf(HasSubstr("network 0 'huge'"), HasSubstr("more than 100000000 parameters")));

  std::string zero = Header();
  U32(1, &zero);
  Str("z", &zero);
  U32(0, &zero);
  U32(2, &zero);
  U32(3, &zero);
  U32(0, &zero);
  EXPECT_THAT(ParseWeights(WithChecksum(zero)).status().message(), HasSubstr("layer size 1 (0)"));

  std::string layers = Header();
  U32(1, &layers);
  Str("deep", &layers);
  U32(0, &layers);
  U32(1000000, &layers);
  EXPECT_THAT(ParseWeights(WithChecksum(layers)).status().message(),
              HasSubstr("layer count 1000000 must be in [2, 64]"));
}

TEST(WeightsTest, MalformedEntriesNameWhatIsWrong) {
  std::string name = Header();
  U32(1, &name);
  U32(0xffffffffu, &name);  // name length
  EXPECT_THAT(ParseWeights(WithChecksum(name)).status().message(),
              HasSubstr("name length 4294967295 exceeds the limit of 1024 bytes"));

  std::string activation = Header();
  U32(1, &activation);
  Str("a", &activation);
  U32(7, &activation);
  EXPECT_THAT(ParseWeights(WithChecksum(activation)).status().message(),
              HasSubstr("unknown activation code 7"));

  std::string count = Header();
  U32(1, &count);
  Str("a", &count);
  U32(0, &count);
  U32(2, &count);
  U32(1, &count);
  U32(1, &count);
  U64(3, &count);
  EXPECT_THAT(ParseWeights(WithChecksum(count)).status().message(),
              HasSubstr("parameter count 3 does not match 2"));

  std::string nan = Header();
  U32(1, &nan);
  Str("a", &nan);
  U32(0, &nan);
  U32(2, &nan);
  U32(1, &nan);
  U32(1, &nan);
  U64(2, &nan);
  U32(0x7fc00000u, &nan);  // quiet NaN
  U32(0, &nan);
  EXPECT_THAT(ParseWeights(WithChecksum(nan)).status().message(),
              HasSubstr("parameter 0 is not finite"));

  std::string dup = "RPLW";
  U32(1, &dup);
  U64(1, &dup);
  U32(2, &dup);
  Str("k", &dup);
  Str("1", &dup);
  Str("k", &dup);
  Str("2", &dup);
  EXPECT_THAT(ParseWeights(WithChecksum(dup)).status().message(), HasSubstr("duplicate key"));
}

TEST(WeightsTest, ArbitraryBytesNeverCrash) {
  std::mt19937_64 rng(1);
  const std::string good = Serialize(MakeWeights());
  for (int trial = 0; trial < 2000; ++trial) {
    std::string bytes;
    if (trial % 2 == 0) {
      // Random garbage behind a valid magic and format version.
      bytes = good.substr(0, 8);
      const size_t n = rng() % 200;
      for (size_t i = 0; i < n; ++i) bytes.push_back(static_cast<char>(rng()));
    } else {
      // A valid file with a few random bytes changed and the checksum fixed up, so that the
      // parser sees the damage.
      bytes = good.substr(0, good.size() - 8);
      for (int k = 0; k < 3; ++k) bytes[8 + rng() % (bytes.size() - 8)] = static_cast<char>(rng());
      bytes = WithChecksum(bytes);
    }
    auto w = ParseWeights(bytes);
    if (!w.ok()) {
      EXPECT_FALSE(w.status().message().empty());
    }
  }
}

TEST(WeightsTest, AssignNetworkLoadsIntoAMatchingMlpAndRejectsAnotherShape) {
  const WeightSet w = MakeWeights();
  auto actor = Mlp::Create({4, 8, 2}, {.activation = Activation::kElu, .seed = 99});
  ASSERT_TRUE(actor.ok());
  ASSERT_TRUE(AssignNetwork(w, "actor", &*actor).ok());
  EXPECT_EQ(actor->Parameters(), w.networks.at("actor").Parameters());

  auto actor_d = MlpT<double>::Create({4, 8, 2}, {.activation = Activation::kElu});
  ASSERT_TRUE(actor_d.ok());
  ASSERT_TRUE(AssignNetwork(w, "actor", &*actor_d).ok());
  EXPECT_EQ(actor_d->Parameters()[5], static_cast<double>(w.networks.at("actor").Parameters()[5]));

  auto wide = Mlp::Create({4, 16, 2}, {.activation = Activation::kElu});
  ASSERT_TRUE(wide.ok());
  const std::vector<float> before = wide->Parameters();
  absl::Status s = AssignNetwork(w, "actor", &*wide);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("'actor' in the weights is [4, 8, 2] elu, the network to "
                                     "load into is [4, 16, 2] elu"));
  EXPECT_EQ(wide->Parameters(), before);

  s = AssignNetwork(w, "value", &*wide);
  EXPECT_EQ(s.code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(s.message(),
              HasSubstr("no network 'value' in the weights (they hold: actor, critic)"));
}

TEST(WeightsTest, SerializeRejectsEmptyNetworksAndOversizedNames) {
  WeightSet w;
  w.networks.emplace("empty", Mlp());
  EXPECT_THAT(SerializeWeights(w).status().message(), HasSubstr("'empty' is empty"));
  WeightSet long_name;
  long_name.networks.emplace(std::string(2000, 'n'), *Mlp::Create({1, 1}));
  EXPECT_THAT(SerializeWeights(long_name).status().message(), HasSubstr("longer than 1024"));
}

}  // namespace
}  // namespace rpl::policy
