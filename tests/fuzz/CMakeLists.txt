# Fuzz targets: tests/fuzz/<name>_fuzz.cpp, each an LLVMFuzzerTestOneInput.
# Always built as replay programs (replay_main.cpp), which ctest runs over
# the seed corpus and every input that once failed (corpus/<name>/,
# regressions/<name>/), label `fuzz`. With -DMAVLOC_FUZZ=ON (clang, set by
# tools/fuzz.sh) also as libFuzzer programs fuzz_<name>.
set(MAVLOC_FUZZ_TARGETS tile_reader csv yaml image_decoder mavlink)
foreach(name IN LISTS MAVLOC_FUZZ_TARGETS)
  add_executable(replay_${name} ${name}_fuzz.cpp replay_main.cpp)
  target_link_libraries(replay_${name} PRIVATE mavloc_runtime)
  add_test(NAME FuzzReplay.${name}
           COMMAND replay_${name} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name} ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${name})
  set_tests_properties(FuzzReplay.${name} PROPERTIES LABELS fuzz TIMEOUT 300)
  if(MAVLOC_FUZZ)
    add_executable(fuzz_${name} ${name}_fuzz.cpp)
    target_link_libraries(fuzz_${name} PRIVATE mavloc_runtime)
    target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  endif()
endforeach()
