# Two libraries:
#   mavloc_common   conventions, camera models, dataset I/O, PnP and RANSAC,
#                   the tile reader and its WGS84 transform. Light
#                   dependencies only (Eigen, OpenCV core, FlatBuffers): the
#                   runtime links it.
#   mavloc_geodesy  PROJ and GeographicLib (geodesy.h) and the fit of the
#                   tile's WGS84 transform (geo_transform_fit.h): builder and
#                   tools only.
set(MAVLOC_GEODESY_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/geodesy.cpp ${CMAKE_CURRENT_SOURCE_DIR}/geo_transform_fit.cpp)
file(GLOB MAVLOC_COMMON_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(REMOVE_ITEM MAVLOC_COMMON_SOURCES ${MAVLOC_GEODESY_SOURCES})
add_library(mavloc_common STATIC ${MAVLOC_COMMON_SOURCES})
target_link_libraries(mavloc_common PUBLIC Eigen3::Eigen opencv_core mavloc_schemas)
# The runtime-only build (MAVLOC_RUNTIME_ONLY) has no geodesy.
if(MAVLOC_RUNTIME_ONLY)
  return()
endif()
add_library(mavloc_geodesy STATIC ${MAVLOC_GEODESY_SOURCES})
target_link_libraries(mavloc_geodesy PUBLIC mavloc_common PRIVATE PROJ::proj PkgConfig::GEOGRAPHICLIB)

# ---- geodesy: the CHENyx06 grids under the names PROJ looks for -------------
# Debian's proj-data ships CHENYX06a.gsb / CHENYX06_etrs.gsb while PROJ 9
# looks for CHENyx06a.gsb / CHENyx06_ETRS.gsb (or the ch_swisstopo_*.tif
# versions); without them LV03 <-> LV95 silently becomes a pure shift
# (docs/design.md#geodesy). We link them, under the expected names, into a
# directory of the build tree that Geodesy puts first on PROJ's search path
# (overridable at run time by MAVLOC_PROJ_DIR). Nothing is written outside the
# build tree. MAVLOC_PROJ_GRID_SOURCE_DIR names where to find them if the
# standard places do not hold them.
set(MAVLOC_PROJ_GRID_SOURCE_DIR "" CACHE PATH "Directory holding the CHENyx06 grids (empty: search PROJ's data dirs)")
set(MAVLOC_PROJ_GRID_DIR ${CMAKE_BINARY_DIR}/proj_grids)
set(_mavloc_proj_dirs ${MAVLOC_PROJ_GRID_SOURCE_DIR} $ENV{PROJ_DATA} $ENV{PROJ_LIB})
find_program(MAVLOC_PROJINFO projinfo)
if(MAVLOC_PROJINFO)
  execute_process(COMMAND ${MAVLOC_PROJINFO} --searchpaths OUTPUT_VARIABLE _mavloc_proj_out
                  ERROR_QUIET OUTPUT_STRIP_TRAILING_WHITESPACE)
  string(REPLACE "\n" ";" _mavloc_proj_out "${_mavloc_proj_out}")
  list(APPEND _mavloc_proj_dirs ${_mavloc_proj_out})
endif()
get_target_property(_mavloc_proj_inc PROJ::proj INTERFACE_INCLUDE_DIRECTORIES)
foreach(_inc IN LISTS _mavloc_proj_inc)
  list(APPEND _mavloc_proj_dirs ${_inc}/../share/proj)
endforeach()
list(APPEND _mavloc_proj_dirs /usr/share/proj /usr/local/share/proj /opt/homebrew/share/proj)
file(MAKE_DIRECTORY ${MAVLOC_PROJ_GRID_DIR})
# expected name | tif name PROJ 9 prefers | spellings seen in distributions
foreach(_grid "CHENyx06a.gsb|ch_swisstopo_CHENyx06a.tif|CHENYX06a.gsb"
              "CHENyx06_ETRS.gsb|ch_swisstopo_CHENyx06_ETRS.tif|CHENYX06_etrs.gsb;CHENYX06_ETRS.gsb")
  string(REPLACE "|" ";" _parts "${_grid}")
  list(GET _parts 0 _expected)
  list(GET _parts 1 _tif)
  list(SUBLIST _parts 2 -1 _alt)
  file(REMOVE ${MAVLOC_PROJ_GRID_DIR}/${_expected})
  unset(_mavloc_tif)
  unset(_mavloc_gsb)
  find_file(_mavloc_tif NAMES ${_tif} PATHS ${_mavloc_proj_dirs} NO_DEFAULT_PATH NO_CACHE)
  if(_mavloc_tif)
    message(STATUS "PROJ grid ${_tif}: ${_mavloc_tif} (PROJ finds it itself)")
    continue()
  endif()
  find_file(_mavloc_gsb NAMES ${_expected} ${_alt} PATHS ${_mavloc_proj_dirs} NO_DEFAULT_PATH NO_CACHE)
  if(NOT _mavloc_gsb)
    message(FATAL_ERROR "CHENyx06 grid ${_expected} (or ${_alt} / ${_tif}) not found in: "
      "${_mavloc_proj_dirs}. Install proj-data (Debian) or set -DMAVLOC_PROJ_GRID_SOURCE_DIR=<dir>: "
      "without it LV03 <-> LV95 would be a ~1 m wrong pure shift.")
  endif()
  file(CREATE_LINK ${_mavloc_gsb} ${MAVLOC_PROJ_GRID_DIR}/${_expected} SYMBOLIC COPY_ON_ERROR)
  message(STATUS "PROJ grid ${_expected} -> ${_mavloc_gsb}")
endforeach()
target_compile_definitions(mavloc_geodesy PRIVATE MAVLOC_PROJ_GRID_DIR="${MAVLOC_PROJ_GRID_DIR}")
