# Scenario 6, camera-recover: in each capture mode (drain, then thread) the feeder pauses for
# 1.5 s (SIGSTOP) while ducklane drives. No frame within video_timeout_ms is a camera fault: the
# motors stop, Camera::recover reopens the device once frames come again, and ducklane drives
# again. After SIGTERM it exits 0 and its report counts the capture error and the reopen.
. /hil/lib.sh

hil_setup
hil_feed_ready straight --rate-hz 15

hil_reopened() { grep -q "camera reopened" /tmp/run.log; }
hil_counted() { grep -q "\"$1\": [1-9]" /tmp/report.json; }

for mode in drain thread; do
  hil_step "$mode: the feeder pauses"
  hil_config "s/^capture = .*/capture = \"$mode\"/" \
    's/^camera_reopen_attempts = .*/camera_reopen_attempts = 5/' >/tmp/hil.toml
  hil_reset_motor_chip
  HIL_LABEL="$mode: "
  hil_run_driving
  kill -STOP "$FEEDER"
  usleep 1500000
  kill -CONT "$FEEDER"
  hil_check "$mode: the camera is reopened within 20 s" hil_within 20 hil_reopened
  hil_check "$mode: ducklane drives the wheels again" hil_wheels_moving 20
  kill -TERM "$RUN" 2>/dev/null
  hil_wait "$RUN" 15
  status=$HIL_STATUS
  hil_check "$mode: ducklane exits 0 after SIGTERM ($status)" test "$status" = 0
  hil_check "$mode: the report counts the capture error" hil_counted camera_errors
  hil_check "$mode: the report counts the reopen" hil_counted camera_recoveries
  hil_show_run
  [ -f /tmp/report.json ] && mv /tmp/report.json "/tmp/report-$mode.json"
done
kill "$FEEDER" 2>/dev/null
wait "$FEEDER" 2>/dev/null

hil_finish
