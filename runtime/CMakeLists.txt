# mavloc_runtime: frame sources, undistortion, candidates, matcher,
# verification, pose, uncertainty, tracker, time budget, sinks.
# Never links builder, Embree, OpenImageIO or OpenEXR (checked at the top).
file(GLOB MAVLOC_RUNTIME_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER MAVLOC_RUNTIME_SOURCES EXCLUDE REGEX "_main\\.cpp$")
if(MAVLOC_RUNTIME_SOURCES)
  add_library(mavloc_runtime STATIC ${MAVLOC_RUNTIME_SOURCES})
  set(kind PUBLIC)
else()
  add_library(mavloc_runtime INTERFACE)
  set(kind INTERFACE)
endif()
target_link_libraries(mavloc_runtime ${kind}
  mavloc_common mavloc_features opencv_core opencv_imgproc opencv_calib3d
  opencv_videoio PkgConfig::LIBV4L2 PkgConfig::TURBOJPEG PkgConfig::LIBPNG Threads::Threads)
mavloc_add_programs(runtime mavloc_runtime)
