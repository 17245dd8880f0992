//! Transaction recorders for bus-level tests: an [`I2cBus`] and [`OutputLine`]s that append
//! every write, in order, to one shared [`TxLog`], so a test can assert the exact bytes *and* the
//! order across the I2C bus and the GPIO lines (direction before PWM), and inject bus failures.
//!
//! This plays the role `embedded-hal-mock` plays for embedded-hal drivers; it is our own because
//! the drivers are written against [`I2cBus`] (no allocation per write) and because one log
//! across both kinds of device is what the ordering tests need.

use std::io;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};

use crate::gpio::OutputLine;
use crate::i2c::I2cBus;

/// One recorded transaction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tx {
    /// A successful I2C block write of `data` to `reg` of the device at `addr`.
    I2c { addr: u16, reg: u8, data: [u8; 4] },
    /// A block write that failed (injected).
    I2cFailed { addr: u16, reg: u8 },
    /// A GPIO line driven to a level.
    Gpio { line: u32, high: bool },
}

/// The shared, ordered log of transactions.
#[derive(Clone, Debug, Default)]
pub struct TxLog(Arc<Mutex<Vec<Tx>>>);

impl TxLog {
    fn push(&self, tx: Tx) {
        self.0.lock().unwrap_or_else(|p| p.into_inner()).push(tx);
    }
    /// Everything recorded so far, and clear the log.
    pub fn take(&self) -> Vec<Tx> {
        std::mem::take(&mut *self.0.lock().unwrap_or_else(|p| p.into_inner()))
    }
}

/// A recording I2C device at `addr`. Clones share the failure plan.
#[derive(Clone, Debug)]
pub struct RecordingBus {
    addr: u16,
    log: TxLog,
    failures: Arc<AtomicU32>,
    /// Values returned by `read_byte`, or `None` for a device that does not answer.
    read_value: Option<u8>,
}

impl RecordingBus {
    pub fn new(addr: u16, log: &TxLog) -> Self {
        RecordingBus {
            addr,
            log: log.clone(),
            failures: Arc::new(AtomicU32::new(0)),
            read_value: Some(0),
        }
    }

    /// The next `n` writes fail with EIO (`u32::MAX`: every write from now on).
    pub fn fail_next(&self, n: u32) {
        self.failures.store(n, Ordering::SeqCst);
    }

    /// Reads fail with ENXIO, as for an address nobody answers.
    pub fn absent(mut self) -> Self {
        self.read_value = None;
        self
    }
}

impl I2cBus for RecordingBus {
    fn write_block(&mut self, reg: u8, data: &[u8; 4]) -> io::Result<()> {
        let left = self.failures.load(Ordering::SeqCst);
        if left > 0 {
            if left != u32::MAX {
                self.failures.store(left - 1, Ordering::SeqCst);
            }
            self.log.push(Tx::I2cFailed {
                addr: self.addr,
                reg,
            });
            return Err(io::Error::from_raw_os_error(libc::EIO));
        }
        self.log.push(Tx::I2c {
            addr: self.addr,
            reg,
            data: *data,
        });
        Ok(())
    }

    fn read_byte(&mut self, _reg: u8) -> io::Result<u8> {
        self.read_value
            .ok_or_else(|| io::Error::from_raw_os_error(libc::ENXIO))
    }
}

/// A [`RecordingBus`] whose `stall_at`-th write (counted from 1) blocks until `release` fires
/// or is dropped: a transaction stuck in the driver, for the emergency-stop tests.
pub struct StallingBus {
    inner: RecordingBus,
    writes: u32,
    stall_at: u32,
    release: Option<std::sync::mpsc::Receiver<()>>,
}

impl StallingBus {
    pub fn new(inner: RecordingBus, stall_at: u32, release: std::sync::mpsc::Receiver<()>) -> Self {
        StallingBus {
            inner,
            writes: 0,
            stall_at,
            release: Some(release),
        }
    }

    /// One that never stalls (the other handle of a driver under test needs the same type).
    pub fn never(inner: RecordingBus) -> Self {
        StallingBus {
            inner,
            writes: 0,
            stall_at: 0,
            release: None,
        }
    }
}

impl I2cBus for StallingBus {
    fn write_block(&mut self, reg: u8, data: &[u8; 4]) -> io::Result<()> {
        self.writes += 1;
        if self.writes == self.stall_at
            && let Some(r) = self.release.take()
        {
            let _ = r.recv();
        }
        self.inner.write_block(reg, data)
    }

    fn read_byte(&mut self, reg: u8) -> io::Result<u8> {
        self.inner.read_byte(reg)
    }
}

/// A recording GPIO output line.
#[derive(Debug)]
pub struct RecordingLine {
    line: u32,
    log: TxLog,
}

impl RecordingLine {
    pub fn new(line: u32, log: &TxLog) -> Arc<Self> {
        Arc::new(RecordingLine {
            line,
            log: log.clone(),
        })
    }
}

impl OutputLine for RecordingLine {
    fn set_level(&self, high: bool) -> io::Result<()> {
        self.log.push(Tx::Gpio {
            line: self.line,
            high,
        });
        Ok(())
    }
    fn offset(&self) -> u32 {
        self.line
    }
}
