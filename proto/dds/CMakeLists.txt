# The DDS types of the experience stream and the vehicle telemetry, generated into C by idlc
# (package cyclonedds-tools) and compiled into one static library.
enable_language(C)

idlc_generate(TARGET rpl_dds_idl FILES experience.idl DEFAULT_EXTENSIBILITY final)

add_library(rpl_dds_types STATIC experience_topic.cc telemetry_topic.cc)
target_link_libraries(rpl_dds_types PRIVATE rpl_dds_idl)
target_link_libraries(rpl_dds_types PUBLIC CycloneDDS::ddsc absl::status absl::strings)
# Consumers include "experience.h" (generated) and "experience_topic.h" / "telemetry_topic.h"
# (the shared QoS of each topic).
target_include_directories(rpl_dds_types PUBLIC ${CMAKE_CURRENT_BINARY_DIR}
  ${CMAKE_CURRENT_SOURCE_DIR})
