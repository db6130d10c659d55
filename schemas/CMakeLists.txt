# mavloc_schemas: the FlatBuffers tile schema, compiled to a header by flatc.
# (No BuildFlatBuffers.cmake in Debian's package: the custom command is ours.)
add_library(mavloc_schemas INTERFACE)
target_link_libraries(mavloc_schemas INTERFACE flatbuffers::flatbuffers_shared)
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/tile.fbs)
  set(MAVLOC_TILE_HEADER ${CMAKE_BINARY_DIR}/schemas/tile_generated.h)
  add_custom_command(
    OUTPUT ${MAVLOC_TILE_HEADER}
    COMMAND flatbuffers::flatc --cpp --scoped-enums -o ${CMAKE_BINARY_DIR}/schemas ${CMAKE_CURRENT_SOURCE_DIR}/tile.fbs
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tile.fbs
    COMMENT "flatc tile.fbs")
  add_custom_target(mavloc_schemas_gen DEPENDS ${MAVLOC_TILE_HEADER})
  add_dependencies(mavloc_schemas mavloc_schemas_gen)
endif()
