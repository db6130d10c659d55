# The test suite: one GoogleTest binary per area (tests/<area>_test.cpp),
# discovered by ctest. Each binary links the libraries it tests and nothing
# else. MAVLOC_SOURCE_DIR, MAVLOC_TEST_DATA_DIR and MAVLOC_BIN_DIR tell tests
# where the repo, its test photographs (tests/data) and the built programs are.
#
# Labels (ctest -L <regex> runs only the tests with a matching label,
# ctest -LE <regex> all others):
#   realdata  reads the real photographs in tests/data
#   slow      about 5 s or more, mostly because it synthesizes or builds a
#             tiny world (the SLOW regex of its mavloc_test line)
# and every test carries its area's name (builder, matcher, tracking, ...).
find_package(GTest REQUIRED)
include(GoogleTest)

set(MAVLOC_TESTS_DECLARED "")
# mavloc_test(<area>_test LIBS <libraries> [PROGRAMS <programs it runs>]
#             [LABELS <labels>] [SLOW <regex of the slow cases' names>])
function(mavloc_test name)
  cmake_parse_arguments(arg "" "SLOW" "LIBS;PROGRAMS;LABELS" ${ARGN})
  set(MAVLOC_TESTS_DECLARED ${MAVLOC_TESTS_DECLARED} ${name} PARENT_SCOPE)
  # The runtime-only build (MAVLOC_RUNTIME_ONLY) has the tests of what it builds.
  if(MAVLOC_RUNTIME_ONLY)
    foreach(dependency IN LISTS arg_LIBS arg_PROGRAMS)
      if(NOT TARGET ${dependency})
        return()
      endif()
    endforeach()
  endif()
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE ${arg_LIBS} GTest::gtest GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE
    MAVLOC_SOURCE_DIR="${CMAKE_SOURCE_DIR}" MAVLOC_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
    MAVLOC_BIN_DIR="${CMAKE_BINARY_DIR}/bin")
  foreach(program IN LISTS arg_PROGRAMS)
    add_dependencies(${name} ${program})
  endforeach()
  gtest_discover_tests(${name} TEST_LIST ${name}_cases DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
  # Labels are set by a script ctest reads after the discovered cases (a
  # list does not pass through gtest_discover_tests' PROPERTIES).
  string(REGEX REPLACE "_test$" "" area ${name})
  set(TEST ${name})
  string(JOIN ";" LABELS ${area} ${arg_LABELS})
  set(SLOW "${arg_SLOW}")
  configure_file(test_labels.cmake.in ${name}_labels.cmake @ONLY)
  set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES ${CMAKE_CURRENT_BINARY_DIR}/${name}_labels.cmake)
endfunction()

# common/
mavloc_test(geodesy_test LIBS mavloc_geodesy PROGRAMS mavloc-geo)
mavloc_test(geo_transform_test LIBS mavloc_builder mavloc_geodesy mavloc_runtime)
mavloc_test(pnp_test LIBS mavloc_common)
mavloc_test(ransac_test LIBS mavloc_alloc_counter mavloc_common)
mavloc_test(conventions_test LIBS mavloc_synth opencv_calib3d)
mavloc_test(dataset_io_test LIBS mavloc_synth PROGRAMS mavloc-synth)
# builder/
mavloc_test(air_views_test LIBS mavloc_builder)
mavloc_test(builder_test LIBS mavloc_synth PROGRAMS mavloc-build
            SLOW "^Pipeline\\.(WorkDirectoryCacheRedoesOnlyWhatChanged|ChangedCachedOutputsAreRebuiltNotReused|BadPanoramasAreRefusedByNameWhileTheOthersBuild)$")
mavloc_test(refine_test LIBS mavloc_synth PROGRAMS mavloc-synth SLOW "^Refine\\.TinySyntheticWorldMeetsTheIssueTargets$")
mavloc_test(tile_test LIBS mavloc_builder PROGRAMS mavloc-build mavloc-inspect)
mavloc_test(features_test LIBS mavloc_alloc_counter mavloc_features mavloc_runtime LABELS realdata)
mavloc_test(view_simulation_test LIBS mavloc_builder)
# runtime/
mavloc_test(matcher_test LIBS mavloc_alloc_counter mavloc_runtime)
mavloc_test(verification_test LIBS mavloc_cli)
mavloc_test(matcher_realdata_test LIBS mavloc_cli opencv_features2d PROGRAMS mavloc-match LABELS realdata)
mavloc_test(runtime_test LIBS mavloc_alloc_counter mavloc_builder mavloc_runtime PROGRAMS mavloc-localize
            SLOW "^RuntimePipeline\\.RenderedFlightSameOutputInBothThreadModesAndRuns$")
mavloc_test(tracking_test LIBS mavloc_alloc_counter mavloc_runtime mavloc_geodesy)
mavloc_test(vertical_test LIBS mavloc_runtime)
mavloc_test(mavlink_test LIBS mavloc_alloc_counter mavloc_runtime mavloc_geodesy)
# hostile input and faults against the built programs
mavloc_test(faults_test LIBS mavloc_builder mavloc_runtime PROGRAMS mavloc-localize mavloc-eval mavloc-match mavloc-geo)
# tools/
mavloc_test(synth_test LIBS mavloc_synth PROGRAMS mavloc-synth
            SLOW "^(TinyDataset\\.|SynthGenerator\\.SameSeedSameBytesOtherSeedOtherWorld$)")
mavloc_test(eval_test LIBS mavloc_eval PROGRAMS mavloc-eval)
mavloc_test(eval_plots_test LIBS mavloc_eval PROGRAMS mavloc-eval)
mavloc_test(seed_baseline_test LIBS mavloc_peers)
mavloc_test(pattern_learning_test LIBS mavloc_features_tools)
# The shipped comparison pattern is what its documented command learns.
if(TARGET mavloc-learn-pattern)
  add_test(NAME LearnedPatternIsReproducible COMMAND ${CMAKE_COMMAND} -DPROGRAM=$<TARGET_FILE:mavloc-learn-pattern>
    -DSOURCE_DIR=${CMAKE_SOURCE_DIR} -DOUT=${CMAKE_CURRENT_BINARY_DIR}/brief_pattern.inc
    -P ${CMAKE_CURRENT_SOURCE_DIR}/learned_pattern_check.cmake)
  set_tests_properties(LearnedPatternIsReproducible PROPERTIES LABELS "pattern_learning;realdata;slow" TIMEOUT 900)
endif()
# the whole chain: mavloc-synth, mavloc-build, mavloc-localize, mavloc-eval
mavloc_test(end_to_end_test LIBS mavloc_alloc_counter mavloc_synth mavloc_eval
            PROGRAMS mavloc-synth mavloc-build mavloc-localize mavloc-eval SLOW "^EndToEnd\\.")
# the MAVLink link on the tiny world, decoded by node-mavlink (node_decoder.cmake)
mavloc_test(mavlink_link_test LIBS mavloc_synth mavloc_eval mavloc_runtime PROGRAMS mavloc-synth mavloc-build mavloc-localize
            SLOW "^AutopilotLinkTest\\.")

# The end-to-end test also preloads the allocation counter into mavloc-localize.
if(TARGET end_to_end_test)
  target_compile_definitions(end_to_end_test PRIVATE
    MAVLOC_ALLOC_COUNTER_LIB="$<TARGET_FILE:mavloc_alloc_counter>")
endif()

# Every tests/*_test.cpp is declared above (a forgotten one would not run).
file(GLOB MAVLOC_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
foreach(src IN LISTS MAVLOC_TEST_SOURCES)
  get_filename_component(name ${src} NAME_WE)
  if(NOT name IN_LIST MAVLOC_TESTS_DECLARED)
    message(FATAL_ERROR "tests/${name}.cpp is not declared in tests/CMakeLists.txt (mavloc_test)")
  endif()
endforeach()
# The fuzz targets' corpus replay (tests/fuzz/).
add_subdirectory(fuzz)
# The MAVLink link tests: node-mavlink, the stand-in autopilot's programs.
if(TARGET mavlink_link_test)
  include(${CMAKE_CURRENT_SOURCE_DIR}/mavlink/node_decoder.cmake)
endif()
