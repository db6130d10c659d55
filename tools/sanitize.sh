#!/usr/bin/env bash
# The test suite under AddressSanitizer + UndefinedBehaviorSanitizer
# (MAVLOC_SANITIZE=ON): builds only the test programs, the programs they run
# and the fuzz replays into build-asan/, then runs ctest there with every
# sanitizer report fatal. Arguments go to ctest:
#   tools/sanitize.sh              the whole suite
#   tools/sanitize.sh -LE slow     the quick part
# MAVLOC_SANITIZE_JOBS sets the build and ctest parallelism (default 2);
# MAVLOC_SANITIZE_TESTS="faults_test mavlink_test ..." builds and runs only
# those test programs (and the fuzz replays).
set -euo pipefail
cd "$(dirname "$0")/.."
JOBS="${MAVLOC_SANITIZE_JOBS:-2}"
BUILD_DIR=build-asan
tools/setup.sh --no-build
mkdir -p "$BUILD_DIR"
if [ ! -f "$BUILD_DIR/CMakeCache.txt" ]; then
  cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DMAVLOC_SANITIZE=ON >"$BUILD_DIR/configure.log" 2>&1 \
    || { cat "$BUILD_DIR/configure.log"; exit 1; }
fi
# Every tests/<area>_test.cpp binary (each depends on the programs it runs)
# and the fuzz replays.
if [ -n "${MAVLOC_SANITIZE_TESTS:-}" ]; then
  read -r -a TARGETS <<<"$MAVLOC_SANITIZE_TESTS"
else
  mapfile -t TARGETS < <(grep -o '^mavloc_test([a-z_]*' tests/CMakeLists.txt | sed 's/mavloc_test(//')
fi
# ctest runs the tests of the programs built (and the replays).
LABELS=$(printf '%s\n' "${TARGETS[@]}" | sed 's/_test$//' | paste -sd'|')
for t in tile_reader csv yaml image_decoder mavlink; do TARGETS+=("replay_$t"); done
# The program the LearnedPatternIsReproducible check (a CMake script, no
# test binary) runs.
[ -z "${MAVLOC_SANITIZE_TESTS:-}" ] && TARGETS+=(mavloc-learn-pattern)
start=$(date +%s)
cmake --build "$BUILD_DIR" -j "$JOBS" --target "${TARGETS[@]}" >"$BUILD_DIR/build.log" 2>&1 \
  || { grep -E "error" -A3 "$BUILD_DIR/build.log" | head -40; exit 1; }
echo "sanitize: built ${#TARGETS[@]} targets in $(( $(date +%s) - start )) s"
# halt_on_error: a UBSan report fails its test instead of scrolling by.
export ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-halt_on_error=1:print_stacktrace=1}"
start=$(date +%s)
cd "$BUILD_DIR"
status=0
ctest --output-on-failure -j "$JOBS" -L "^(${LABELS}|fuzz)$" "$@" || status=$?
echo "sanitize: ctest in $(( $(date +%s) - start )) s"
exit $status
