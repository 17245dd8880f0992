# Scenario 2, camera-gone: while ducklane drives, the feeder stops and v4l2loopback is removed.
# The PWM channels must read 0 and ducklane must exit with the hardware-fault code (exit::HARDWARE).
#
# The module can only go once ducklane has closed the node (an open file pins it: see smoke), so
# the remover retries until ducklane lets go, i.e. between its reopen attempts or after its exit.
. /hil/lib.sh

hil_setup
hil_reset_motor_chip
hil_feed_ready straight --rate-hz 15
hil_run_driving

hil_step "the camera disappears"
kill "$FEEDER"
wait "$FEEDER" 2>/dev/null
hil_remove_loopback() { rmmod v4l2loopback 2>/dev/null; }
hil_within 30 hil_remove_loopback &
remover=$!
hil_wait "$RUN" 30
status=$HIL_STATUS
hil_check "ducklane exits with the hardware-fault code 4 ($status)" test "$status" = 4
hil_check "both PWM channels read 0" hil_wheels_stopped
wait "$remover"
hil_check "v4l2loopback is gone (ducklane let go of the camera)" sh -c "! grep -q '^v4l2loopback ' /proc/modules"
hil_show_run

hil_finish
