# Scenario 4, latest-frame: the feeder writes 30 frames per second, the loop runs at 5 Hz. The
# report (checked on the host by latest-frame.check.py) must show drops counted and no processed
# frame older than one loop period: latest frame wins on a real driver.
. /hil/lib.sh

hil_setup 's/^rate_hz = .*/rate_hz = 5.0/' 's/^compute_budget_ms = .*/compute_budget_ms = 150.0/'
hil_reset_motor_chip
hil_feed_ready straight --rate-hz 30
hil_run_driving
sleep 8
kill -TERM "$RUN" 2>/dev/null
hil_wait "$RUN" 15
status=$HIL_STATUS
hil_check "ducklane exits 0 after SIGTERM ($status)" test "$status" = 0
hil_check "a JSON report was written" test -s /tmp/report.json
kill "$FEEDER" 2>/dev/null
wait "$FEEDER" 2>/dev/null
hil_show_run

hil_finish
