// SPDX-License-Identifier: GPL-2.0
/*
 * hil_i2c_fault: make every transfer on one I2C adapter fail on demand.
 *
 * Why: ducklane's hardware-in-the-loop scenario "the I2C device disappears" cannot remove
 * i2c-stub while ducklane holds /dev/i2c-N open (the open file pins the module: rmmod says
 * EBUSY), and i2c-stub has no way to stop answering. This module wraps the adapter's algorithm:
 * with fail=1 every SMBus or I2C transfer returns -error (default EREMOTEIO, what the Jetson
 * Nano's Tegra I2C driver returns when a device does not acknowledge), exactly what a HUT
 * that lost power or was unplugged produces. fail=0 passes transfers through again.
 *
 *   insmod hil_i2c_fault.ko bus=N        # N: the i2c-stub bus
 *   echo 1 > /sys/module/hil_i2c_fault/parameters/fail
 *
 * While loaded it holds a reference on the adapter (so i2c-stub cannot go away underneath it);
 * unloading puts the original algorithm back.
 */
#include <linux/errno.h>
#include <linux/i2c.h>
#include <linux/module.h>

static int bus = -1;
module_param(bus, int, 0444);
MODULE_PARM_DESC(bus, "number of the I2C adapter to wrap (/dev/i2c-N)");

static bool fail;
module_param(fail, bool, 0644);
MODULE_PARM_DESC(fail, "1: every transfer fails with -error; 0: transfers pass through");

static int error = EREMOTEIO;
module_param(error, int, 0644);
MODULE_PARM_DESC(error, "errno returned while failing (default EREMOTEIO = 121, a NACK on Tegra)");

static struct i2c_adapter *adapter;
static const struct i2c_algorithm *original;
static struct i2c_algorithm wrapped;

static s32 fault_smbus_xfer(struct i2c_adapter *adap, u16 addr, unsigned short flags,
			    char read_write, u8 command, int size, union i2c_smbus_data *data)
{
	if (READ_ONCE(fail))
		return -READ_ONCE(error);
	return original->smbus_xfer(adap, addr, flags, read_write, command, size, data);
}

static int fault_master_xfer(struct i2c_adapter *adap, struct i2c_msg *msgs, int num)
{
	if (READ_ONCE(fail))
		return -READ_ONCE(error);
	return original->master_xfer(adap, msgs, num);
}

static int __init hil_i2c_fault_init(void)
{
	if (error <= 0 || error >= MAX_ERRNO)
		return -EINVAL;
	adapter = i2c_get_adapter(bus);
	if (!adapter)
		return -ENODEV;
	original = adapter->algo;
	wrapped = *original;
	if (original->smbus_xfer)
		wrapped.smbus_xfer = fault_smbus_xfer;
	if (original->master_xfer)
		wrapped.master_xfer = fault_master_xfer;
	/* The core reads adapter->algo under the bus lock for every transfer. */
	i2c_lock_bus(adapter, I2C_LOCK_ROOT_ADAPTER);
	adapter->algo = &wrapped;
	i2c_unlock_bus(adapter, I2C_LOCK_ROOT_ADAPTER);
	pr_info("hil_i2c_fault: wrapping i2c-%d (%s)\n", bus, adapter->name);
	return 0;
}

static void __exit hil_i2c_fault_exit(void)
{
	i2c_lock_bus(adapter, I2C_LOCK_ROOT_ADAPTER);
	adapter->algo = original;
	i2c_unlock_bus(adapter, I2C_LOCK_ROOT_ADAPTER);
	i2c_put_adapter(adapter);
}

module_init(hil_i2c_fault_init);
module_exit(hil_i2c_fault_exit);
MODULE_DESCRIPTION("Fail the transfers of one I2C adapter on demand (ducklane HIL tests)");
MODULE_LICENSE("GPL");
