# The vehicle runtime. For now: the policy client (download / watch, verified).
find_package(gRPC CONFIG REQUIRED)

add_library(rpl_policy_client policy_client.cc)
target_link_libraries(rpl_policy_client PUBLIC rpl_learner rpl_proto rpl_sha256 gRPC::grpc++
  absl::time)

# Real servers on 127.0.0.1:0: the learner's PolicyServer and the client against it.
rpl_test(policy_api_test SOURCES policy_api_test.cc
  LIBS rpl_policy_client rpl_policy_service gRPC::grpc++_reflection)
