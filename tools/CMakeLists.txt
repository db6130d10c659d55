# Command-line tools and their library (synthetic world, evaluation, ...).
# Each tools/<name>_main.cpp -> bin/mavloc-<name>; tools may depend on anything.
file(GLOB MAVLOC_TOOLS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp ${CMAKE_CURRENT_SOURCE_DIR}/synth/*.cpp)
list(FILTER MAVLOC_TOOLS_SOURCES EXCLUDE REGEX "_main\\.cpp$")
if(MAVLOC_TOOLS_SOURCES)
  add_library(mavloc_tools STATIC ${MAVLOC_TOOLS_SOURCES})
  target_link_libraries(mavloc_tools PUBLIC mavloc_builder mavloc_runtime mavloc_geodesy mavloc_common
    opencv_calib3d opencv_features2d opencv_flann opencv_imgcodecs)
else()
  add_library(mavloc_tools INTERFACE)
  target_link_libraries(mavloc_tools INTERFACE mavloc_builder mavloc_runtime mavloc_geodesy mavloc_common
    opencv_calib3d opencv_features2d opencv_flann opencv_imgcodecs)
endif()
mavloc_add_programs(tools mavloc_tools)

# The benchmark program (tools/bench/), opt-in.
if(MAVLOC_BENCHMARKS)
  add_subdirectory(bench)
endif()
