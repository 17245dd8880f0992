#!/usr/bin/env bash
# The calibration helpers against cameras known exactly. ducklane renders Duckietown's
# extrinsic board as a test camera sees it (`calibration board`) and writes the camera as
# Duckietown calibration files (the truth).
# - extrinsic.py recovers the homography from one frame; compare_extrinsic.py checks that floor
#   points through it agree with the truth within 5 mm up to 0.6 m ahead (three cameras).
# - intrinsic.py recovers K and the distortion from twelve frames of the board, the camera
#   mounted at different heights, pitches and yaws; compare_intrinsic.py checks where both
#   undistort the image's pixels (within 2.5 px, 1.5 px on average, inside 40 px of the border;
#   two lenses).
# Needs numpy, opencv-python and PyYAML (the gym's venv has them).
#
#   tools/calibration/ci-check.sh [--binary PATH] [--python PATH] [--out DIR]
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
binary="$repo/target/release/ducklane"
python="$repo/tools/gym/.venv/bin/python"
out=""
while [ $# -gt 0 ]; do
    case "$1" in
        --binary) binary="$2"; shift 2 ;;
        --python) python="$2"; shift 2 ;;
        --out) out="$2"; shift 2 ;;
        -h|--help) sed -n '2,9p' "$0"; exit 0 ;;
        *) echo "ci-check.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
[ -x "$binary" ] || { echo "ci-check.sh: no ducklane binary at $binary" >&2; exit 2; }
[ -x "$python" ] || { echo "ci-check.sh: no Python at $python (--python)" >&2; exit 2; }
# The helpers run from their own folder: make both paths absolute.
binary="$(cd "$(dirname "$binary")" && pwd)/$(basename "$binary")"
python="$(cd "$(dirname "$python")" && pwd)/$(basename "$python")"
[ -n "$out" ] || out="$(mktemp -d /tmp/ducklane-calibration-ci.XXXXXX)"
# name|[camera] overrides: the default camera, a strongly distorting one pitched and yawed
# differently, and one mounted higher with a narrower lens.
cameras=(
  "default|"
  "barrel|distortion_k1 = -0.25\ndistortion_k2 = 0.05\npitch_deg = 23.0\nyaw_deg = 2.0"
  "high|mount_height_m = 0.13\nvertical_fov_deg = 60.0\ndistortion_k1 = -0.1\nforward_offset_m = 0.05"
)
failed=0
for entry in "${cameras[@]}"; do
  name=${entry%%|*}
  dir="$out/$name"
  mkdir -p "$dir"
  printf '[camera]\n%b\n' "${entry#*|}" >"$dir/camera.toml"
  [ -n "${entry#*|}" ] || printf '[sim]\nseed = 1\n' >"$dir/camera.toml"
  "$binary" --log warn calibration board --config "$dir/camera.toml" --out "$dir/board.png" --truth "$dir/truth"
  if ! (cd "$here" && "$python" extrinsic.py --intrinsics "$dir/truth/camera_intrinsic/sim.yaml" \
      --image "$dir/board.png" --out "$dir/estimate.yaml" &&
      "$python" compare_extrinsic.py "$dir/truth/camera_intrinsic/sim.yaml" \
      "$dir/truth/camera_extrinsic/sim.yaml" "$dir/estimate.yaml"); then
    echo "FAIL $name (files in $dir)"
    failed=1
  else
    echo "PASS $name"
  fi
done

# Mount poses of the intrinsic frames: height [m], pitch [deg], yaw [deg].
poses=("0.10 15 0" "0.10 25 12" "0.12 35 -12" "0.15 45 0" "0.20 40 20" "0.20 50 -20"
  "0.30 60 0" "0.30 58 15" "0.35 60 -15" "0.28 55 25" "0.28 55 -25" "0.08 12 -8")
lenses=(
  "barrel|distortion_k1 = -0.25\ndistortion_k2 = 0.05"
  "narrow|distortion_k1 = -0.1\ndistortion_k2 = 0.0\nvertical_fov_deg = 60.0"
)
for entry in "${lenses[@]}"; do
  name=intrinsic-${entry%%|*}
  dir="$out/$name"
  mkdir -p "$dir"
  i=0
  for pose in "${poses[@]}"; do
    read -r height pitch yaw <<<"$pose"
    printf '[camera]\n%b\nmount_height_m = %s\npitch_deg = %s\nyaw_deg = %s\n' \
      "${entry#*|}" "$height" "$pitch" "$yaw" >"$dir/camera$i.toml"
    truth=""
    [ $i = 0 ] && truth="--truth $dir/truth"
    # shellcheck disable=SC2086 # truth is one option or none
    "$binary" --log warn calibration board --config "$dir/camera$i.toml" --out "$dir/frame$i.png" $truth >/dev/null
    i=$((i + 1))
  done
  if ! (cd "$here" && "$python" intrinsic.py --out "$dir/estimate.yaml" "$dir"/frame*.png &&
      "$python" compare_intrinsic.py "$dir/truth/camera_intrinsic/sim.yaml" "$dir/estimate.yaml"); then
    echo "FAIL $name (files in $dir)"
    failed=1
  else
    echo "PASS $name"
  fi
done
exit $failed
