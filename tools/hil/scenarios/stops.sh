# Scenario 7, stops: the endings a real kernel delivers to the real binary. SIGHUP (the SSH
# session of `sudo ducklane run` dropped) and SIGQUIT end a drive the orderly way: PWM 0, exit 0.
# `ducklane hw stop` (the systemd unit's ExecStopPost) from a fresh process stops wheels that an
# ended process left turning; when the HUT does not answer (hil_i2c_fault), it holds the board in
# reset through the keep-alive line (GPIO 149 low) instead and exits with the hardware code 4.
. /hil/lib.sh

hil_setup
hil_reset_motor_chip
hil_feed_ready straight --rate-hz 15

for sig in HUP QUIT; do
  hil_step "SIG$sig while driving"
  HIL_LABEL="SIG$sig: " hil_run_driving
  kill -s "$sig" "$RUN"
  hil_wait "$RUN" 10
  hil_check "SIG$sig: ducklane ends the orderly way, exit 0 ($HIL_STATUS)" test "$HIL_STATUS" = 0
  hil_check "SIG$sig: both PWM channels read 0" hil_wheels_stopped
done
kill "$FEEDER" 2>/dev/null
wait "$FEEDER" 2>/dev/null

# Wheels left turning, as the board holds them after a process killed with SIGKILL: left forward
# at PWM 100 (IN1 ch10 HIGH, IN2 ch9 LOW, PWM ch8 OFF 1600), right forward at PWM 100.
leave_wheels_turning() {
  i2cset -y "$BUS" $MOTOR 0x2e 0x00 0x10 0x00 0x00 i &&
    i2cset -y "$BUS" $MOTOR 0x2a 0x00 0x00 0x00 0x10 i &&
    i2cset -y "$BUS" $MOTOR 0x26 0x00 0x00 0x40 0x06 i &&
    i2cset -y "$BUS" $MOTOR 0x3a 0x00 0x00 0x40 0x06 i &&
    printf '   38 1\n  200 0\n  149 1\n' >"$GPIO_FILE"
}

hil_step "ducklane hw stop on wheels an ended process left turning"
leave_wheels_turning
hil_check "the wheels are left turning (left $(hil_left_wheel), right $(hil_right_wheel))" hil_wheels_turning
ducklane hw stop --config /tmp/hil.toml >/tmp/stop.log 2>&1
status=$?
cat /tmp/stop.log
hil_check "hw stop succeeds (exit $status)" test "$status" = 0
hil_check "both PWM channels read 0 (left $(hil_left_wheel), right $(hil_right_wheel))" hil_wheels_stopped

hil_step "ducklane hw stop when the HUT does not answer"
leave_wheels_turning
hil_check "the fault injector wraps the stub's bus" modprobe hil_i2c_fault bus="$BUS"
echo 1 >/sys/module/hil_i2c_fault/parameters/fail
ducklane hw stop --config /tmp/hil.toml >/tmp/stop.log 2>&1
status=$?
echo 0 >/sys/module/hil_i2c_fault/parameters/fail
cat /tmp/stop.log
hil_check "hw stop exits with the hardware-fault code 4 ($status)" test "$status" = 4
hil_check "it says the board is held in reset" grep -q "held in reset through the keep-alive line (GPIO 149)" /tmp/stop.log
hil_check "the keep-alive line (149) is low in the GPIO file" test "$(hil_gpio 149)" = 0
hil_check "the fault injector unloads" rmmod hil_i2c_fault

hil_finish
