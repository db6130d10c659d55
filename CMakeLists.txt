# mavloc: offline tile builder + embedded-style runtime localizer.
# One library per top-level folder; the link lists below are the architecture
# (docs/design.md#layout): the runtime links only what a companion computer carries.
cmake_minimum_required(VERSION 3.22)
project(mavloc VERSION 0.1.0 LANGUAGES CXX)

option(MAVLOC_TESTS "Build the GoogleTest suite" ON)
option(MAVLOC_BENCHMARKS "Build the benchmark programs (not part of the tests)" OFF)
option(MAVLOC_SANITIZE "Build with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
option(MAVLOC_FUZZ "Build the libFuzzer targets of tests/fuzz (clang; tools/fuzz.sh)" OFF)
option(MAVLOC_WERROR "Treat warnings as errors" OFF)
option(MAVLOC_NATIVE "Tune for the build machine (-march=native); off: the drone is not the build machine" OFF)
option(MAVLOC_RUNTIME_ONLY "Only what the companion computer runs: the runtime, the libraries it links and their tests (no builder, tools, geodesy; the arm64 cross build, tools/cross-arm64.sh)" OFF)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
# ccache, where installed, lets several build trees of one checkout share
# compiled objects (developer machines; CI builds once and does not need it).
find_program(MAVLOC_CCACHE ccache)
if(MAVLOC_CCACHE AND NOT CMAKE_CXX_COMPILER_LAUNCHER)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${MAVLOC_CCACHE})
endif()

add_compile_options(-Wall -Wextra -Wpedantic -Wno-deprecated-enum-enum-conversion
                    -Wno-deprecated-anon-enum-enum-conversion)
if(MAVLOC_WERROR)
  add_compile_options(-Werror)
endif()
if(MAVLOC_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "MAVLOC_FUZZ needs clang (CXX=clang++): libFuzzer is part of it")
  endif()
  # Coverage for libFuzzer in every library, ASan + UBSan to turn memory
  # errors into findings.
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=address,undefined)
endif()
if(MAVLOC_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()
if(MAVLOC_NATIVE)
  add_compile_options(-march=native)
endif()
# Floating point to the same bits on the drone's arm64 as on the x86 build
# that made and checks its tile (tools/cross-arm64.sh --test compares the
# poses byte for byte):
# - no contraction of a * b + c into one fused multiply-add, which GCC does
#   by default wherever the target has FMA (every aarch64 CPU; x86-64 only
#   with -march=native or -mfma): fused, a result is rounded once, not twice;
# - Eigen's NEON packets fuse their multiply-adds (vfmaq) whenever
#   __ARM_FEATURE_FMA is defined, which -ffp-contract does not reach; without
#   the macro they multiply and add, as its SSE2 packets do on x86.
# On tiny's flight with both, the arm64 poses equal the x86 ones byte for
# byte; with the first alone, 2 of 30 rows differed in the 9th decimal of a
# quaternion. Baseline x86-64 has no FMA, so x86 needs neither.
if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(aarch64|arm64)$")
  add_compile_options(-ffp-contract=off -U__ARM_FEATURE_FMA)
endif()

# ---- dependencies (facts in docs/design.md#dependencies) -------------------
# The runtime's: OpenCV core and imgproc, Eigen, FlatBuffers, libv4l2,
# libjpeg-turbo, libpng, threads.
if(MAVLOC_RUNTIME_ONLY)
  include(cmake/opencv_core_imgproc.cmake)
else()
  find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc features2d calib3d flann imgcodecs)
endif()
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(FlatBuffers 2 REQUIRED CONFIG)
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBV4L2 REQUIRED IMPORTED_TARGET libv4l2)
pkg_check_modules(TURBOJPEG REQUIRED IMPORTED_TARGET libturbojpeg)
pkg_check_modules(LIBPNG REQUIRED IMPORTED_TARGET libpng)
find_package(Threads REQUIRED)
# The builder's and the tools': geodesy, ray casting, image and EXR I/O.
if(NOT MAVLOC_RUNTIME_ONLY)
  find_package(PROJ 9 REQUIRED CONFIG)
  pkg_check_modules(GEOGRAPHICLIB REQUIRED IMPORTED_TARGET geographiclib)
  find_package(embree 3 REQUIRED CONFIG)
  find_package(OpenImageIO 2.4 REQUIRED CONFIG)
  find_package(Imath 3 REQUIRED CONFIG)
  find_package(OpenEXR 3 REQUIRED CONFIG)
endif()

# Repo root on the include path: code includes "common/x.h", "builder/y.h".
include_directories(${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR})

# Every <folder>/<name>_main.cpp becomes bin/mavloc-<name> (underscores in
# <name> become dashes), linked to the given libraries.
function(mavloc_add_programs folder)
  file(GLOB mains CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/${folder}/*_main.cpp)
  foreach(src IN LISTS mains)
    get_filename_component(base ${src} NAME_WE)
    string(REGEX REPLACE "_main$" "" base ${base})
    string(REPLACE "_" "-" base ${base})
    add_executable(mavloc-${base} ${src})
    target_link_libraries(mavloc-${base} PRIVATE ${ARGN})
  endforeach()
endfunction()

# What the runtime may load (checked at the end of this file and after every
# link of mavloc-localize, runtime/CMakeLists.txt).
set(MAVLOC_RUNTIME_MAX_LIBRARIES 40)  # most shared libraries mavloc-localize may load (ldd)
# A cross-built program's libraries are listed by its own loader under the
# emulator (a list: passed with '|' for ';').
string(JOIN "|" mavloc_emulator ${CMAKE_CROSSCOMPILING_EMULATOR})
set(mavloc_runtime_check
  ${CMAKE_COMMAND} -DPROGRAM=$<TARGET_FILE:mavloc-localize> -DMAX_LIBRARIES=${MAVLOC_RUNTIME_MAX_LIBRARIES}
  "-DEMULATOR=${mavloc_emulator}" -P ${CMAKE_SOURCE_DIR}/cmake/check_runtime_libraries.cmake)

add_subdirectory(schemas)
add_subdirectory(common)
add_subdirectory(common/features)
if(NOT MAVLOC_RUNTIME_ONLY)
  add_subdirectory(builder)
endif()
add_subdirectory(runtime)
add_subdirectory(tests/support)
if(NOT MAVLOC_RUNTIME_ONLY)
  add_subdirectory(tools)
endif()
add_subdirectory(firmware_cfg)
if(MAVLOC_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

# ---- architecture check: the runtime stays lean -----------------------------
# Walks the runtime library's link closure and fails the configure step if a
# builder-side or desktop dependency crept in.
set(mavloc_runtime_forbidden
  "mavloc_builder|mavloc_geodesy|mavloc_tools|embree|OpenImageIO|OpenEXR|Imath|PROJ|proj|GEOGRAPHICLIB|[Gg]eographic|sqlite"
  "|opencv_(videoio|highgui|calib3d|flann|features2d|imgcodecs|dnn|ml|objdetect|photo|stitching|video)$")
string(JOIN "" mavloc_runtime_forbidden ${mavloc_runtime_forbidden})
# The link closure of a target (CMake targets and the libraries they name).
function(mavloc_collect_links target out_var)
  set(seen "")
  set(todo ${target})
  while(todo)
    list(POP_FRONT todo t)
    if(t IN_LIST seen OR NOT TARGET ${t})
      list(APPEND seen ${t})
      continue()
    endif()
    list(APPEND seen ${t})
    get_target_property(libs ${t} LINK_LIBRARIES)
    get_target_property(ilibs ${t} INTERFACE_LINK_LIBRARIES)
    foreach(l IN LISTS libs ilibs)
      if(l AND NOT l MATCHES "NOTFOUND$" AND NOT l MATCHES "^\\$<")
        list(APPEND todo ${l})
      endif()
    endforeach()
  endwhile()
  set(${out_var} ${seen} PARENT_SCOPE)
endfunction()
mavloc_collect_links(mavloc-localize runtime_links)
foreach(l IN LISTS runtime_links)
  if(l MATCHES "${mavloc_runtime_forbidden}")
    message(FATAL_ERROR "mavloc-localize links ${l}: the runtime must not depend on the builder, PROJ, "
      "GeographicLib, sqlite, Embree, OpenImageIO, OpenEXR or an OpenCV module beyond core and imgproc (docs/design.md#layout)")
  endif()
endforeach()

# The same on the built program, as the loader sees it
# (cmake/check_runtime_libraries.cmake), as the ctest test runtime_libraries.
if(MAVLOC_TESTS)
  add_test(NAME runtime_libraries COMMAND ${mavloc_runtime_check})
endif()
