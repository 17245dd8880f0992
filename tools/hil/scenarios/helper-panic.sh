# Scenario 8, helper-panic: a panic on a device thread while the robot drives. The capture
# thread (capture = "thread") and the encoder thread talk to kernel devices only, so the
# binary's fault injection (DUCKLANE_INJECT_PANIC, hal/src/inject.rs) makes each panic inside its
# own body: the encoder thread on its 5th edge, which hil_gpio delivers through the kernel's GPIO
# character device as a real pin's would; the capture thread on its 90th frame. Each time the
# process-wide panic hook must stop the wheels: PWM 0 on the bus, exit 101, the panic named.
# The GPIO lines are on hil_gpio's chip here (gpio_backend = "cdev"), not in the GPIO file.
. /hil/lib.sh

hil_check "hil_gpio loads" modprobe hil_gpio
GPIO_PARAMS=/sys/module/hil_gpio/parameters
# hil_gpio_chip: the character device of hil_gpio's chip, found by its label.
hil_gpio_chip() {
  local d
  for d in /sys/class/gpio/gpiochip*; do
    if [ "$(cat "$d/label" 2>/dev/null)" = "hil-gpio" ]; then
      echo "/dev/$(basename "$(readlink -f "$d/device")")"
      return 0
    fi
  done
  return 1
}
CHIP=$(hil_gpio_chip)
hil_check "hil_gpio's chip found by its label: $CHIP" test -c "$CHIP"
hil_setup 's/^capture = .*/capture = "thread"/' 's/^gpio_backend = .*/gpio_backend = "cdev"/'
# [hardware] is the HIL config's last table.
echo "gpio_chip = \"$CHIP\"" >>/tmp/hil.toml
hil_feed_ready straight --rate-hz 15

# hil_gpio_level LINE: the level hil_gpio holds for an output line.
hil_gpio_level() { awk -v line="$1" '$1 == line { print $2 }' "$GPIO_PARAMS/levels"; }

# hil_panic_ends_the_drive THREAD: the checks after the injected panic.
hil_panic_ends_the_drive() {
  hil_wait "$RUN" 20
  hil_check "$1: ducklane exits with the panic code 101 ($HIL_STATUS)" test "$HIL_STATUS" = 101
  hil_check "$1: both PWM channels read 0" hil_wheels_stopped
  hil_check "$1: the log names the injected panic" \
    grep -q "injected panic (DUCKLANE_INJECT_PANIC) on the $1 thread" /tmp/run.log
  hil_show_run
}

hil_step "a panic on the encoder thread while driving"
hil_reset_motor_chip
export DUCKLANE_INJECT_PANIC=encoders:5
hil_run_driving
hil_check "encoders: the keep-alive line (149) is high on hil_gpio's chip" test "$(hil_gpio_level 149)" = 1
hil_check "encoders: ducklane still drives before the edges" kill -0 "$RUN"
for edge in 1 2 3 4 5; do
  echo 79 >"$GPIO_PARAMS/pulse"
  usleep 50000
done
hil_panic_ends_the_drive encoders

hil_step "a panic on the capture thread while driving"
hil_reset_motor_chip
export DUCKLANE_INJECT_PANIC=capture:90
hil_run_driving
hil_panic_ends_the_drive capture

unset DUCKLANE_INJECT_PANIC
kill "$FEEDER" 2>/dev/null
wait "$FEEDER" 2>/dev/null
hil_finish
