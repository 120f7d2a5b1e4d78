# The vehicle runtime: the DDS writer of the experience stream and the policy client
# (download / watch, verified).
add_library(rpl_actor_dds experience_writer.cc)
target_link_libraries(rpl_actor_dds PUBLIC rpl_common absl::status absl::statusor absl::strings
  absl::time PRIVATE rpl_dds_types CycloneDDS::ddsc)

find_package(gRPC CONFIG REQUIRED)

add_library(rpl_policy_client policy_client.cc)
target_link_libraries(rpl_policy_client PUBLIC rpl_learner rpl_proto rpl_sha256 gRPC::grpc++
  absl::time)

# Real servers on 127.0.0.1:0: the learner's PolicyServer and the client against it.
rpl_test(policy_api_test SOURCES policy_api_test.cc
  LIBS rpl_policy_client rpl_policy_service gRPC::grpc++_reflection)
