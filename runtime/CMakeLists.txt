# mavloc_runtime: frame sources, undistortion, candidates, matcher,
# verification, pose, uncertainty, tracker, time budget, sinks, and the
# MAVLink link to the autopilot (mavlink/).
# Links only what a companion computer carries: never the builder, PROJ,
# GeographicLib, Embree, OpenImageIO, OpenEXR or OpenCV's videoio, calib3d,
# highgui (checked at the top, on the link closure and on the program's ldd).
file(GLOB MAVLOC_RUNTIME_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp
     ${CMAKE_CURRENT_SOURCE_DIR}/mavlink/*.cpp)
list(FILTER MAVLOC_RUNTIME_SOURCES EXCLUDE REGEX "_main\\.cpp$")
if(MAVLOC_RUNTIME_SOURCES)
  add_library(mavloc_runtime STATIC ${MAVLOC_RUNTIME_SOURCES})
  set(kind PUBLIC)
else()
  add_library(mavloc_runtime INTERFACE)
  set(kind INTERFACE)
endif()
target_link_libraries(mavloc_runtime ${kind}
  mavloc_common mavloc_features opencv_core opencv_imgproc PkgConfig::LIBV4L2
  PkgConfig::TURBOJPEG PkgConfig::LIBPNG Threads::Threads)
mavloc_add_programs(runtime mavloc_runtime)
# The program's shared libraries are checked after every link (top CMakeLists.txt).
add_custom_command(TARGET mavloc-localize POST_BUILD COMMAND ${mavloc_runtime_check} VERBATIM)
