# Wire formats: the DDS IDL of the experience stream.
add_subdirectory(dds)
