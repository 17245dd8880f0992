# Scenario 1, curves: the feeder shows a straight road, a left curve and a right curve in turn;
# `ducklane run` captures them through its V4L2 driver and drives the i2c-stub HUT through its I2C
# driver. The registers must turn the robot the right way; after SIGTERM both PWM channels read 0.
. /hil/lib.sh

hil_setup

for road in straight left right; do
  hil_step "$road road"
  hil_reset_motor_chip
  HIL_LABEL="$road: "
  hil_feed_ready $road --rate-hz 15
  hil_run_driving
  # Let the controller settle on the (unchanging) picture for a few dozen cycles.
  sleep 3
  left=$(hil_left_wheel)
  right=$(hil_right_wheel)
  echo "$road: left wheel $left, right wheel $right (signed PWM 0..255);" \
    "ch8 $(hil_pca 8), ch9 $(hil_pca 9), ch10 $(hil_pca 10), ch13 $(hil_pca 13);" \
    "right IN1/IN2 $(hil_gpio $RIGHT_IN1_LINE)/$(hil_gpio $RIGHT_IN2_LINE)"
  hil_check "$road: the left wheel turns forward ($left)" test "$left" -gt 0
  hil_check "$road: the right wheel turns forward ($right)" test "$right" -gt 0
  case $road in
    # Within a quarter of the faster wheel of each other.
    straight) hil_check "straight: the wheels turn alike ($left, $right)" \
      test $((4 * (left > right ? left - right : right - left))) -le $((left > right ? left : right)) ;;
    left) hil_check "left: the right wheel is faster ($right > $left)" test "$right" -gt "$left" ;;
    right) hil_check "right: the left wheel is faster ($left > $right)" test "$left" -gt "$right" ;;
  esac
  kill -TERM "$RUN" 2>/dev/null
  hil_wait "$RUN" 15
  status=$HIL_STATUS
  hil_check "$road: ducklane exits 0 after SIGTERM ($status)" test "$status" = 0
  hil_check "$road: after SIGTERM both PWM channels read 0" hil_wheels_stopped
  hil_show_run
  kill "$FEEDER" 2>/dev/null
  wait "$FEEDER" 2>/dev/null
done

hil_finish
