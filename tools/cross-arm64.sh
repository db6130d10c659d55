#!/usr/bin/env bash
# The onboard runtime cross built for arm64 (aarch64 companion computers) on a
# Debian 12 x86-64 machine, and its tests run there under qemu user emulation
# (docs/aarch64.md).
#   tools/cross-arm64.sh [--test] [extra cmake -D options...]
# Installs what is missing (the arm64 architecture, the cross compiler, the
# :arm64 development packages of the runtime's dependencies, qemu-user-static),
# and refuses if apt would remove a package for them. Builds mavloc-localize
# and the runtime's test programs into build-arm64/ (MAVLOC_ARM64_BUILD_DIR)
# with tools/setup.sh, cmake/toolchains/aarch64-linux-gnu.cmake and
# -DMAVLOC_RUNTIME_ONLY=ON.
# --test then runs them under qemu (ctest) and localizes the tiny world with
# the arm64 program against a tile the native build made (build/, tools/setup.sh,
# MAVLOC_BUILD_DIR): its poses must equal the native program's.
set -euo pipefail
cd "$(dirname "$0")/.."
RUN_TESTS=0
if [ "${1:-}" = "--test" ]; then RUN_TESTS=1; shift; fi

NATIVE_PACKAGES=(crossbuild-essential-arm64 qemu-user-static cmake pkg-config flatbuffers-compiler libeigen3-dev)
ARM64_PACKAGES=(libopencv-core-dev libopencv-imgproc-dev libflatbuffers-dev libturbojpeg0-dev libpng-dev libv4l-dev
                libgtest-dev)
installed() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q "install ok installed"; }
missing=()
for p in "${NATIVE_PACKAGES[@]}"; do installed "$p" || missing+=("$p"); done
for p in "${ARM64_PACKAGES[@]}"; do installed "$p:arm64" || missing+=("$p:arm64"); done
if [ ${#missing[@]} -gt 0 ]; then
  echo "cross-arm64: installing ${#missing[@]} Debian packages: ${missing[*]}"
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  if ! dpkg --print-foreign-architectures | grep -qx arm64; then $SUDO dpkg --add-architecture arm64; fi
  $SUDO apt-get update -qq
  # Multiarch packages of one library must be of one version on both sides,
  # so apt may upgrade native ones; it must never remove one.
  if ! plan=$(apt-get -s install --no-install-recommends "${missing[@]}" 2>&1); then
    echo "$plan" >&2
    echo "cross-arm64: apt cannot install ${missing[*]}" >&2
    exit 1
  fi
  if grep '^Remv' <<<"$plan" >&2; then
    echo "cross-arm64: apt would remove the packages above to install ${missing[*]}; nothing installed" >&2
    exit 1
  fi
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

BUILD_DIR="${MAVLOC_ARM64_BUILD_DIR:-build-arm64}"
START=$SECONDS
MAVLOC_BUILD_DIR="$BUILD_DIR" tools/setup.sh --no-install \
  -DCMAKE_TOOLCHAIN_FILE="$PWD/cmake/toolchains/aarch64-linux-gnu.cmake" -DMAVLOC_RUNTIME_ONLY=ON "$@"
echo "cross-arm64: configured and built in $((SECONDS - START)) s"
[ "$RUN_TESTS" = 1 ] || exit 0

# ---- under qemu -------------------------------------------------------------
command -v qemu-aarch64-static >/dev/null || { echo "cross-arm64: qemu-aarch64-static missing" >&2; exit 1; }
echo "cross-arm64: the arm64 tests under qemu (ctest in $BUILD_DIR)"
# All but one: the Monte Carlo covariance's statistical consistency check
# solves thousands of EPnP subsets, 68 of the suite's 178 s under qemu,
# while its solvers run in the other pnp and ransac cases.
START=$SECONDS
(cd "$BUILD_DIR" && ctest --output-on-failure -j "$(nproc)" -E '^PoseCovariance\.AnalyticAndMonteCarloAreConsistent$')
echo "cross-arm64: ctest under qemu in $((SECONDS - START)) s"

# The tiny world localized by the arm64 program against the tile the native
# build made, and by the native program; --deterministic, one thread.
NATIVE_BIN="${MAVLOC_BUILD_DIR:-build}/bin"
for program in mavloc-synth mavloc-build mavloc-localize; do
  [ -x "$NATIVE_BIN/$program" ] || { echo "cross-arm64: --test needs the native $NATIVE_BIN/$program (tools/setup.sh)" >&2; exit 1; }
done
WORLD="$BUILD_DIR/tiny_world"
mkdir -p "$WORLD"
# The native test suite's tiny world (tests/tiny_world.h: seed 1, the
# product's default build options) if it was made by the current programs,
# else one made here the same way, again only when the programs are newer.
SUITE_WORLD="${MAVLOC_BUILD_DIR:-build}/test_data/end_to_end"
START=$SECONDS
if [ -f "$SUITE_WORLD/complete" ] && [ "$SUITE_WORLD/complete" -nt "$NATIVE_BIN/mavloc-build" ] \
   && [ "$SUITE_WORLD/complete" -nt "$NATIVE_BIN/mavloc-synth" ]; then
  DATASET="$SUITE_WORLD/tiny"
  TILE="$SUITE_WORLD/tiny.mavdb"
  echo "cross-arm64: the native test suite's tiny world and tile ($SUITE_WORLD)"
else
  DATASET="$WORLD/tiny"
  TILE="$WORLD/tiny.mavdb"
  if [ ! -f "$TILE" ] || [ "$NATIVE_BIN/mavloc-build" -nt "$TILE" ] || [ "$NATIVE_BIN/mavloc-synth" -nt "$TILE" ]; then
    echo "cross-arm64: the tiny world and its tile, natively ($WORLD)"
    rm -rf "$DATASET" "$TILE" "$WORLD/work"
    "$NATIVE_BIN/mavloc-synth" --preset tiny --seed 1 --out "$DATASET" >"$WORLD/synth.log" 2>&1 \
      || { cat "$WORLD/synth.log"; exit 1; }
    "$NATIVE_BIN/mavloc-build" "$DATASET" --out "$TILE" --work "$WORLD/work" >"$WORLD/build.log" 2>&1 \
      || { cat "$WORLD/build.log"; exit 1; }
    echo "cross-arm64: made in $((SECONDS - START)) s"
  fi
fi
FLIGHT="$DATASET/flights/flight_00"
run_localize() {  # <label> <program...>
  local label=$1; shift
  "$@" --db "$TILE" --flight "$FLIGHT" --out "$WORLD/poses_$label.csv" --deterministic --threads 1 \
    >"$WORLD/localize_$label.log" 2>&1 || { cat "$WORLD/localize_$label.log"; exit 1; }
}
START=$SECONDS
run_localize native "$NATIVE_BIN/mavloc-localize"
run_localize arm64 qemu-aarch64-static "$BUILD_DIR/bin/mavloc-localize"
echo "cross-arm64: tiny localized natively and under qemu in $((SECONDS - START)) s"
# A row per frame from both, some of them fixes, and every field but the
# measured ms column (the last) the same text.
frames=$(($(wc -l <"$FLIGHT/frames.csv") - 1))
for label in native arm64; do
  rows=$(($(wc -l <"$WORLD/poses_$label.csv") - 1))
  last=$(head -1 "$WORLD/poses_$label.csv" | awk -F, '{ print $NF }')
  [ "$rows" = "$frames" ] && [ "$last" = ms ] \
    || { echo "cross-arm64: $WORLD/poses_$label.csv: $rows rows for $frames frames, last column '$last'" >&2; exit 1; }
done
ok=$(awk -F, '$3 == "ok"' "$WORLD/poses_native.csv" | wc -l)
[ "$ok" -gt 0 ] || { echo "cross-arm64: no ok fix in $WORLD/poses_native.csv" >&2; exit 1; }
without_ms() { awk -F, -v OFS=, '{ NF--; print }' "$1"; }
if ! diff <(without_ms "$WORLD/poses_native.csv") <(without_ms "$WORLD/poses_arm64.csv") >"$WORLD/poses.diff"; then
  head -20 "$WORLD/poses.diff"
  echo "cross-arm64: the arm64 poses of tiny differ from the native ones ($WORLD/poses.diff)" >&2
  exit 1
fi
echo "cross-arm64: tiny flight_00, $frames frames ($ok fixes): the arm64 poses equal the native ones"
