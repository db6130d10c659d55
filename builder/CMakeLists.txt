# mavloc_builder: stitching, mesh loading, Embree ray casting, geotag
# refinement, cutouts, coordinate maps, feature precompute, tile writer.
file(GLOB MAVLOC_BUILDER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER MAVLOC_BUILDER_SOURCES EXCLUDE REGEX "_main\\.cpp$")
if(MAVLOC_BUILDER_SOURCES)
  add_library(mavloc_builder STATIC ${MAVLOC_BUILDER_SOURCES})
else()
  add_library(mavloc_builder INTERFACE)
endif()
if(MAVLOC_BUILDER_SOURCES)
  set(kind PUBLIC)
else()
  set(kind INTERFACE)
endif()
target_link_libraries(mavloc_builder ${kind}
  mavloc_common mavloc_geodesy embree OpenImageIO::OpenImageIO OpenEXR::OpenEXR
  opencv_core opencv_imgproc opencv_imgcodecs Threads::Threads)
# The view simulation extracts features with the extractor the runtime uses
# (common/features/features.h), so database and query descriptors are of one kind.
target_link_libraries(mavloc_builder ${kind} mavloc_features)
mavloc_add_programs(builder mavloc_builder)
