#!/usr/bin/env bash
# Fuzzes the targets of tests/fuzz with libFuzzer (clang, ASan + UBSan).
#   tools/fuzz.sh [--minutes N] [target ...]     (default 10 minutes, all targets)
# Installs clang if missing, builds only the fuzz targets into build-fuzz/,
# runs each target for N minutes on one core from the repo's seed corpus
# (tests/fuzz/corpus/<target>) plus what earlier runs found
# (build-fuzz/fuzz/<target>/corpus), and prints per target the executions,
# the coverage (libFuzzer's cov and ft) and the crashes. A crash input is
# left in build-fuzz/fuzz/<target>/; once fixed, copy it to
# tests/fuzz/regressions/<target>/ so that ctest replays it (FuzzReplay.*).
set -euo pipefail
cd "$(dirname "$0")/.."
MINUTES=10
TARGETS=()
while [ $# -gt 0 ]; do
  case "$1" in
    --minutes) MINUTES="$2"; shift 2 ;;
    -h|--help) sed -n '2,11p' "$0"; exit 0 ;;
    *) TARGETS+=("$1"); shift ;;
  esac
done
[ ${#TARGETS[@]} -eq 0 ] && TARGETS=(tile_reader csv yaml image_decoder mavlink)

tools/setup.sh --no-build
if ! command -v clang++ >/dev/null; then
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends clang >/dev/null
fi

BUILD_DIR=build-fuzz
mkdir -p "$BUILD_DIR"
if [ ! -f "$BUILD_DIR/CMakeCache.txt" ]; then
  CC=clang CXX=clang++ cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DMAVLOC_FUZZ=ON \
    >"$BUILD_DIR/configure.log" 2>&1 || { cat "$BUILD_DIR/configure.log"; exit 1; }
fi
cmake --build "$BUILD_DIR" -j 2 --target "${TARGETS[@]/#/fuzz_}" >"$BUILD_DIR/build.log" 2>&1 \
  || { grep -E "error" -A3 "$BUILD_DIR/build.log" | head -40; exit 1; }

status=0
printf '%-14s %12s %8s %8s %8s\n' target executions cov ft crashes
for t in "${TARGETS[@]}"; do
  work="$BUILD_DIR/fuzz/$t"
  mkdir -p "$work/corpus"
  log="$work/last_run.log"
  # -rss_limit_mb: a target that needs more is a finding (a reader sizing
  # buffers from unchecked input).
  (cd "$work" && "../../bin/fuzz_$t" -max_total_time=$((MINUTES * 60)) -rss_limit_mb=2048 -timeout=20 \
      -print_final_stats=1 corpus "../../../tests/fuzz/corpus/$t" >"last_run.log" 2>&1) || status=1
  execs=$(grep -o 'stat::number_of_executed_units: [0-9]*' "$log" | grep -o '[0-9]*$' || echo 0)
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | grep -o '[0-9]*' || echo 0)
  ft=$(grep -o 'ft: [0-9]*' "$log" | tail -1 | grep -o '[0-9]*' || echo 0)
  crashes=$(find "$work" -maxdepth 1 \( -name 'crash-*' -o -name 'leak-*' -o -name 'timeout-*' -o -name 'oom-*' \) | wc -l)
  printf '%-14s %12s %8s %8s %8s\n' "$t" "$execs" "$cov" "$ft" "$crashes"
done
exit $status
