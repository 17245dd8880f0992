# Scenario "dry-run": `ducklane run --dry-run` brings up every device of the HIL robot through its
# real drivers (V4L2 capture of the feeder's frames, the HUT on i2c-stub, the GPIO file backend)
# and moves nothing.
. /hil/lib.sh

hil_setup
hil_reset_motor_chip
hil_feed_ready straight --rate-hz 15

hil_step "ducklane run --dry-run"
ducklane run --dry-run --config /tmp/hil.toml >/tmp/run.log 2>&1
status=$?
cat /tmp/run.log
hil_check "the dry run succeeds (exit $status)" test "$status" = 0
hil_check "no wheel moved: both PWM channels read 0" hil_wheels_stopped
hil_check "the HUT keep-alive line (149) is driven high in the GPIO file" test "$(hil_gpio 149)" = 1
kill "$FEEDER" 2>/dev/null
wait "$FEEDER" 2>/dev/null

hil_finish
