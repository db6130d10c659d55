# mavloc_features: the feature extractor the builder and the runtime share
# (FAST, Harris ranking, steered binary descriptors) and its image
# operations. OpenCV core for the image container and imgproc for colour
# conversion of 3- and 4-channel input only.
file(GLOB MAVLOC_FEATURES_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(mavloc_features STATIC ${MAVLOC_FEATURES_SOURCES})
target_link_libraries(mavloc_features PUBLIC opencv_core PRIVATE opencv_imgproc)
