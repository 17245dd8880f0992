//! The I2C bus as the HUT drivers see it: one device (one 7-bit address) that takes SMBus
//! "I2C block writes" of a register and four data bytes.
//!
//! ## Why a trait of our own, and why `i2cdev` directly
//! The motor and LED drivers ([`crate::hut`], [`crate::leds`]) are written against [`I2cBus`] so
//! that tests can record every transaction (the `recording` module, feature `test-support`) and
//! assert the exact bytes.
//! On the robot the bus is [`LinuxI2c`], a thin wrapper of `i2cdev`'s `LinuxI2CDevice`:
//! `linux-embedded-hal`'s embedded-hal `I2c` implementation collects its operations into a `Vec`
//! on every call (`operations.iter_mut().map(..).collect()` in its `src/i2c.rs`, 0.4 and 0.5:
//! one heap allocation per transaction), which the control loop
//! must not do. `i2cdev`'s SMBus block write builds its `i2c_smbus_data` on the stack.
//!
//! An SMBus I2C block write is, on the wire, START addr+W, register, data…, STOP: exactly the
//! 5-byte write the HUT firmware expects (it auto-increments its register pointer), and one of
//! the few transfer types the kernel's `i2c-stub` accepts (raw `read`/`write` return EOPNOTSUPP
//! there), so the same driver runs on the robot and in the hardware-in-the-loop VM.

use std::io;
use std::path::{Path, PathBuf};

use i2cdev::core::I2CDevice;
use i2cdev::linux::LinuxI2CDevice;

/// One device on an I2C bus.
pub trait I2cBus: Send {
    /// One SMBus I2C-block write: `reg`, then the four bytes of `data`, in one transaction.
    /// Must not allocate.
    fn write_block(&mut self, reg: u8, data: &[u8; 4]) -> io::Result<()>;

    /// One SMBus byte read of `reg` (used to check that a device answers; not in the loop).
    fn read_byte(&mut self, reg: u8) -> io::Result<u8>;
}

/// A device on a Linux I2C character device (`/dev/i2c-N`), addressed with `I2C_SLAVE`.
pub struct LinuxI2c {
    dev: LinuxI2CDevice,
    path: PathBuf,
    address: u16,
}

impl LinuxI2c {
    /// Open `path` and address `address`. Each call opens its own file descriptor, so the
    /// emergency stop can have a bus of its own (the kernel serialises transfers per adapter).
    pub fn open(path: &Path, address: u16) -> io::Result<LinuxI2c> {
        let dev = LinuxI2CDevice::new(path, address).map_err(io::Error::from)?;
        Ok(LinuxI2c {
            dev,
            path: path.to_path_buf(),
            address,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn address(&self) -> u16 {
        self.address
    }
}

impl I2cBus for LinuxI2c {
    fn write_block(&mut self, reg: u8, data: &[u8; 4]) -> io::Result<()> {
        self.dev
            .smbus_write_i2c_block_data(reg, data)
            .map_err(io::Error::from)
    }

    fn read_byte(&mut self, reg: u8) -> io::Result<u8> {
        self.dev.smbus_read_byte_data(reg).map_err(io::Error::from)
    }
}

/// The four register bytes of one PCA9685 channel: `LEDn_ON_L, ON_H, OFF_L, OFF_H`.
pub const fn on_off_bytes(on: u16, off: u16) -> [u8; 4] {
    [
        (on & 0xFF) as u8,
        (on >> 8) as u8,
        (off & 0xFF) as u8,
        (off >> 8) as u8,
    ]
}

/// The register of channel `ch`'s `LEDn_ON_L` (the first of its four registers).
pub const fn channel_register(ch: u8) -> u8 {
    0x06 + 4 * ch
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn channel_registers_match_the_pca9685_map() {
        // The PCA9685's LEDn_ON_L registers, 6 + 4n, as the Python stack writes them: ch8 = 0x26,
        // ch9 = 0x2A, ch10 = 0x2E, ch13 = 0x3A.
        assert_eq!(channel_register(0), 0x06);
        assert_eq!(channel_register(8), 0x26);
        assert_eq!(channel_register(9), 0x2A);
        assert_eq!(channel_register(10), 0x2E);
        assert_eq!(channel_register(13), 0x3A);
        assert_eq!(channel_register(14), 0x3E);
    }

    #[test]
    fn on_off_bytes_are_little_endian_pairs() {
        assert_eq!(on_off_bytes(4096, 0), [0x00, 0x10, 0x00, 0x00]);
        assert_eq!(on_off_bytes(0, 4096), [0x00, 0x00, 0x00, 0x10]);
        assert_eq!(on_off_bytes(0, 255 * 16), [0x00, 0x00, 0xF0, 0x0F]);
        assert_eq!(on_off_bytes(0x123, 0x0FFF), [0x23, 0x01, 0xFF, 0x0F]);
    }
}
