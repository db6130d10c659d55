#!/usr/bin/env bash
# Benchmarks of issue 6, end to end, and BENCHMARKS.md regenerated from them.
#   tools/bench.sh [--preset tiny|small|zurich] [--out DIR] [--trials N]
#                  [--no-solvers] [--no-peers] [--no-colmap] [--seed-max-frames N]
#                  [--reuse-peers] [--report-only] [--repeats N]
# Builds with -DMAVLOC_BENCHMARKS=ON into build-bench/ (MAVLOC_BENCH_BUILD_DIR
# overrides), synthesizes and builds the preset under DIR (default out/bench)
# if missing, runs every mavloc-bench subcommand pinned to cores 0,1
# (taskset), the peers when their programs exist (mavloc-seed-baseline,
# tools/colmap_peer.sh + colmap), writes the tables to DIR/tables_<preset>/
# and regenerates BENCHMARKS.md at the repo root from every preset's tables
# found under DIR (--report-only: only that; --reuse-peers: keep the peers'
# poses.csv of an earlier run of this preset instead of running them again;
# --repeats N: each runtime configuration run N times, alternated). docs/benchmarks.md explains the
# tables; tools/bench/notes.md (hand-written: why a target is missed and what
# would close it) is copied into BENCHMARKS.md.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
ARGS="$*"
PRESET=tiny
OUT="$ROOT/out/bench"
TRIALS=30
SOLVERS=1
PEERS=1
COLMAP=1
REPORT_ONLY=0
REUSE_PEERS=0
SEED_MAX_FRAMES=0
while [ $# -gt 0 ]; do
  case "$1" in
    --preset) PRESET="$2"; shift 2 ;;
    --out) OUT="$2"; shift 2 ;;
    --trials) TRIALS="$2"; shift 2 ;;
    --no-solvers) SOLVERS=0; shift ;;
    --no-peers) PEERS=0; shift ;;
    --no-colmap) COLMAP=0; shift ;;
    --report-only) REPORT_ONLY=1; shift ;;
    --reuse-peers) REUSE_PEERS=1; shift ;;
    --seed-max-frames) SEED_MAX_FRAMES="$2"; shift 2 ;;
    --repeats) REPEATS="$2"; shift 2 ;;
    -h|--help) sed -n 2,17p "$0"; exit 0 ;;
    *) echo "bench: unknown option $1" >&2; exit 2 ;;
  esac
done
case "$PRESET" in tiny|small|zurich) ;; *) echo "bench: --preset tiny|small|zurich" >&2; exit 2 ;; esac
mkdir -p "$OUT"
OUT="$(cd "$OUT" && pwd)"
BUILD="${MAVLOC_BENCH_BUILD_DIR:-$ROOT/build-bench}"
BIN="$BUILD/bin"
LOAD_START="$(cut -d' ' -f1-3 /proc/loadavg)"
PIN=()
if command -v taskset >/dev/null 2>&1 && [ "$(nproc)" -ge 2 ]; then PIN=(taskset -c 0,1); fi
RUN_PIN="${PIN[*]:-}"
FLIGHT=flight_00

if [ "$REPORT_ONLY" = 0 ]; then

# ---- build ----
TARGETS=(mavloc-bench mavloc-synth mavloc-build mavloc-localize mavloc-eval)
[ -f "$ROOT/tools/seed_baseline_main.cpp" ] && TARGETS+=(mavloc-seed-baseline)
[ -f "$ROOT/tools/colmap_export_main.cpp" ] && TARGETS+=(mavloc-colmap-export)
echo "bench: building ${TARGETS[*]} into $BUILD"
cmake -S "$ROOT" -B "$BUILD" -DCMAKE_BUILD_TYPE=Release -DMAVLOC_BENCHMARKS=ON -DMAVLOC_TESTS=OFF >"$OUT/configure.log" 2>&1 \
  || { tail -30 "$OUT/configure.log"; echo "bench: configure failed" >&2; exit 1; }
cmake --build "$BUILD" -j "$(nproc)" --target "${TARGETS[@]}" >"$OUT/build.log" 2>&1 \
  || { grep -E "error" -A3 "$OUT/build.log" | head -40; echo "bench: build failed ($OUT/build.log)" >&2; exit 1; }

# ---- data ----
DATA="$OUT/$PRESET"
TILE="$OUT/$PRESET.mavdb"
WORK="$OUT/$PRESET.work"
if [ ! -f "$DATA/dataset.json" ]; then
  echo "bench: synthesizing $PRESET into $DATA"
  "$BIN/mavloc-synth" --preset "$PRESET" --seed 1 --out "$DATA" >"$OUT/synth_$PRESET.log" 2>&1
fi
if [ ! -f "$TILE" ]; then
  echo "bench: building the tile $TILE (work $WORK)"
  "${PIN[@]}" "$BIN/mavloc-build" "$DATA" --out "$TILE" --work "$WORK" >"$OUT/build_$PRESET.log" 2>&1
fi
TABLES="$OUT/tables_$PRESET"
mkdir -p "$TABLES"
{
  echo "preset=$PRESET"
  echo "date_utc=$(date -u +%Y-%m-%dT%H:%M:%SZ)"
  echo "git=$(git -C "$ROOT" describe --always --dirty 2>/dev/null || echo unknown)"
  echo "load_at_start=$LOAD_START"
  echo "args=$(echo "$ARGS" | sed 's/--out [^ ]*//; s/  */ /g; s/^ //; s/ $//')"
} >"$TABLES/run.txt"

# ---- mavloc-bench subcommands ----
if [ "$SOLVERS" = 1 ]; then
  echo "bench: solvers ($TRIALS trials per row)"
  "${PIN[@]}" "$BIN/mavloc-bench" solvers --trials "$TRIALS" --out "$OUT/tables_solvers" >/dev/null
  { echo "trials=$TRIALS"; echo "date_utc=$(date -u +%Y-%m-%dT%H:%M:%SZ)"; echo "load_at_start=$LOAD_START"; } \
    >"$OUT/tables_solvers/run.txt"
fi
echo "bench: mavlink (pose known -> ODOMETRY on the wire)"
mkdir -p "$OUT/tables_mavlink"
"${PIN[@]}" "$BIN/mavloc-bench" mavlink --out "$OUT/tables_mavlink" >/dev/null 2>&1
{ echo "date_utc=$(date -u +%Y-%m-%dT%H:%M:%SZ)"; echo "load_at_start=$LOAD_START"; } >"$OUT/tables_mavlink/run.txt"
echo "bench: runtime on $PRESET/$FLIGHT"
"${PIN[@]}" "$BIN/mavloc-bench" runtime --db "$TILE" --flight "$DATA/flights/$FLIGHT" --dataset "$DATA" --out "$TABLES" \
  --repeats "${REPEATS:-1}" >/dev/null
echo "bench: builder"
"${PIN[@]}" "$BIN/mavloc-bench" builder --work "$WORK" --db "$TILE" --out "$TABLES" >/dev/null

# ---- peers ----
METHODS=(--method "mavloc=$TABLES/runtime_poses_1t.csv" --note "mavloc=1 thread, default profile (budget 200 ms, tracking on)"
         --method "mavloc-unlimited=$TABLES/runtime_poses_1t_unlimited.csv" --note "mavloc-unlimited=1 thread, budget unlimited (--deterministic)"
         --method "mavloc-2threads=$TABLES/runtime_poses_2t.csv" --note "mavloc-2threads=2 threads, budget 200 ms; ms includes the wait in the ring")
[ "$REUSE_PEERS" = 1 ] || rm -f "$TABLES/peers.txt"
if [ "$PEERS" = 1 ] && [ "$REUSE_PEERS" = 1 ] && [ -f "$TABLES/seed_poses.csv" ]; then
  echo "bench: seed baseline: poses of an earlier run reused (--reuse-peers)"
  METHODS+=(--method "seed=$TABLES/seed_poses.csv" --note "seed=stock OpenCV ASIFT, cutout features cached")
elif [ "$PEERS" = 1 ] && [ -x "$BIN/mavloc-seed-baseline" ]; then
  echo "bench: seed baseline (stock OpenCV ASIFT + FLANN + EPnP RANSAC; slow by design)"
  EXTRA=()
  [ "$SEED_MAX_FRAMES" -gt 0 ] && EXTRA=(--max-frames "$SEED_MAX_FRAMES")
  if "${PIN[@]}" "$BIN/mavloc-seed-baseline" --db "$TILE" --work "$WORK" --flight "$DATA/flights/$FLIGHT" \
       --out "$TABLES/seed_poses.csv" "${EXTRA[@]}" >"$TABLES/seed_baseline.log" 2>&1; then
    METHODS+=(--method "seed=$TABLES/seed_poses.csv" --note "seed=stock OpenCV ASIFT, cutout features cached")
    grep -h -A3 "^mavloc-seed-baseline: .* frames, .* ok" "$TABLES/seed_baseline.log" | sed 's/^mavloc-seed-baseline: //; s/^ *//; s/^/bench: seed baseline: /' >>"$TABLES/peers.txt" || true
  else
    echo "bench: the seed baseline failed, see $TABLES/seed_baseline.log" | tee -a "$TABLES/peers.txt"
  fi
else
  echo "bench: seed baseline skipped (no $BIN/mavloc-seed-baseline: tools/seed_baseline_main.cpp not there yet)" | tee -a "$TABLES/peers.txt"
fi
if [ "$PEERS" = 1 ] && [ "$COLMAP" = 1 ] && [ "$REUSE_PEERS" = 1 ] && [ -f "$TABLES/colmap_poses.csv" ]; then
  echo "bench: COLMAP peer: poses of an earlier run reused (--reuse-peers)"
  METHODS+=(--method "colmap=$TABLES/colmap_poses.csv" --note "colmap=COLMAP 3.8 CPU, 2 threads; ms = registration wall / frames")
elif [ "$PEERS" = 1 ] && [ "$COLMAP" = 1 ] && [ -x "$ROOT/tools/colmap_peer.sh" ] && command -v colmap >/dev/null 2>&1; then
  echo "bench: COLMAP peer (slow on 2 cores)"
  set +e
  MAVLOC_BUILD_DIR="$BUILD" "${PIN[@]}" "$ROOT/tools/colmap_peer.sh" --dataset "$DATA" --work "$WORK" --flight "$FLIGHT" \
    --db "$TILE" --out "$TABLES/colmap_poses.csv" --colmap-work "$OUT/$PRESET.colmap" >"$TABLES/colmap_peer.log" 2>&1
  rc=$?
  set -e
  if [ "$rc" = 0 ]; then
    METHODS+=(--method "colmap=$TABLES/colmap_poses.csv" --note "colmap=COLMAP 3.8 CPU, 2 threads; ms = registration wall / frames")
    grep -h "^colmap_peer: model" "$TABLES/colmap_peer.log" | sed 's/^colmap_peer: /bench: COLMAP /' >>"$TABLES/peers.txt" || true
  elif [ "$rc" = 77 ]; then
    echo "bench: COLMAP peer skipped (colmap_peer.sh: COLMAP not installed)" | tee -a "$TABLES/peers.txt"
  else
    echo "bench: the COLMAP peer failed (exit $rc), see $TABLES/colmap_peer.log" | tee -a "$TABLES/peers.txt"
  fi
else
  echo "bench: COLMAP peer skipped (--no-peers / --no-colmap, or no tools/colmap_peer.sh / colmap program: tools/setup.sh --bench)" | tee -a "$TABLES/peers.txt"
fi
# Mean CPU ms per frame (process CPU, all threads), where each program reports it.
cpu_of() { [ -f "$2" ] && sed -n "$3" "$2" | tail -1; }
for spec in "mavloc runtime_cpu.txt s/^runtime_poses_1t.csv //p" \
            "mavloc-unlimited runtime_cpu.txt s/^runtime_poses_1t_unlimited.csv //p" \
            "mavloc-2threads runtime_cpu.txt s/^runtime_poses_2t.csv //p" \
            "seed seed_baseline.log s/.*CPU median [0-9.]* ms, mean \([0-9.]*\) ms.*/\1/p" \
            "colmap colmap_peer.log s/.* \([0-9.]*\) ms CPU per frame.*/\1/p"; do
  read -r name file expr <<<"$spec"
  v="$(cpu_of "$name" "$TABLES/$file" "$expr" || true)"
  [ -n "$v" ] && METHODS+=(--cpu "$name=$v")
done
COMMON=()
[ "$SEED_MAX_FRAMES" -gt 0 ] && COMMON=(--common-frames)
"$BIN/mavloc-bench" compare --dataset "$DATA" --flight "$FLIGHT" "${METHODS[@]}" "${COMMON[@]}" --out "$TABLES" >/dev/null
fi  # REPORT_ONLY

# ---- BENCHMARKS.md ----
MODEL="$(lscpu | sed -n 's/^Model name: *//p' | head -1)"
CPUS="$(lscpu | sed -n 's/^CPU(s): *//p' | head -1)"
CORES="$(lscpu | sed -n 's/^Core(s) per socket: *//p' | head -1)"
MEM="$(awk '/MemTotal/ {printf "%.1f GB", $2 / 1048576}' /proc/meminfo)"
DOC="$ROOT/BENCHMARKS.md"
{
  cat <<HEAD
# Benchmarks

Generated by \`tools/bench.sh\` (mavloc-bench, tools/bench/); do not edit by
hand: rerun the commands below. What each table means: docs/benchmarks.md.

## Machine

- CPU: $MODEL, $CPUS CPU(s), $CORES core(s) per socket, \`nproc\` = $(nproc), $MEM RAM
- every run pinned to cores 0,1 (\`${RUN_PIN:-no taskset}\`); the machine is shared by the
  team (the load average at the start of each preset's run is in its heading;
  2 means the two cores are busy). Wall times move with the load; the solver
  table uses process CPU time, and ratios come from interleaved runs in the
  same process, so they are steadier than the absolute figures.

## Targets (issue 6) and where they stand

The flight comparison tables below state each target with its verdict: mavloc
>= 30x faster per frame than the stock-OpenCV seed pipeline at recall at least
as high; ahead of COLMAP on recall@(5 m, 10 deg) and time per frame; our
robust PnP at least as fast as OpenCV USAC MAGSAC++ at equal or better
accuracy. The seed thesis' own figures (3.2 s per frame on an 8-core laptop,
45% of frames recognised at 100% precision; DESIGN.md) stand in every
comparison table as the historical anchor.

HEAD
  if [ -f "$ROOT/tools/bench/notes.md" ]; then cat "$ROOT/tools/bench/notes.md"; echo; fi
  for p in tiny small zurich; do
    T="$OUT/tables_$p"
    [ -f "$T/runtime.md" ] || continue
    echo "## Preset $p ($(grep -h '^date_utc=' "$T/run.txt" | cut -d= -f2), git $(grep -h '^git=' "$T/run.txt" | cut -d= -f2), load average at start $(grep -h '^load_at_start=' "$T/run.txt" | cut -d= -f2))"
    echo
    RARGS="$(sed -n 's/^args=//p' "$T/run.txt")"
    echo "Rerun: \`tools/bench.sh ${RARGS:---preset $p}\` (all of the below), or one table:"
    echo
    echo '```sh'
    echo "$RUN_PIN build-bench/bin/mavloc-bench runtime --db out/bench/$p.mavdb --flight out/bench/$p/flights/$FLIGHT --dataset out/bench/$p --out out/bench/tables_$p"
    echo "$RUN_PIN build-bench/bin/mavloc-bench builder --work out/bench/$p.work --db out/bench/$p.mavdb --out out/bench/tables_$p"
    echo "build-bench/bin/mavloc-bench compare --dataset out/bench/$p --flight $FLIGHT --method mavloc=out/bench/tables_$p/runtime_poses_1t.csv [--method seed=...] [--method colmap=...]"
    echo '```'
    echo
    if [ -f "$T/peers.txt" ]; then sed 's/^bench: /- /' "$T/peers.txt"; echo; fi
    for f in "$T"/compare_*.md "$T/runtime.md" "$T/builder.md"; do
      [ -f "$f" ] && { sed 's/^### /### /' "$f"; echo; }
    done
  done
  if [ -f "$OUT/tables_solvers/solvers.md" ]; then
    echo "## Robust PnP solvers ($(sed -n 's/^date_utc=//p' "$OUT/tables_solvers/run.txt"), load average at start $(sed -n 's/^load_at_start=//p' "$OUT/tables_solvers/run.txt"))"
    echo
    echo "Rerun: \`$RUN_PIN build-bench/bin/mavloc-bench solvers --trials $(sed -n 's/^trials=//p' "$OUT/tables_solvers/run.txt") --out out/bench/tables_solvers\`"
    echo
    cat "$OUT/tables_solvers/solvers.md"
  fi
  if [ -f "$OUT/tables_mavlink/mavlink.md" ]; then
    echo
    echo "## MAVLink link ($(sed -n 's/^date_utc=//p' "$OUT/tables_mavlink/run.txt"), load average at start $(sed -n 's/^load_at_start=//p' "$OUT/tables_mavlink/run.txt"))"
    echo
    echo "Rerun: \`$RUN_PIN build-bench/bin/mavloc-bench mavlink --out out/bench/tables_mavlink\`"
    echo
    sed 's/^## /### /' "$OUT/tables_mavlink/mavlink.md"
  fi
} >"$DOC.tmp"
# Never commit a machine path: the tables name the output folder relatively.
sed -i "s#$OUT#out/bench#g; s#$ROOT/##g" "$DOC.tmp"
mv "$DOC.tmp" "$DOC"
echo "bench: wrote $DOC"
