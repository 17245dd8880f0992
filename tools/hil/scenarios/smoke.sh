# Scenario 0, smoke: the VM, the kernel modules and both device round trips work, and the binary
# under test runs in the guest. Needs nothing beyond `ducklane hil-feed` and `config check`.
. /hil/lib.sh

hil_step "modules and devices"
hil_setup
lsmod

hil_step "the binary under test"
hil_check "ducklane --version runs in the guest" ducklane --version
hil_check "ducklane accepts the HIL configuration" ducklane config check /tmp/hil.toml

hil_step "I2C round trip on i2c-stub (SMBus byte and I2C-block transfers)"
i2cset -y "$BUS" $MOTOR 0x26 0x5a b
hil_check "byte write then read of register 0x26 at 0x60" test "$(hil_reg $MOTOR 0x26)" = 0x5a
# The driver writes a channel as one I2C-block write: register, then ON_L ON_H OFF_L OFF_H.
i2cset -y "$BUS" $MOTOR 0x3a 0x00 0x00 0x00 0x08 i
echo "channel 13 (ON OFF): $(hil_pca 13)"
hil_check "I2C-block write of channel 13 (ON 0, OFF 2048) reads back as PWM 128" test "$(hil_pwm 13)" = 128
i2cset -y "$BUS" $MOTOR 0x2e 0x00 0x10 0x00 0x00 i
hil_check "channel 10 written full on reads back as level H" test "$(hil_level 10)" = H
hil_check "the LED chip at 0x40 answers" i2cget -y "$BUS" 0x40 0x06 b
hil_check "no chip answers at 0x41" sh -c "! /usr/sbin/i2cget -y $BUS 0x41 0x00 b 2>/dev/null"
i2cdump -y "$BUS" $MOTOR b | head -n 5

hil_step "V4L2 round trip on v4l2loopback: feeder -> output node -> capture"
for fmt in yuyv rggb8; do
  case $fmt in yuyv) fourcc=YUYV ;; rggb8) fourcc=RGGB ;; esac
  hil_feed left --format $fmt --rate-hz 20 --frames 200 --dump /tmp/sent.$fmt
  hil_check "$fmt: the loopback device offers $fourcc to readers" hil_wait_format $fourcc 20
  v4l2-ctl -d "$VIDEO" --stream-mmap=3 --stream-skip=2 --stream-count=1 --stream-to=/tmp/got.$fmt
  kill "$FEEDER" 2>/dev/null
  wait "$FEEDER" 2>/dev/null
  ls -l /tmp/sent.$fmt /tmp/got.$fmt
  hil_check "$fmt: the captured frame is byte-identical to the rendered one" cmp /tmp/sent.$fmt /tmp/got.$fmt
done

# v4l2loopback 0.12 has no 10-bit Bayer: the feeder must refuse rather than write garbage.
hil_check "rg10: v4l2loopback does not take it and the feeder says so" \
  sh -c "! ducklane hil-feed --config /tmp/hil.toml --device $VIDEO --format rg10 --frames 1"

hil_step "what the fault scenarios can and cannot do to the drivers"
# A program holding a device node open pins its module: rmmod fails with EBUSY. Scenarios 2 and 3
# rely on this: the module goes away only once ducklane has let go of the device.
exec 3<>"/dev/i2c-$BUS"
hil_check "i2c-stub cannot be removed while its bus is open" sh -c "! /sbin/rmmod i2c_stub 2>/dev/null"
exec 3>&-
hil_check "i2c-stub is removed once the bus is closed" rmmod i2c_stub
hil_check "and loads again" modprobe i2c-stub chip_addr=0x40,0x60
BUS=$(hil_stub_bus)

hil_step "the helpers the driving scenarios use"
# What the HUT driver writes for the left wheel forward at PWM 100 (IN1 ch10 HIGH, IN2 ch9 LOW,
# PWM ch8 ON 0 OFF 1600), and the right wheel backward at 40 (PWM ch13 OFF 640, GPIO IN1 0 IN2 1).
hil_reset_motor_chip
i2cset -y "$BUS" $MOTOR 0x2e 0x00 0x10 0x00 0x00 i
i2cset -y "$BUS" $MOTOR 0x2a 0x00 0x00 0x00 0x10 i
i2cset -y "$BUS" $MOTOR 0x26 0x00 0x00 0x40 0x06 i
i2cset -y "$BUS" $MOTOR 0x3a 0x00 0x00 0x80 0x02 i
printf '   38 0\n  200 1\n  149 1\n' >"$GPIO_FILE"
hil_check "left wheel decodes as +100 ($(hil_left_wheel))" test "$(hil_left_wheel)" = 100
hil_check "right wheel decodes as -40 ($(hil_right_wheel))" test "$(hil_right_wheel)" = -40
hil_check "the wheels count as moving" hil_wheels_turning
hil_reset_motor_chip
hil_check "zeroed registers count as stopped" hil_wheels_stopped
sh -c 'sleep 1; exit 4' &
hil_wait $! 20
hil_check "hil_wait returns a child's exit status ($HIL_STATUS)" test "$HIL_STATUS" = 4
sleep 30 &
sleeper=$!
if hil_wait $sleeper 1; then waited=ended; else waited=$HIL_STATUS; fi
hil_check "hil_wait gives up after its time limit ($waited)" test "$waited" = timeout
kill $sleeper

hil_step "the I2C fault injector (scenario 3's 'device gone')"
hil_check "hil_i2c_fault wraps the stub's bus" modprobe hil_i2c_fault bus="$BUS"
echo 1 >/sys/module/hil_i2c_fault/parameters/fail
hil_check "with fail=1 a read fails" sh -c "! /usr/sbin/i2cget -y $BUS $MOTOR 0x26 b"
hil_check "with fail=1 an I2C-block write fails" sh -c "! /usr/sbin/i2cset -y $BUS $MOTOR 0x3a 0 0 0 0 i"
echo 0 >/sys/module/hil_i2c_fault/parameters/fail
hil_check "with fail=0 transfers pass again" test "$(hil_pwm 13)" = 0
hil_check "the injector unloads" rmmod hil_i2c_fault

hil_finish
