# The vehicle runtime. For now: the DDS writer of the experience stream.
add_library(rpl_actor_dds experience_writer.cc)
target_link_libraries(rpl_actor_dds PUBLIC rpl_common absl::status absl::statusor absl::strings
  absl::time PRIVATE rpl_dds_types CycloneDDS::ddsc)
