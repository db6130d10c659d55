# mavloc-bench: the benchmark program (MAVLOC_BENCHMARKS=ON only; not a test,
# not in ctest). OpenGV (Debian libopengv-dev) is an optional peer found here
# only: without it the OpenGV rows are skipped with a printed message.
file(GLOB MAVLOC_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(mavloc-bench ${MAVLOC_BENCH_SOURCES})
target_link_libraries(mavloc-bench PRIVATE mavloc_eval mavloc_runtime mavloc_common mavloc_alloc_counter ${OpenCV_LIBS} Threads::Threads)
find_package(opengv CONFIG QUIET)
if(TARGET opengv)
  message(STATUS "mavloc-bench: OpenGV found, its absolute-pose RANSAC rows are built")
  target_link_libraries(mavloc-bench PRIVATE opengv)
  target_compile_definitions(mavloc-bench PRIVATE MAVLOC_HAVE_OPENGV=1)
else()
  message(STATUS "mavloc-bench: OpenGV not found (apt-get install libopengv-dev): its rows are skipped")
endif()
