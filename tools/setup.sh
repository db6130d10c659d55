#!/usr/bin/env bash
# Installs the Debian packages mavloc needs (only the missing ones; quiet when
# all are there) and builds the project into build/.
#   tools/setup.sh [--bench | --no-install] [--no-build] [extra cmake -D options...]
# --bench also installs the benchmark peers (OpenGV, COLMAP) for mavloc-bench
# and tools/bench.sh; the default install (CI) does not need them.
# --no-install only builds (tools/cross-arm64.sh, which installs its own).
set -euo pipefail
cd "$(dirname "$0")/.."
BENCH_PEERS=0
INSTALL=1
if [ "${1:-}" = "--bench" ]; then BENCH_PEERS=1; shift; fi
if [ "${1:-}" = "--no-install" ]; then INSTALL=0; shift; fi

PACKAGES=(
  build-essential cmake pkg-config
  libopencv-dev libeigen3-dev libopenimageio-dev libopenexr-dev libembree-dev
  libflatbuffers-dev flatbuffers-compiler libgeographiclib-dev
  openimageio-tools libproj-dev proj-bin proj-data libv4l-dev libturbojpeg0-dev libpng-dev libgtest-dev libbenchmark-dev
)
if [ "$BENCH_PEERS" = 1 ]; then PACKAGES+=(libopengv-dev colmap); fi
# node and npm run the independent MAVLink decoder of the tests (node-mavlink,
# tests/mavlink/); any node install that provides both will do.
if ! command -v node >/dev/null || ! command -v npm >/dev/null; then PACKAGES+=(nodejs npm); fi

missing=()
[ "$INSTALL" = 1 ] || PACKAGES=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${#missing[@]} Debian packages: ${missing[*]}"
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

[ "${1:-}" = "--no-build" ] && exit 0

BUILD_DIR="${MAVLOC_BUILD_DIR:-build}"
mkdir -p "$BUILD_DIR"
if [ ! -f "$BUILD_DIR/CMakeCache.txt" ] || [ $# -gt 0 ]; then
  cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=Release "$@" >"$BUILD_DIR/configure.log" 2>&1 \
    || { cat "$BUILD_DIR/configure.log"; echo "setup: cmake configure failed" >&2; exit 1; }
fi
echo "setup: building into $BUILD_DIR (log: $BUILD_DIR/build.log)"
if ! cmake --build "$BUILD_DIR" -j "$(nproc)" >"$BUILD_DIR/build.log" 2>&1; then
  grep -E "error|Error" -A3 "$BUILD_DIR/build.log" | head -60
  echo "setup: build failed, see $BUILD_DIR/build.log" >&2
  exit 1
fi
echo "setup: built into $BUILD_DIR/bin"
