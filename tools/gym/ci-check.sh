#!/usr/bin/env bash
# What CI runs for the gym: make the venv (setup.sh), run the sign-convention test and the
# true-camera ablation's config test, then one closed-loop episode of ducklane in
# gym-duckietown, and fail when the robot leaves its lane, reaches an invalid pose or parks
# (eval.py's exit code).
#
#   tools/gym/ci-check.sh [--binary PATH] [--config FILE] [--venv DIR] [--map NAME]
#                         [--seconds S] [--seed K] [--out DIR]
# Defaults: target/release/ducklane, config/gym.toml, tools/gym/.venv, loop_empty, 30 s, seed 1,
# a temporary output directory (JSON and the per-step trace; kept, and printed, on failure).
# Exit codes: 0 pass; 1 the run ended early; 2 bad arguments or missing binary; 3 ducklane
# failed; anything else from setup or the test.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
binary="$repo/target/release/ducklane"
config="$repo/config/gym.toml"
venv="$here/.venv"
map="loop_empty"
seconds=30
seed=1
out=""
while [ $# -gt 0 ]; do
    case "$1" in
        --binary) binary="$2"; shift 2 ;;
        --config) config="$2"; shift 2 ;;
        --venv) venv="$2"; shift 2 ;;
        --map) map="$2"; shift 2 ;;
        --seconds) seconds="$2"; shift 2 ;;
        --seed) seed="$2"; shift 2 ;;
        --out) out="$2"; shift 2 ;;
        -h|--help) sed -n '2,12p' "$0"; exit 0 ;;
        *) echo "ci-check.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
if [ ! -x "$binary" ]; then
    echo "ci-check.sh: no ducklane binary at $binary (cargo build --release, or --binary)" >&2
    exit 2
fi
if [ -z "$out" ]; then out="$(mktemp -d /tmp/ducklane-gym-ci.XXXXXX)"; fi
mkdir -p "$out"

t0=$(date +%s)
echo "== setup ($venv)"
"$here/setup.sh" "$venv"
t1=$(date +%s)
echo "== convention, true-camera and camera-model tests"
"$venv/bin/python" "$here/test_convention.py"
"$venv/bin/python" "$here/test_true_camera.py"
"$venv/bin/python" "$here/test_camera_model.py"
t2=$(date +%s)
echo "== closed loop: $map, ${seconds} s, $(basename "$binary") with $config"
"$binary" config check "$config"
set +e
"$venv/bin/python" "$here/eval.py" --maps "$map" --runs 1 --seconds "$seconds" --seed "$seed" \
    --binary "$binary" --config "$config" --json "$out/result.json" --trace "$out/trace"
rc=$?
set -e
t3=$(date +%s)
echo "== times: setup $((t1 - t0)) s, test $((t2 - t1)) s, episode $((t3 - t2)) s, total $((t3 - t0)) s"
if [ $rc -eq 0 ]; then
    echo "ci-check.sh: PASS (results in $out)"
else
    echo "ci-check.sh: FAIL (eval.py exit $rc; JSON and trace in $out)"
fi
exit $rc
