# Helpers shared by the hardware-in-the-loop scenarios (busybox sh, sourced in the guest).
#
# Every check prints one "HIL-CHECK ok: ..." or "HIL-CHECK FAIL: ..." line; hil_finish returns
# non-zero if any failed, and that is the scenario's status the host sees.
#
# Register facts (the HUT v3 firmware, as Duckietown's Python stack drives it): the HUT emulates a PCA9685 at 0x60; channel
# c has LEDn_ON_L/ON_H/OFF_L/OFF_H at 6+4c..9+4c. Left motor: PWM ch8 (0x26..0x29), IN1 ch10
# (0x2E..), IN2 ch9 (0x2A..); a direction "HIGH" is written (ON, OFF) = (4096, 0) and "LOW"
# (0, 4096), as the Duckietown driver does. Right motor: PWM ch13 (0x3A..0x3D), direction on GPIO
# lines right_in1_line (38) and right_in2_line (200), here in the gpio_backend file.

# Debian's static busybox prefers its own applets to programs on PATH; these functions make the
# scenarios use the real i2c-tools and kmod (busybox's i2cget, for one, reads registers as hex).
for _tool in i2cget i2cset i2cdump i2cdetect; do eval "$_tool() { /usr/sbin/$_tool \"\$@\"; }"; done
for _tool in modprobe rmmod insmod lsmod modinfo; do eval "$_tool() { /sbin/$_tool \"\$@\"; }"; done
unset _tool

HIL_FAILED=0
MOTOR=0x60
RIGHT_IN1_LINE=38
RIGHT_IN2_LINE=200
GPIO_FILE=/tmp/gpio.txt

hil_step() { echo "--- $* (uptime $(cut -d' ' -f1 /proc/uptime) s)"; }

# hil_check DESCRIPTION COMMAND [ARGS...]: run the command, record and print the result.
hil_check() {
  local desc=$1
  shift
  if "$@"; then
    echo "HIL-CHECK ok: $desc"
  else
    echo "HIL-CHECK FAIL: $desc"
    HIL_FAILED=1
  fi
}

hil_finish() {
  if [ "$HIL_FAILED" = 0 ]; then
    echo "all checks passed"
    return 0
  fi
  echo "some checks failed"
  return 1
}

# hil_emit NAME FILE: send FILE to the host (run.sh saves it as cache/out/SCENARIO/NAME).
hil_emit() {
  echo "HIL-FILE-BEGIN $1"
  cat "$2"
  echo
  echo "HIL-FILE-END $1"
}

hil_load_modules() {
  modprobe i2c-dev &&
    modprobe i2c-stub chip_addr=0x40,0x60 &&
    modprobe v4l2loopback devices=1 card_label=hil-camera max_buffers=4
}

# The bus number of i2c-stub, found by its adapter name (the kernel numbers buses at boot).
hil_stub_bus() {
  local d
  for d in /sys/class/i2c-adapter/i2c-*; do
    if [ "$(cat "$d/name" 2>/dev/null)" = "SMBus stub driver" ]; then
      echo "${d##*/i2c-}"
      return 0
    fi
  done
  return 1
}

# The v4l2loopback node, found by its card label.
hil_video_device() {
  local d
  for d in /sys/class/video4linux/video*; do
    if [ "$(cat "$d/name" 2>/dev/null)" = "hil-camera" ]; then
      echo "/dev/${d##*/}"
      return 0
    fi
  done
  return 1
}

# hil_config [SED-EXPRESSION...]: the HIL config with this boot's bus and video node, edited by
# the scenario's sed expressions (e.g. 's/^rate_hz = .*/rate_hz = 5.0/').
hil_config() {
  local e
  {
    echo "s|@I2C_BUS@|/dev/i2c-$BUS|"
    echo "s|@VIDEO_DEVICE@|$VIDEO|"
    for e in "$@"; do echo "$e"; done
  } >/tmp/hil-config.sed
  sed -f /tmp/hil-config.sed /hil/hil.toml
}

# hil_setup: load the modules, find the devices, write /tmp/hil.toml. Sets BUS and VIDEO.
hil_setup() {
  hil_check "modules load (i2c-dev, i2c-stub at 0x40 and 0x60, v4l2loopback)" hil_load_modules
  BUS=$(hil_stub_bus)
  VIDEO=$(hil_video_device)
  hil_check "i2c-stub's bus found by its adapter name: /dev/i2c-$BUS" test -c "/dev/i2c-$BUS"
  hil_check "v4l2loopback's node found by its label: $VIDEO" test -c "$VIDEO"
  hil_config "$@" >/tmp/hil.toml
}

# hil_reg ADDR REG: one register of the stub chip at ADDR, as 0xNN.
hil_reg() { i2cget -y "$BUS" "$1" "$2" b; }

# hil_pca CH: "ON OFF" counts of PCA9685 channel CH of the motor chip, read as one I2C-block
# read of its four registers (one process: under TCG every fork costs tens of milliseconds).
hil_pca() {
  local v
  v=$(i2cget -y "$BUS" $MOTOR $((6 + 4 * $1)) i 4) || return 1
  set -- $v
  [ $# = 4 ] || return 1
  echo "$(($1 | ($2 << 8))) $(($3 | ($4 << 8)))"
}

# hil_pwm CH: the 0..255 value the HUT firmware derives from channel CH (getI2CPWMValue):
# t = OFF - ON (mod 4096), clamped to 4095, shifted right by 4.
hil_pwm() {
  local v
  v=$(hil_pca "$1") || return 1
  set -- $v
  local t=$(($2 - $1))
  [ "$t" -lt 0 ] && t=$((t + 4096))
  [ "$t" -gt 4095 ] && t=4095
  echo $((t >> 4))
}

# hil_level CH: H or L as the Duckietown driver writes a direction channel, else ?.
hil_level() {
  case "$(hil_pca "$1")" in
    "4096 0") echo H ;;
    "0 4096") echo L ;;
    *) echo "?" ;;
  esac
}

# hil_gpio LINE: the level (0 or 1) the gpio_backend file holds for LINE. The file backend
# (hal/src/gpio.rs) keeps one "LINE LEVEL" record per requested line, the offset right-aligned,
# rewritten in place on every change.
hil_gpio() {
  awk -v line="$1" '$1 == line && ($2 == "0" || $2 == "1") { level = $2 } END { print level }' "$GPIO_FILE" 2>/dev/null
}

# Signed wheel commands, as the board would drive them: +PWM forward, -PWM backward, ? when the
# direction lines are in no valid state.
hil_left_wheel() {
  local pwm
  pwm=$(hil_pwm 8) || return 1
  case "$(hil_level 10)$(hil_level 9)" in
    HL) echo "$pwm" ;;
    LH) echo "-$pwm" ;;
    *) [ "$pwm" = 0 ] && echo 0 || echo "?" ;;
  esac
}
hil_right_wheel() {
  local pwm
  pwm=$(hil_pwm 13) || return 1
  case "$(hil_gpio $RIGHT_IN1_LINE)$(hil_gpio $RIGHT_IN2_LINE)" in
    10) echo "$pwm" ;;
    01) echo "-$pwm" ;;
    *) [ "$pwm" = 0 ] && echo 0 || echo "?" ;;
  esac
}

hil_wheels_stopped() { [ "$(hil_pwm 8)" = 0 ] && [ "$(hil_pwm 13)" = 0 ]; }

# Zero every register of the motor chip, so that a value left by an earlier run cannot pass a check.
hil_reset_motor_chip() {
  local reg=0
  while [ $reg -lt 70 ]; do
    i2cset -y "$BUS" $MOTOR $reg 0 0 0 0 i || return 1
    reg=$((reg + 4))
  done
  rm -f "$GPIO_FILE"
}

# Uptime in tenths of a second: loops are bounded by time, not by a count of tries (a try can
# take a long time under TCG on a loaded machine).
hil_now_ds() { awk '{ printf "%d", $1 * 10 }' /proc/uptime; }

# hil_within SECONDS COMMAND [ARGS...]: retry COMMAND every 0.1 s until it succeeds (0) or
# SECONDS have passed (1).
hil_within() {
  local end=$(($(hil_now_ds) + $1 * 10))
  shift
  until "$@"; do
    [ "$(hil_now_ds)" -ge "$end" ] && return 1
    usleep 100000
  done
  return 0
}

hil_offers_format() { v4l2-ctl -d "$VIDEO" --get-fmt-video 2>/dev/null | grep -q "'$1'"; }

# hil_wait_format FOURCC SECONDS: wait until the loopback device delivers FOURCC to readers
# (v4l2loopback announces a capture format only after the feeder's first write).
hil_wait_format() { hil_within "$2" hil_offers_format "$1"; }

# hil_feed ROAD [ARGS...]: start the feeder in the background (FEEDER = its pid).
hil_feed() {
  local road=$1
  shift
  ducklane hil-feed --config /tmp/hil.toml --device "$VIDEO" --road "$road" "$@" &
  FEEDER=$!
}

# hil_feed_ready ROAD [ARGS...]: hil_feed, then check that its frames are offered to readers
# (a prefix for the check's name may be set in HIL_LABEL).
hil_feed_ready() {
  hil_feed "$@"
  hil_check "${HIL_LABEL:-}the feeder's frames are offered to readers" hil_wait_format YUYV 20
}

# hil_run_start [ARGS...]: start `ducklane run` on the HIL config (RUN = its pid, log in
# /tmp/run.log, JSON report in /tmp/report.json).
hil_run_start() {
  rm -f /tmp/report.json
  ducklane --log-format json run --config /tmp/hil.toml --report /tmp/report.json "$@" >/tmp/run.log 2>&1 &
  RUN=$!
}

hil_gone() { ! kill -0 "$1" 2>/dev/null; }

# hil_wait PID SECONDS: wait for PID (a child of this shell) to end; sets HIL_STATUS to its exit
# status, or to "timeout". Not to be called in $(...): a subshell cannot wait for the children
# of its parent.
hil_wait() {
  if ! hil_within "$2" hil_gone "$1"; then
    HIL_STATUS=timeout
    return 1
  fi
  wait "$1"
  HIL_STATUS=$?
}

hil_wheels_turning() { ! hil_wheels_stopped; }

hil_drive_started() {
  hil_wheels_turning && return 0
  hil_gone "$RUN" && HIL_RUN_ENDED=1 && return 0
  return 1
}

# hil_run_driving [ARGS...]: hil_run_start, then check that ducklane drives the wheels within
# 30 s (a prefix for the check's name may be set in HIL_LABEL).
hil_run_driving() {
  hil_run_start "$@"
  hil_check "${HIL_LABEL:-}ducklane drives the wheels within 30 s" hil_wheels_moving 30
}

# hil_wheels_moving SECONDS: wait until ducklane (RUN) drives the wheels (a PWM non-zero); fails
# at once if ducklane ends first, and after SECONDS.
hil_wheels_moving() {
  HIL_RUN_ENDED=0
  hil_within "$1" hil_drive_started || return 1
  if [ "$HIL_RUN_ENDED" = 1 ]; then
    echo "ducklane ended before it drove the wheels:"
    tail -n 20 /tmp/run.log
    return 1
  fi
}

# Show ducklane's log and report on the console (and send the report to the host).
hil_show_run() {
  echo "--- ducklane run log"
  cat /tmp/run.log
  [ -f /tmp/report.json ] && hil_emit report.json /tmp/report.json
  [ -f "$GPIO_FILE" ] && { echo "--- $GPIO_FILE (last 10 records)"; tail -n 10 "$GPIO_FILE"; }
  return 0
}
