# OpenCV core and imgproc as the imported targets opencv_core and
# opencv_imgproc, for the runtime-only build (MAVLOC_RUNTIME_ONLY). Debian
# ships OpenCVConfig.cmake only in libopencv-dev, which depends on every
# module (videoio, GDAL, ...); for arm64 beside the native packages only
# libopencv-core-dev and libopencv-imgproc-dev install, so without a config
# the headers and the two libraries are found directly.
find_package(OpenCV 4 QUIET COMPONENTS core imgproc)
if(OpenCV_FOUND)
  return()
endif()
find_path(MAVLOC_OPENCV_INCLUDE_DIR opencv2/core.hpp PATH_SUFFIXES opencv4 REQUIRED)
find_path(MAVLOC_OPENCV_CONFIG_INCLUDE_DIR opencv2/cvconfig.h PATH_SUFFIXES opencv4 REQUIRED)  # per architecture
foreach(module core imgproc)
  find_library(MAVLOC_OPENCV_${module}_LIBRARY opencv_${module} REQUIRED)
  add_library(opencv_${module} SHARED IMPORTED)
  set_target_properties(opencv_${module} PROPERTIES IMPORTED_LOCATION ${MAVLOC_OPENCV_${module}_LIBRARY}
    INTERFACE_INCLUDE_DIRECTORIES "${MAVLOC_OPENCV_INCLUDE_DIR};${MAVLOC_OPENCV_CONFIG_INCLUDE_DIR}")
endforeach()
set_property(TARGET opencv_imgproc APPEND PROPERTY INTERFACE_LINK_LIBRARIES opencv_core)
message(STATUS "OpenCV core and imgproc: ${MAVLOC_OPENCV_core_LIBRARY}, ${MAVLOC_OPENCV_imgproc_LIBRARY}")
