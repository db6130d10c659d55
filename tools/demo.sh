#!/usr/bin/env bash
# The main job end to end on the built-in sample: synthesize the sample city,
# build its tile, localize its flight, print the accuracy table.
#   tools/demo.sh [--preset small|tiny|zurich] [--seed N] [--out DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
PRESET=small
SEED=1
OUT=out
while [ $# -gt 0 ]; do
  case "$1" in
    --preset) PRESET="$2"; shift 2 ;;
    --seed) SEED="$2"; shift 2 ;;
    --out) OUT="$2"; shift 2 ;;
    -h|--help) sed -n '2,4p' "$0"; exit 0 ;;
    *) echo "demo: unknown option $1" >&2; exit 2 ;;
  esac
done

tools/setup.sh
BIN="${MAVLOC_BUILD_DIR:-build}/bin"
DATA="$OUT/$PRESET"
TILE="$OUT/$PRESET.mavdb"
WORK="$OUT/$PRESET.work"
mkdir -p "$OUT"
for program in mavloc-synth mavloc-build mavloc-inspect mavloc-localize mavloc-eval; do
  [ -x "$BIN/$program" ] || { echo "demo: $BIN/$program was not built (tools/setup.sh)" >&2; exit 1; }
done

stage() { echo; echo "=== $* ==="; }

stage "1/4 synthesize the '$PRESET' city (seed $SEED) into $DATA"
START=$SECONDS
"$BIN/mavloc-synth" --preset "$PRESET" --seed "$SEED" --out "$DATA"
echo "demo: synthesized in $((SECONDS - START)) s"

stage "2/4 build the tile $TILE"
START=$SECONDS
"$BIN/mavloc-build" "$DATA" --out "$TILE" --work "$WORK"
echo "demo: built in $((SECONDS - START)) s"
"$BIN/mavloc-inspect" "$TILE"

for flight_dir in "$DATA"/flights/*/; do
  flight=$(basename "$flight_dir")
  stage "3/4 localize flight '$flight'"
  "$BIN/mavloc-localize" --db "$TILE" --flight "$flight_dir" --out "$OUT/$PRESET.$flight.poses.csv"
  stage "4/4 accuracy of flight '$flight' against the ground truth"
  "$BIN/mavloc-eval" --dataset "$DATA" --flight "$flight" --poses "$OUT/$PRESET.$flight.poses.csv"
done
