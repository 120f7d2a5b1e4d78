// SHA-256 digests (OpenSSL EVP), as 64 lowercase hex digits.
#ifndef RPL_COMMON_SHA256_H_
#define RPL_COMMON_SHA256_H_

#include <string>

#include "absl/strings/string_view.h"

namespace rpl {

// The SHA-256 of `bytes` as 64 lowercase hex digits. Thread-safe.
std::string Sha256Hex(absl::string_view bytes);

}  // namespace rpl

#endif  // RPL_COMMON_SHA256_H_
