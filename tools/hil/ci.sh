#!/usr/bin/env bash
# The hardware-in-the-loop step of .ci/run: build the VM (tools/hil/build.sh) and boot it once per
# enabled scenario (tools/hil/run.sh). Fails if any scenario fails or qemu cannot start; never
# skips.
#
# usage: tools/hil/ci.sh [DUCKLANE_BINARY]   (an x86_64 ducklane; the static release is built if
#                                             not given)
# environment: HIL_SCENARIOS="smoke curves ..." to run another set; HIL_CACHE (see build.sh):
#   under CI (CI=true) it defaults to /var/cache/ducklane-hil, because CI works in a fresh clone
#   and a cache inside it would be empty every time.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
if [ -n "${CI:-}" ] && [ -z "${HIL_CACHE:-}" ]; then export HIL_CACHE=/var/cache/ducklane-hil; fi
cache=${HIL_CACHE:-$here/cache}

# Enabled in CI: every scenario.
#   smoke         modules, both device round trips, the fault injector, the scenario helpers
#   dry-run       `ducklane run --dry-run` brings up camera, HUT and GPIO file, moves nothing
#   curves        1: straight/left/right frames turn the wheels the right way; SIGTERM -> PWM 0
#   camera-gone   2: feeder stops, v4l2loopback removed -> PWM 0, exit 4
#   i2c-gone      3: the HUT stops answering (hil_i2c_fault) -> bounded retries, exit 4
#   latest-frame  4: feeder 30 Hz, loop 5 Hz -> drops counted, no frame older than a period
#   capture-bench 5: drain and thread capture side by side at 30 Hz (~50 s): frames, no errors,
#                    none older than 2 periods; prints the comparison table
#   camera-recover 6: feeder pauses in each capture mode -> stop, reopen, drive again, exit 0
#   stops         7: SIGHUP, SIGQUIT -> PWM 0, exit 0; `hw stop` stops wheels left turning, and
#                    with the HUT not answering holds it in reset (keep-alive low), exit 4
#   helper-panic  8: a panic injected on the encoder thread (edges from hil_gpio) and on the
#                  capture thread while driving -> PWM 0, exit 101
enabled=(smoke dry-run curves camera-gone i2c-gone latest-frame capture-bench camera-recover stops
  helper-panic)
# shellcheck disable=SC2206 # a space-separated list on purpose
[ -n "${HIL_SCENARIOS:-}" ] && enabled=(${HIL_SCENARIOS})

t0=$(date +%s)
bash "$here/build.sh" "$@"
t_build=$(($(date +%s) - t0))

failed=()
results=()
for s in "${enabled[@]}"; do
  ts=$(date +%s)
  if bash "$here/run.sh" "$s" 180; then
    results+=("PASS $s ($(($(date +%s) - ts)) s)")
  else
    results+=("FAIL $s ($(($(date +%s) - ts)) s)")
    failed+=("$s")
  fi
done

echo
echo "hardware-in-the-loop: build ${t_build} s, total $(($(date +%s) - t0)) s"
printf '  %s\n' "${results[@]}"
if [ ${#failed[@]} -gt 0 ]; then
  echo "hardware-in-the-loop: FAILED: ${failed[*]} (logs in $cache/out/<scenario>/console.log)" >&2
  exit 1
fi
echo "hardware-in-the-loop: all ${#enabled[@]} scenarios passed"
