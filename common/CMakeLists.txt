# mavloc_common: conventions, camera models, geodesy, dataset I/O, PnP and
# RANSAC, the tile reader. Light dependencies only: the runtime links it.
file(GLOB MAVLOC_COMMON_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(mavloc_common STATIC ${MAVLOC_COMMON_SOURCES})
target_link_libraries(mavloc_common
  PUBLIC Eigen3::Eigen opencv_core opencv_imgproc opencv_calib3d mavloc_schemas
  PRIVATE PROJ::proj PkgConfig::GEOGRAPHICLIB)
