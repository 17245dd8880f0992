# Scenario 5, capture-bench: the two V4L2 capture modes side by side on the real driver.
# The feeder writes 30 frames per second, each stamped with its write time; `ducklane
# hil-capture-bench` runs the executor at 30 Hz for 20 s per mode, in 10 runs of 2 s alternating
# drain and thread, each pair at another phase of the loop against the feeder (both are locked
# to CLOCK_MONOTONIC, so one run alone would measure one arbitrary phase), and prints one table
# of both (time in Camera::latest, frame age at use, drops, CPU, memory) with the ratios. It exits non-zero unless
# both modes ran to their time limit without a capture error, processed a new frame in at least
# half the cycles, and used 99 % of its frames at most two periods old and none older than
# three (src/dev/capture_bench.rs).
. /hil/lib.sh

hil_setup 's/^rate_hz = .*/rate_hz = 30.0/'
hil_feed_ready straight --rate-hz 30 --stamp
hil_step "capture bench: drain and thread, 20 s each"
ducklane hil-capture-bench --config /tmp/hil.toml --seconds 20 --segments 10 --stamped \
  --json /tmp/capture-bench.json \
  >/tmp/bench.log 2>&1
status=$?
cat /tmp/bench.log
hil_check "both capture modes deliver fresh frames without errors (exit $status)" test "$status" = 0
kill "$FEEDER" 2>/dev/null
wait "$FEEDER" 2>/dev/null
[ -f /tmp/capture-bench.json ] && hil_emit capture-bench.json /tmp/capture-bench.json

hil_finish
