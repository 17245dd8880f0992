#!/usr/bin/env bash
# One frame per randomisation effect of the built-in simulator, through `ducklane inspect`: shows
# what each effect does to the picture and to lane detection, effect by effect, for one seed.
#
# usage: tools/sim-effects.sh [-b BINARY] [-m MAP] [-s SECONDS] OUTDIR
#   BINARY   ducklane to use (default target/release/ducklane)
#   MAP      built-in map or map file (default town: it has intersections with red stop lines)
#   SECONDS  when in the run the frame is taken (default 2)
# For each of none, the visual effects one at a time, and all: OUTDIR/EFFECT/frame.png (the
# camera frame), OUTDIR/EFFECT/inspect/*.png (every stage of lane detection, lines.png last) and
# one line of the summary on stdout (found markings, heading, offset). The same seed throughout,
# so each effect is the only change from `none`. inspect runs with the default calibration: on
# `lens` and `all` it shows what an uncalibrated lens does to the estimate.
set -euo pipefail
bin=target/release/ducklane
map=town
seconds=2
while getopts "b:m:s:" opt; do
  case $opt in
    b) bin=$OPTARG ;;
    m) map=$OPTARG ;;
    s) seconds=$OPTARG ;;
    *) sed -n '2,13p' "$0" >&2; exit 2 ;;
  esac
done
shift $((OPTIND - 1))
[ $# -eq 1 ] || { sed -n '2,13p' "$0" >&2; exit 2; }
out=$1
[ -x "$bin" ] || { echo "sim-effects: no executable $bin (build it, or pass -b)" >&2; exit 2; }
mkdir -p "$out"

effects=(none colour texture light floor lens mount all)
printf '%-8s %-6s %-6s %10s %10s\n' effect yellow white heading offset
for e in "${effects[@]}"; do
  dir=$out/$e
  rm -rf "$dir"
  mkdir -p "$dir"
  "$bin" --log warn sim --map "$map" --runs 1 --seconds "$seconds" --randomize="$e" \
    --record "$dir/run.log" >"$dir/sim.txt" || true # leaving the lane early still records
  "$bin" --log warn export "$dir/run.log" --out "$dir/export" >/dev/null
  frame=$(ls "$dir/export/frames" | tail -n 1)
  cp "$dir/export/frames/$frame" "$dir/frame.png"
  "$bin" --log warn inspect "$dir/frame.png" --out "$dir/inspect" >"$dir/estimate.json"
  python3 - "$e" "$dir/estimate.json" <<'EOF'
import json, sys
e = json.load(open(sys.argv[2]))
deg = lambda r: f"{r * 57.29578:+.1f} deg" if r is not None else "-"
cm = lambda m: f"{m * 100:+.1f} cm" if m is not None else "-"
print(f"{sys.argv[1]:<8} {str(e['found']['yellow']):<6} {str(e['found']['white']):<6} "
      f"{deg(e.get('heading_rad')):>10} {cm(e.get('offset_m')):>10}")
EOF
  rm -rf "$dir/export" "$dir/run.log"
done
