#include "common/signing.h"

#include <sys/stat.h>

#include <filesystem>
#include <fstream>

#include "common/policy_manifest.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace rpl {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

class SigningTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(::testing::TempDir()) /
           ("rpl_signing_" + std::to_string(getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  static PolicyManifest Manifest() {
    PolicyManifest m;
    m.version = 7;
    m.create_time_unix_ms = 1765000000123;
    m.agent_kind = "rpl";
    m.layer_sizes = {6, 16, 16, 3};
    m.weights_sha256 = std::string(64, 'a');
    m.weights_size_bytes = 4096;
    m.residual_active = true;
    return m;
  }

  fs::path dir_;
};

TEST_F(SigningTest, KeyPairFilesRoundTripWithPrivateKeyMode0600) {
  auto key = WriteNewKeyPair(dir_.string());
  ASSERT_TRUE(key.ok()) << key.status();
  const fs::path priv = dir_ / kPrivateKeyFileName, pub = dir_ / kPublicKeyFileName;
  struct stat st {};
  ASSERT_EQ(::stat(priv.c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0600);
  EXPECT_EQ(key->key_id().size(), 16u);

  auto loaded = SigningKey::Load(priv.string());
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->key_id(), key->key_id());
  auto verifying = VerifyingKey::Load(pub.string());
  ASSERT_TRUE(verifying.ok()) << verifying.status();
  EXPECT_EQ(verifying->key_id(), key->key_id());
  EXPECT_EQ(verifying->raw(), key->public_key().raw());

  auto sig = loaded->Sign("hello");
  ASSERT_TRUE(sig.ok()) << sig.status();
  EXPECT_EQ(sig->size(), kSignatureBytes);
  EXPECT_TRUE(verifying->Verify("hello", *sig));
  EXPECT_FALSE(verifying->Verify("hellp", *sig));

  // A second keygen into the same directory does not overwrite the key.
  auto again = WriteNewKeyPair(dir_.string());
  EXPECT_TRUE(absl::IsAlreadyExists(again.status())) << again.status();
  EXPECT_EQ(SigningKey::Load(priv.string())->key_id(), key->key_id());
}

TEST_F(SigningTest, LoadErrorsNameTheFile) {
  fs::create_directories(dir_);
  const std::string missing = (dir_ / "nope.pem").string();
  auto a = SigningKey::Load(missing);
  EXPECT_TRUE(absl::IsNotFound(a.status()));
  EXPECT_THAT(a.status().message(), HasSubstr(missing));

  const std::string garbage = (dir_ / "garbage.pem").string();
  std::ofstream(garbage) << "-----BEGIN PUBLIC KEY-----\nnot base64\n-----END PUBLIC KEY-----\n";
  auto b = VerifyingKey::Load(garbage);
  EXPECT_TRUE(absl::IsInvalidArgument(b.status())) << b.status();
  EXPECT_THAT(b.status().message(), HasSubstr(garbage));

  auto key = WriteNewKeyPair(dir_.string());
  ASSERT_TRUE(key.ok());
  const std::string priv = (dir_ / kPrivateKeyFileName).string();
  fs::permissions(priv, fs::perms::group_read, fs::perm_options::add);
  auto c = SigningKey::Load(priv);
  EXPECT_TRUE(absl::IsPermissionDenied(c.status())) << c.status();
  EXPECT_THAT(c.status().message(), HasSubstr(priv));
}

TEST_F(SigningTest, ManifestSignatureDetectsEveryTamperingAndTheWrongKey) {
  auto key = SigningKey::Generate();
  auto other = SigningKey::Generate();
  ASSERT_TRUE(key.ok() && other.ok());
  TrustedKeys trusted;
  trusted.Add(key->public_key());

  PolicyManifest m = Manifest();
  auto sig = SignManifest(*key, &m);
  ASSERT_TRUE(sig.ok()) << sig.status();
  EXPECT_EQ(m.key_id, key->key_id());
  EXPECT_EQ(CheckManifestSignature(trusted, m, *sig), SignatureCheck::kOk);

  // Each field changed on its own breaks the signature.
  std::vector<PolicyManifest> tampered(10, m);
  tampered[0].version = 8;
  tampered[1].create_time_unix_ms += 1;
  tampered[2].agent_kind = "rl";
  tampered[3].layer_sizes = {6, 16, 17, 3};
  tampered[4].weights_sha256[10] = 'b';
  tampered[5].weights_size_bytes = 4097;
  tampered[6].residual_active = false;
  tampered[7].rollback = true;
  tampered[8].rollback_to_version = 3;
  tampered[9].layer_sizes = {61, 6, 16, 3};
  for (size_t i = 0; i < tampered.size(); ++i) {
    EXPECT_EQ(CheckManifestSignature(trusted, tampered[i], *sig), SignatureCheck::kBadSignature)
        << "field " << i;
  }
  // One flipped signature byte.
  std::string bad = *sig;
  bad[5] ^= 1;
  EXPECT_EQ(CheckManifestSignature(trusted, m, bad), SignatureCheck::kBadSignature);
  // The right key id, the wrong key's signature.
  PolicyManifest forged = m;
  auto forged_sig = SignManifest(*other, &forged);
  ASSERT_TRUE(forged_sig.ok());
  forged.key_id = key->key_id();
  EXPECT_EQ(CheckManifestSignature(trusted, forged, *forged_sig), SignatureCheck::kBadSignature);
  // A key that is not trusted.
  PolicyManifest by_other = m;
  auto other_sig = SignManifest(*other, &by_other);
  EXPECT_EQ(CheckManifestSignature(trusted, by_other, *other_sig), SignatureCheck::kUnknownKey);
  // Nothing at all.
  PolicyManifest unsigned_m = Manifest();
  EXPECT_EQ(CheckManifestSignature(trusted, unsigned_m, ""), SignatureCheck::kUnsigned);
}

TEST_F(SigningTest, CanonicalBytesAreDomainSeparatedAndUnambiguous) {
  PolicyManifest m = Manifest();
  const std::string bytes = CanonicalManifestBytes(m);
  EXPECT_EQ(bytes.rfind(std::string(kManifestDomain) + "\n", 0), 0u);
  // A string field cannot smuggle in another field.
  PolicyManifest a = m, b = m;
  a.agent_kind = "rpl\nrollback=1";
  b.agent_kind = "rpl";
  b.rollback = true;
  EXPECT_NE(CanonicalManifestBytes(a), CanonicalManifestBytes(b));
  EXPECT_EQ(HexEncode(*HexDecode("00ff7a")), "00ff7a");
  EXPECT_FALSE(HexDecode("0g").ok());
}

}  // namespace
}  // namespace rpl
