# Scenario 3, i2c-gone: while ducklane drives, the HUT stops answering on the I2C bus. ducklane
# must retry a bounded number of times and exit with the hardware-fault code (exit::HARDWARE).
#
# i2c-stub itself cannot be removed while ducklane holds /dev/i2c-N open (rmmod: EBUSY, checked
# in smoke), so the fault comes from hil_i2c_fault (tools/hil/kmod): with fail=1 every transfer
# on the stub's bus fails with EREMOTEIO, what the Nano's Tegra I2C driver reports for a device
# that does not acknowledge. After ducklane's exit i2c-stub must be removable (the bus was let go).
. /hil/lib.sh

hil_setup
hil_reset_motor_chip
hil_feed_ready straight --rate-hz 15
hil_run_driving
hil_check "the fault injector wraps the stub's bus" modprobe hil_i2c_fault bus="$BUS"

hil_step "the I2C device disappears"
t0=$(cut -d' ' -f1 /proc/uptime)
echo 1 >/sys/module/hil_i2c_fault/parameters/fail
# i2c_fault_cycles = 3 at 10 Hz, with i2c_retries = 2 each: well under a second on the robot;
# 10 s leaves room for TCG.
hil_wait "$RUN" 10
status=$HIL_STATUS
t1=$(cut -d' ' -f1 /proc/uptime)
echo "ducklane ended $(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.2f", b - a }') s after the bus failed"
hil_check "ducklane gives up within 10 s with the hardware-fault code 4 ($status)" test "$status" = 4
echo 0 >/sys/module/hil_i2c_fault/parameters/fail
hil_check "the fault injector unloads" rmmod hil_i2c_fault
hil_check "i2c-stub can be removed: ducklane let go of the bus" rmmod i2c_stub
hil_show_run

hil_finish
