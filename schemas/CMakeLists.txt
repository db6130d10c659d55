# mavloc_schemas: the FlatBuffers tile schema, compiled to a header by flatc.
# (No BuildFlatBuffers.cmake in Debian's package: the custom command is ours.)
add_library(mavloc_schemas INTERFACE)
target_link_libraries(mavloc_schemas INTERFACE flatbuffers::flatbuffers_shared)
# flatc runs on the build machine: a cross build finds the native program
# (the target package's FlatBuffers config has no flatc target).
if(TARGET flatbuffers::flatc)
  set(MAVLOC_FLATC flatbuffers::flatc)
else()
  find_program(MAVLOC_FLATC flatc REQUIRED)
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/tile.fbs)
  set(MAVLOC_TILE_HEADER ${CMAKE_BINARY_DIR}/schemas/tile_generated.h)
  add_custom_command(
    OUTPUT ${MAVLOC_TILE_HEADER}
    COMMAND ${MAVLOC_FLATC} --cpp --scoped-enums -o ${CMAKE_BINARY_DIR}/schemas ${CMAKE_CURRENT_SOURCE_DIR}/tile.fbs
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tile.fbs
    COMMENT "flatc tile.fbs")
  add_custom_target(mavloc_schemas_gen DEPENDS ${MAVLOC_TILE_HEADER})
  add_dependencies(mavloc_schemas mavloc_schemas_gen)
endif()
