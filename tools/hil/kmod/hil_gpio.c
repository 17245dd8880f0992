// SPDX-License-Identifier: GPL-2.0
/*
 * hil_gpio: a GPIO chip whose input lines a test can pulse, with edge events through the real
 * gpiolib character device (uAPI v1 line events, what ducklane's encoder thread reads).
 *
 * Why: Debian's kernel builds neither gpio-sim nor gpio-mockup, and both need IRQ_SIM, which it
 * does not build either. This module registers one chip of 256 lines (the Jetson Nano's line
 * offsets that ducklane uses, 38, 79, 76, 149 and 200, all fit), each line backed by a stored level
 * and its own interrupt from a plain descriptor range with the dummy irq_chip. Writing a line's
 * offset to the `pulse` parameter raises that line (a rising edge) and fires its interrupt from
 * an irq_work, so gpiolib timestamps and queues the event as it would for a real pin; the level
 * falls again at once. One write is one edge: successive writes must be a few milliseconds apart,
 * as real encoder edges are, or gpiolib's event thread merges them.
 *
 *   insmod hil_gpio.ko                      # /dev/gpiochipN, label "hil-gpio"
 *   echo 79 > /sys/module/hil_gpio/parameters/pulse
 *   cat /sys/module/hil_gpio/parameters/levels   # "LINE LEVEL" of every line set as output
 */
#include <linux/bitmap.h>
#include <linux/gpio/driver.h>
#include <linux/interrupt.h>
#include <linux/irq.h>
#include <linux/irq_work.h>
#include <linux/module.h>
#include <linux/spinlock.h>

#define HIL_NGPIO 256

static struct gpio_chip chip;
static DEFINE_SPINLOCK(lock);
static DECLARE_BITMAP(levels, HIL_NGPIO);
static DECLARE_BITMAP(outputs, HIL_NGPIO);
static DECLARE_BITMAP(pending, HIL_NGPIO);
static int irq_base = -1;
static bool registered;

static int hil_get_direction(struct gpio_chip *gc, unsigned int offset)
{
	return test_bit(offset, outputs) ? GPIO_LINE_DIRECTION_OUT : GPIO_LINE_DIRECTION_IN;
}

static int hil_direction_input(struct gpio_chip *gc, unsigned int offset)
{
	clear_bit(offset, outputs);
	return 0;
}

static void hil_set(struct gpio_chip *gc, unsigned int offset, int value)
{
	assign_bit(offset, levels, value);
}

static int hil_direction_output(struct gpio_chip *gc, unsigned int offset, int value)
{
	hil_set(gc, offset, value);
	set_bit(offset, outputs);
	return 0;
}

static int hil_get(struct gpio_chip *gc, unsigned int offset)
{
	return test_bit(offset, levels);
}

static int hil_to_irq(struct gpio_chip *gc, unsigned int offset)
{
	return irq_base + offset;
}

/* Runs in hard interrupt context, as a real pin's interrupt would. */
static void hil_fire(struct irq_work *work)
{
	unsigned int offset;
	unsigned long flags;

	spin_lock_irqsave(&lock, flags);
	for_each_set_bit(offset, pending, HIL_NGPIO) {
		clear_bit(offset, pending);
		generic_handle_irq(irq_base + offset);
		clear_bit(offset, levels);
	}
	spin_unlock_irqrestore(&lock, flags);
}

static DEFINE_IRQ_WORK(fire_work, hil_fire);

static int pulse_set(const char *val, const struct kernel_param *kp)
{
	unsigned int offset;
	unsigned long flags;
	int ret = kstrtouint(val, 10, &offset);

	if (ret)
		return ret;
	if (offset >= HIL_NGPIO || test_bit(offset, outputs))
		return -EINVAL;
	spin_lock_irqsave(&lock, flags);
	set_bit(offset, levels);
	set_bit(offset, pending);
	spin_unlock_irqrestore(&lock, flags);
	irq_work_queue(&fire_work);
	return 0;
}

static const struct kernel_param_ops pulse_ops = { .set = pulse_set };
module_param_cb(pulse, &pulse_ops, NULL, 0200);
MODULE_PARM_DESC(pulse, "write a line offset: one rising edge (and its event) on that input line");

static int levels_get(char *buf, const struct kernel_param *kp)
{
	unsigned int offset;
	int n = 0;

	for_each_set_bit(offset, outputs, HIL_NGPIO)
		n += scnprintf(buf + n, PAGE_SIZE - n, "%u %d\n", offset, test_bit(offset, levels));
	return n;
}

static const struct kernel_param_ops levels_ops = { .get = levels_get };
module_param_cb(levels, &levels_ops, NULL, 0444);
MODULE_PARM_DESC(levels, "read: one \"LINE LEVEL\" record per line set as an output");

static void hil_cleanup(void)
{
	if (registered)
		gpiochip_remove(&chip);
	irq_work_sync(&fire_work);
	if (irq_base >= 0)
		irq_free_descs(irq_base, HIL_NGPIO);
}

static int __init hil_gpio_init(void)
{
	unsigned int i;
	int ret;

	irq_base = irq_alloc_descs(-1, 0, HIL_NGPIO, NUMA_NO_NODE);
	if (irq_base < 0)
		return irq_base;
	for (i = 0; i < HIL_NGPIO; i++) {
		irq_set_chip_and_handler(irq_base + i, &dummy_irq_chip, handle_simple_irq);
		irq_modify_status(irq_base + i, IRQ_NOREQUEST | IRQ_NOPROBE, 0);
	}

	chip.label = "hil-gpio";
	chip.owner = THIS_MODULE;
	chip.base = -1;
	chip.ngpio = HIL_NGPIO;
	chip.can_sleep = false;
	chip.get_direction = hil_get_direction;
	chip.direction_input = hil_direction_input;
	chip.direction_output = hil_direction_output;
	chip.get = hil_get;
	chip.set = hil_set;
	chip.to_irq = hil_to_irq;
	ret = gpiochip_add_data(&chip, NULL);
	if (ret) {
		hil_cleanup();
		return ret;
	}
	registered = true;
	return 0;
}

static void __exit hil_gpio_exit(void)
{
	hil_cleanup();
}

module_init(hil_gpio_init);
module_exit(hil_gpio_exit);
MODULE_LICENSE("GPL");
MODULE_DESCRIPTION("ducklane HIL: a GPIO chip with test-pulsed edge events");
