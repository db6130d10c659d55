# The test suite: one GoogleTest binary per area (tests/<area>_test.cpp),
# discovered by ctest. MAVLOC_SOURCE_DIR, MAVLOC_TEST_DATA_DIR and MAVLOC_BIN_DIR
# tell tests where the repo, its test photographs (tests/data) and the built
# programs are.
find_package(GTest REQUIRED)
include(GoogleTest)
file(GLOB MAVLOC_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
foreach(src IN LISTS MAVLOC_TEST_SOURCES)
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE mavloc_tools GTest::gtest GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE
    MAVLOC_SOURCE_DIR="${CMAKE_SOURCE_DIR}" MAVLOC_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
    MAVLOC_BIN_DIR="${CMAKE_BINARY_DIR}/bin")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endforeach()
# The suites that count heap allocations link the counter (tests/support).
foreach(name features_test matcher_test ransac_test runtime_test tracking_test end_to_end_test)
  if(TARGET ${name})
    target_link_libraries(${name} PRIVATE mavloc_alloc_counter)
  endif()
endforeach()
# The end-to-end test also preloads it into mavloc-localize.
if(TARGET end_to_end_test)
  target_compile_definitions(end_to_end_test PRIVATE
    MAVLOC_ALLOC_COUNTER_LIB="$<TARGET_FILE:mavloc_alloc_counter>")
endif()
# The tile tests run mavloc-inspect as a program.
if(TARGET tile_test AND TARGET mavloc-inspect)
  add_dependencies(tile_test mavloc-inspect)
endif()
# The plot tests run mavloc-eval as a program.
if(TARGET eval_plots_test AND TARGET mavloc-eval)
  add_dependencies(eval_plots_test mavloc-eval)
endif()
# The end-to-end test runs mavloc-localize as a program (and keys its cached
# world on mavloc-synth and mavloc-build).
if(TARGET end_to_end_test)
  foreach(program mavloc-localize mavloc-synth mavloc-build)
    if(TARGET ${program})
      add_dependencies(end_to_end_test ${program})
    endif()
  endforeach()
endif()
