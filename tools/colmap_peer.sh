#!/usr/bin/env bash
# The COLMAP peer (issue 6, docs/peers.md): what a vision engineer would reach
# for instead of mavloc. A COLMAP model of the tile's regular cutouts with
# their KNOWN poses (features, matching, triangulation with fixed poses), then
# the flight's undistorted frames registered against it; their poses go back
# to a docs/dataset.md#poses that mavloc-eval scores.
#
#   tools/colmap_peer.sh --dataset DIR --work WORKDIR --flight ID --out poses.csv
#                        [--db TILE] [--colmap-work DIR] [--threads 2]
#                        [--pairs-per-frame 16] [--db-radius-m 30]
#                        [--min-inliers 30] [--reuse-model] [--dense-model]
#
#   --work         the builder's work directory of the tile (cutouts/ PNGs)
#   --db           the tile (default: WORKDIR without its ".work" suffix, the
#                  builder's default work directory of TILE being TILE.work)
#   --colmap-work  COLMAP's database, images and models (default: OUT.colmap);
#                  emptied first (but for the model with --reuse-model)
#   --min-inliers  COLMAP's --Mapper.abs_pose_min_num_inliers (its default 30)
#   --reuse-model  keep CDIR's model of an earlier run with the same tile and
#                  register the frames again (to try registration settings)
#   --dense-model  the fairer variant: no triangulation; every cutout keypoint
#                  gets its coordinate-map 3D point, as in mavloc's tile
#                  (the cutouts are still matched: COLMAP needs them connected)
#   programs from ${MAVLOC_BUILD_DIR:-build}/bin (mavloc-colmap-export).
#
# Time per frame (poses.csv `ms`) = wall time of the registration stage
# (query feature extraction + query matching + image_registrator) / frames;
# building the model is reported apart, as the builder's time is for mavloc.
# CPU seconds of COLMAP's processes are reported too (the machine is shared).
# Exit status: 0 done, 77 skipped (COLMAP not installed), 1 failure, 2 usage.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
BIN="${MAVLOC_BUILD_DIR:-$ROOT/build}/bin"
DATASET="" WORK="" FLIGHT="" OUT="" TILE="" CW="" THREADS=2 PAIRS=16 RADIUS=30 MIN_INLIERS=30 REUSE=0
usage() { sed -n '8,24p' "$0" >&2; }
DENSE=0
while [ $# -gt 0 ]; do
  case "$1" in
    --dataset) DATASET="$2"; shift 2 ;;
    --work) WORK="$2"; shift 2 ;;
    --flight) FLIGHT="$2"; shift 2 ;;
    --out) OUT="$2"; shift 2 ;;
    --db) TILE="$2"; shift 2 ;;
    --colmap-work) CW="$2"; shift 2 ;;
    --threads) THREADS="$2"; shift 2 ;;
    --pairs-per-frame) PAIRS="$2"; shift 2 ;;
    --db-radius-m) RADIUS="$2"; shift 2 ;;
    --min-inliers) MIN_INLIERS="$2"; shift 2 ;;
    --reuse-model) REUSE=1; shift ;;
    --dense-model) DENSE=1; shift ;;
    -h|--help) usage; exit 0 ;;
    *) echo "colmap_peer: unknown option $1" >&2; usage; exit 2 ;;
  esac
done
if [ -z "$DATASET" ] || [ -z "$WORK" ] || [ -z "$FLIGHT" ] || [ -z "$OUT" ]; then
  echo "colmap_peer: --dataset, --work, --flight and --out are required" >&2; usage; exit 2
fi
if ! command -v colmap >/dev/null 2>&1; then
  echo "colmap_peer: SKIPPED: COLMAP is not installed (Debian: apt-get install colmap); no poses written." >&2
  exit 77
fi
for tool in sqlite3 "$BIN/mavloc-colmap-export"; do
  command -v "$tool" >/dev/null 2>&1 || { echo "colmap_peer: $tool not found (sqlite3: apt-get install sqlite3; mavloc-colmap-export: build the tools)" >&2; exit 1; }
done
[ -n "$TILE" ] || TILE="${WORK%/}"; TILE="${TILE%.work}"
[ -f "$TILE" ] || { echo "colmap_peer: tile $TILE not found (give --db)" >&2; exit 1; }
[ -n "$CW" ] || CW="${OUT%.csv}.colmap"
FLIGHT_DIR="$DATASET/flights/$FLIGHT"
[ -f "$FLIGHT_DIR/frames.csv" ] || { echo "colmap_peer: $FLIGHT_DIR/frames.csv not found" >&2; exit 1; }

LOG="$CW/colmap.log"
if [ "$REUSE" = 1 ] && [ -f "$CW/database_model.db" ] && [ -d "$CW/sparse/triangulated" ]; then
  rm -rf "$CW/sparse/registered" "$CW/sparse/registered_txt" "$CW/database.db" "$CW/images/query"
  cp "$CW/database_model.db" "$CW/database.db"
else
  REUSE=0
  rm -rf "$CW"; mkdir -p "$CW/sparse"
fi
now() { date +%s.%N; }
cpu() {  # sets $1 to the CPU seconds (user + system) of this shell's finished children
  times >"$CW/.times"  # not in $(...): a subshell has its own (zero) counters
  printf -v "$1" '%s' "$(tail -1 "$CW/.times" | awk '{ n = 0; for (i = 1; i <= 2; ++i) { split($i, a, "m"); n += a[1] * 60 + a[2] } printf "%.2f", n }')"
}
run() {  # a COLMAP step; its chatter goes to the log, a failure shows its tail
  echo "colmap_peer: colmap $1" >&2
  if ! colmap "$@" >>"$LOG" 2>&1; then
    echo "colmap_peer: 'colmap $1' failed; last lines of $LOG:" >&2; tail -20 "$LOG" >&2; exit 1
  fi
}
SIFT_X=(--SiftExtraction.use_gpu 0 --SiftExtraction.num_threads "$THREADS")
SIFT_M=(--SiftMatching.use_gpu 0 --SiftMatching.num_threads "$THREADS")
FIXED=(--Mapper.ba_refine_focal_length 0 --Mapper.ba_refine_principal_point 0 --Mapper.ba_refine_extra_params 0)

# ---- the model: cutouts with known poses, triangulated -----------------------
T0=$(now); cpu C0
"$BIN/mavloc-colmap-export" prepare --db "$TILE" --work "$WORK" --flight "$FLIGHT_DIR" --out "$CW" \
  --pairs-per-frame "$PAIRS" --db-radius-m "$RADIUS"
if [ "$REUSE" = 0 ]; then
run feature_extractor --database_path "$CW/database.db" --image_path "$CW/images" \
  --image_list_path "$CW/db_list.txt" --ImageReader.camera_model PINHOLE --ImageReader.single_camera 1 \
  --ImageReader.camera_params "$(cat "$CW/db_camera.txt")" "${SIFT_X[@]}"
sqlite3 "$CW/database.db" "SELECT image_id, name, camera_id FROM images" >"$CW/db_ids.txt"
# Also with --dense-model: COLMAP's registrator only loads images that have
# verified matches, and aborts on a model image it did not load.
run matches_importer --database_path "$CW/database.db" --match_list_path "$CW/db_pairs.txt" \
  --match_type pairs "${SIFT_M[@]}"
if [ "$DENSE" = 1 ]; then
  sqlite3 "$CW/database.db" "SELECT image_id, rows, cols, hex(data) FROM keypoints" >"$CW/db_keypoints.txt"
  "$BIN/mavloc-colmap-export" dense --db "$TILE" --work "$WORK" --ids "$CW/db_ids.txt" \
    --keypoints "$CW/db_keypoints.txt" --out "$CW/sparse/triangulated"
else
  "$BIN/mavloc-colmap-export" model --db "$TILE" --ids "$CW/db_ids.txt" --out "$CW/sparse/known"
  mkdir -p "$CW/sparse/triangulated"
  run point_triangulator --database_path "$CW/database.db" --image_path "$CW/images" \
    --input_path "$CW/sparse/known" --output_path "$CW/sparse/triangulated" "${FIXED[@]}"
fi
cp "$CW/database.db" "$CW/database_model.db"
else
  echo "colmap_peer: reusing the model in $CW" >&2
fi
T1=$(now); cpu C1

# ---- registration of the flight's frames -------------------------------------
run feature_extractor --database_path "$CW/database.db" --image_path "$CW/images" \
  --image_list_path "$CW/query_list.txt" --ImageReader.camera_model PINHOLE --ImageReader.single_camera 1 \
  --ImageReader.camera_params "$(cat "$CW/query_camera.txt")" "${SIFT_X[@]}"
if [ -s "$CW/query_pairs.txt" ]; then
  run matches_importer --database_path "$CW/database.db" --match_list_path "$CW/query_pairs.txt" \
    --match_type pairs "${SIFT_M[@]}"
fi
mkdir -p "$CW/sparse/registered"
run image_registrator --database_path "$CW/database.db" --input_path "$CW/sparse/triangulated" \
  --output_path "$CW/sparse/registered" "${FIXED[@]}" --Mapper.abs_pose_min_num_inliers "$MIN_INLIERS"
T2=$(now); cpu C2
mkdir -p "$CW/sparse/registered_txt" "$CW/sparse/triangulated_txt"
run model_converter --input_path "$CW/sparse/registered" --output_path "$CW/sparse/registered_txt" --output_type TXT
run model_converter --input_path "$CW/sparse/triangulated" --output_path "$CW/sparse/triangulated_txt" --output_type TXT

FRAMES=$(($(wc -l <"$FLIGHT_DIR/frames.csv") - 1))
MS=$(awk -v a="$T1" -v b="$T2" -v n="$FRAMES" 'BEGIN { printf "%.1f", (b - a) * 1000 / (n > 0 ? n : 1) }')
"$BIN/mavloc-colmap-export" poses --db "$TILE" --flight "$FLIGHT_DIR" --model "$CW/sparse/registered_txt" \
  --out "$OUT" --ms-per-frame "$MS"
POINTS=$(grep -vc '^#' "$CW/sparse/triangulated_txt/points3D.txt" || true)
awk -v a="$T0" -v b="$T1" -v c="$T2" -v n="$FRAMES" -v p="$POINTS" -v t="$THREADS" \
    -v ca="$C0" -v cb="$C1" -v cc="$C2" 'BEGIN {
  printf "colmap_peer: model %.1f s wall, %.1f s CPU (%d points), registration %.1f s wall, %.1f s CPU for %d frames = %.0f ms wall, %.0f ms CPU per frame (%s threads)\n",
         b - a, cb - ca, p, c - b, cc - cb, n, (c - b) * 1000 / (n > 0 ? n : 1), (cc - cb) * 1000 / (n > 0 ? n : 1), t }' >&2
echo "colmap_peer: wrote $OUT (COLMAP files in $CW)" >&2
