# Generated gRPC + protobuf code for the rpl.v1 API. Only the transport layers (the policy
# service and client, the replay service) link it; learning and simulation code never sees a
# protobuf type.
find_package(Protobuf REQUIRED)     # module mode: Debian ships no protobuf CMake config
find_package(gRPC CONFIG REQUIRED)  # gRPC::grpc++, gRPC::grpc++_reflection, gRPC::grpc_cpp_plugin

set(RPL_PROTO_GEN_DIR ${CMAKE_CURRENT_BINARY_DIR}/gen)
file(MAKE_DIRECTORY ${RPL_PROTO_GEN_DIR})

add_library(rpl_proto
  rpl/v1/policy.proto
  rpl/v1/replay.proto
)
target_include_directories(rpl_proto PUBLIC ${RPL_PROTO_GEN_DIR})
target_link_libraries(rpl_proto PUBLIC gRPC::grpc++ protobuf::libprotobuf)
protobuf_generate(TARGET rpl_proto LANGUAGE cpp
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${RPL_PROTO_GEN_DIR})
protobuf_generate(TARGET rpl_proto LANGUAGE grpc
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${RPL_PROTO_GEN_DIR}
  GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
  PLUGIN "protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>")

# Wire formats: the DDS IDL of the experience stream.
add_subdirectory(dds)
