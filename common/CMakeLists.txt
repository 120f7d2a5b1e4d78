add_library(rpl_common
  allocator.cc
  atomic_dir.cc
  atomic_file.cc
  csv.cc
  data_dir.cc
  find_binary.cc
  logged_process.cc
  yaml_config.cc
)
target_include_directories(rpl_common PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_definitions(rpl_common PRIVATE RPL_DEFAULT_DATA_DIR="${RPL_DATA_DIR}")
target_link_libraries(rpl_common PUBLIC absl::status absl::statusor absl::strings absl::time
  yaml-cpp)

rpl_test(common_test SOURCES atomic_dir_test.cc atomic_file_test.cc csv_test.cc logged_process_test.cc
  yaml_config_test.cc LIBS rpl_common)

# SHA-256 (OpenSSL EVP) for the policy API's weight digests.
find_package(OpenSSL REQUIRED)
add_library(rpl_sha256 sha256.cc)
target_link_libraries(rpl_sha256 PUBLIC rpl_common PRIVATE OpenSSL::Crypto)

# The Prometheus endpoint of every process (prometheus-cpp pull), HTTP GET and exposition parsing.
find_package(prometheus-cpp CONFIG REQUIRED)
add_library(rpl_metrics metrics.cc)
target_link_libraries(rpl_metrics PUBLIC rpl_common prometheus-cpp::core prometheus-cpp::pull
  absl::time)
rpl_test(metrics_test SOURCES metrics_test.cc LIBS rpl_metrics)

# Ed25519 signing keys and the signed policy manifest (docs/security.md).
add_library(rpl_signing signing.cc policy_manifest.cc)
target_link_libraries(rpl_signing PUBLIC rpl_common PRIVATE rpl_sha256 OpenSSL::Crypto)
rpl_test(signing_test SOURCES signing_test.cc LIBS rpl_signing)

# Transport security of the gRPC endpoints: PEM loading and checks, credentials, peer identity
# (tls.cc), and the development-mode fleet CA and certificates (dev_certs.cc, `rpl certs`).
find_package(gRPC CONFIG REQUIRED)
add_library(rpl_tls tls.cc dev_certs.cc)
target_link_libraries(rpl_tls PUBLIC rpl_common gRPC::grpc++ absl::status absl::statusor
  absl::strings PRIVATE OpenSSL::SSL OpenSSL::Crypto)
