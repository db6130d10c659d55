# tools/: everything around the product that is not the builder or the
# runtime, one library per purpose so that a test links only what it tests.
# Every tools/<folder>/<name>_main.cpp becomes bin/mavloc-<name>.
#   synth/  the synthetic world generator (mavloc_synth, mavloc-synth)
#   eval/   accuracy against the ground truth and its pictures (mavloc_eval,
#           mavloc-eval, mavloc-diagnose)
#   peers/  the methods mavloc is compared with (mavloc_peers,
#           mavloc-seed-baseline, mavloc-colmap-export; tools/colmap_peer.sh)
#   cli/    small command-line programs (mavloc_cli: the image-pair matcher
#           behind mavloc-match; mavloc-geo, mavloc-inspect, mavloc-refine)
#   features/  the descriptor's comparison pattern: learning it (mavloc_features_tools,
#           mavloc-learn-pattern, writes common/features/brief_pattern.inc) and
#           scoring the extractor on oracle pairs (mavloc-score-oracle-pairs)
#   bench/  the benchmark program (MAVLOC_BENCHMARKS=ON; tools/bench.sh)

# One static library of the folder's non-program sources, linking `deps`.
function(mavloc_add_tools_library name folder)
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${folder}/*.cpp)
  list(FILTER sources EXCLUDE REGEX "_main\\.cpp$")
  add_library(${name} STATIC ${sources})
  target_link_libraries(${name} PUBLIC ${ARGN})
endfunction()

mavloc_add_tools_library(mavloc_synth synth mavloc_builder mavloc_geodesy mavloc_common)
mavloc_add_programs(tools/synth mavloc_synth)

mavloc_add_tools_library(mavloc_eval eval mavloc_builder mavloc_geodesy mavloc_common)
mavloc_add_programs(tools/eval mavloc_eval mavloc_runtime)

mavloc_add_tools_library(mavloc_peers peers mavloc_builder mavloc_geodesy mavloc_common opencv_calib3d opencv_features2d)
mavloc_add_programs(tools/peers mavloc_peers mavloc_eval)

mavloc_add_tools_library(mavloc_cli cli mavloc_builder mavloc_runtime mavloc_geodesy mavloc_common)
mavloc_add_programs(tools/cli mavloc_cli)

mavloc_add_tools_library(mavloc_features_tools features mavloc_features opencv_imgcodecs)
mavloc_add_programs(tools/features mavloc_features_tools)

if(MAVLOC_BENCHMARKS)
  add_subdirectory(bench)
endif()
