//! GPIO output lines: the right motor's direction (IN1/IN2), the HUT keep-alive, and the chip the
//! wheel encoders' edge events come from.
//!
//! ## Backends
//! * [`GpioParams::Cdev`]: the GPIO character device through `gpio-cdev` 0.6, which speaks the
//!   uAPI **v1** ioctls. The Nano's L4T 32.x kernel (4.9) has no v2 (that came with 5.10).
//!   This is the crate that `linux-embedded-hal`'s `gpio_cdev` feature wraps; it is used directly
//!   because `linux_embedded_hal::CdevPin` owns its `LineHandle` and sets it through `&mut self`,
//!   while the motor driver and its emergency stop must share one handle per line: uAPI v1 lets a
//!   line be requested only once (a second request fails with EBUSY), and `LineHandle::set_value`
//!   takes `&self` (one ioctl on a stack buffer, no allocation, no lock).
//! * [`GpioParams::File`]: line levels written to a text file, one `LINE LEVEL` record per line in
//!   the order the lines were requested, rewritten in place on every change. This is for the
//!   hardware-in-the-loop VM, which has no GPIO: a test reads the file. It is only ever used when
//!   the configuration says so (`hardware.gpio_backend = "file:PATH"`), never as a fallback when
//!   the chip cannot be opened.

use std::fs::File;
use std::io;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use gpio_cdev::{Chip, LineHandle, LineRequestFlags};

use crate::{FaultKind, HalError};

/// An output line that can be shared between the loop and the emergency stop (`&self`).
pub trait OutputLine: Send + Sync {
    /// Drive the line high (`true`) or low. Must not allocate.
    fn set_level(&self, high: bool) -> io::Result<()>;
    /// The line's offset on its chip (for messages).
    fn offset(&self) -> u32;
}

/// Where GPIO lines live.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum GpioParams {
    /// A GPIO character device, e.g. `/dev/gpiochip0`.
    Cdev { chip: PathBuf },
    /// Levels written to this file (hardware-in-the-loop only).
    File { path: PathBuf },
}

/// An opened GPIO backend that hands out lines.
pub enum Gpio {
    Cdev(Box<Chip>),
    File(Arc<FileGpio>),
}

const DEVICE: &str = "GPIO";

/// The errno inside a gpio-cdev error, if it wraps one (found without allocating).
fn cdev_errno(e: &gpio_cdev::Error) -> Option<i32> {
    let source = std::error::Error::source(e);
    source
        .and_then(|s| s.downcast_ref::<io::Error>())
        .and_then(io::Error::raw_os_error)
        .or_else(|| {
            source
                .and_then(|s| s.downcast_ref::<nix::errno::Errno>())
                .map(|n| *n as i32)
        })
}

fn cdev_error(what: &'static str, e: &gpio_cdev::Error) -> HalError {
    // gpio-cdev wraps the OS error; recover its errno for the fault kind.
    match cdev_errno(e) {
        Some(n) => HalError::from_io(DEVICE, what, &io::Error::from_raw_os_error(n)),
        None => HalError::new(FaultKind::Io, DEVICE, what),
    }
}

impl Gpio {
    /// Open the backend. Fails (never falls back) if the chip or file cannot be opened.
    pub fn open(params: &GpioParams) -> Result<Gpio, HalError> {
        match params {
            GpioParams::Cdev { chip } => Chip::new(chip)
                .map(|c| Gpio::Cdev(Box::new(c)))
                .map_err(|e| cdev_error("cannot open the GPIO chip", &e)),
            GpioParams::File { path } => FileGpio::create(path)
                .map(|f| Gpio::File(Arc::new(f)))
                .map_err(|e| HalError::from_io(DEVICE, "cannot create the GPIO level file", &e)),
        }
    }

    /// A one-line description: chip name and label, or the level file.
    pub fn describe(&self) -> String {
        match self {
            Gpio::Cdev(chip) => format!(
                "{} ({}, {} lines, label {:?})",
                chip.path().display(),
                chip.name(),
                chip.num_lines(),
                chip.label()
            ),
            Gpio::File(f) => format!("level file {}", f.path.display()),
        }
    }

    /// Request `offset` as an output driven to `initial` right away.
    pub fn output(
        &mut self,
        offset: u32,
        initial: bool,
        consumer: &str,
    ) -> Result<Arc<dyn OutputLine>, HalError> {
        match self {
            Gpio::Cdev(chip) => {
                let line = chip
                    .get_line(offset)
                    .map_err(|e| cdev_error("no such GPIO line", &e))?;
                let handle = line
                    .request(LineRequestFlags::OUTPUT, u8::from(initial), consumer)
                    .map_err(|e| cdev_error("cannot request the GPIO line (busy?)", &e))?;
                Ok(Arc::new(CdevLine { handle, offset }))
            }
            Gpio::File(f) => {
                let slot = f.add(offset, initial).map_err(|e| {
                    HalError::from_io(DEVICE, "cannot write the GPIO level file", &e)
                })?;
                Ok(Arc::new(FileLine {
                    gpio: Arc::clone(f),
                    slot,
                    offset,
                }))
            }
        }
    }

    /// What the chip says about a line (name, current consumer), for the bring-up report.
    pub fn line_info(&mut self, offset: u32) -> String {
        match self {
            Gpio::Cdev(chip) => match chip.get_line(offset).and_then(|l| l.info()) {
                Ok(info) => format!(
                    "line {offset} name {:?} consumer {:?} {:?}",
                    info.name().unwrap_or("?"),
                    info.consumer().unwrap_or("-"),
                    info.direction()
                ),
                Err(e) => format!("line {offset}: {e}"),
            },
            Gpio::File(_) => format!("line {offset} (level file)"),
        }
    }

    /// The character device, for the encoders' edge events (the file backend has none).
    pub fn chip(&mut self) -> Option<&mut Chip> {
        match self {
            Gpio::Cdev(chip) => Some(chip),
            Gpio::File(_) => None,
        }
    }
}

/// A requested line of a GPIO character device.
pub struct CdevLine {
    handle: LineHandle,
    offset: u32,
}

impl OutputLine for CdevLine {
    /// One ioctl. A failure keeps its errno and allocates nothing (it may be on the loop's
    /// thread, through the motor driver).
    fn set_level(&self, high: bool) -> io::Result<()> {
        self.handle
            .set_value(u8::from(high))
            .map_err(|e| match cdev_errno(&e) {
                Some(n) => io::Error::from_raw_os_error(n),
                None => io::Error::from(io::ErrorKind::Other),
            })
    }
    fn offset(&self) -> u32 {
        self.offset
    }
}

/// Most lines one level file holds (the HUT needs three outputs).
const FILE_MAX_LINES: usize = 16;
/// Bytes per record: `"%5u %u\n"`.
const RECORD_LEN: usize = 8;

/// The file backend: every line's level, rewritten in place (fixed-width records, so the file
/// never needs truncating and an update never allocates).
pub struct FileGpio {
    path: PathBuf,
    state: Mutex<FileState>,
}

struct FileState {
    file: File,
    lines: [(u32, bool); FILE_MAX_LINES],
    count: usize,
}

impl FileGpio {
    fn create(path: &Path) -> io::Result<FileGpio> {
        let file = File::create(path)?;
        Ok(FileGpio {
            path: path.to_path_buf(),
            state: Mutex::new(FileState {
                file,
                lines: [(0, false); FILE_MAX_LINES],
                count: 0,
            }),
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, FileState> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn add(&self, offset: u32, level: bool) -> io::Result<usize> {
        let mut st = self.lock();
        if st.lines[..st.count].iter().any(|&(o, _)| o == offset) {
            return Err(io::Error::from_raw_os_error(libc::EBUSY));
        }
        if st.count == FILE_MAX_LINES {
            return Err(io::Error::other("too many lines for the GPIO level file"));
        }
        let slot = st.count;
        st.lines[slot] = (offset, level);
        st.count += 1;
        st.write_slot(slot)?;
        Ok(slot)
    }

    fn set(&self, slot: usize, level: bool) -> io::Result<()> {
        let mut st = self.lock();
        st.lines[slot].1 = level;
        st.write_slot(slot)
    }
}

impl FileState {
    fn write_slot(&mut self, slot: usize) -> io::Result<()> {
        let (offset, level) = self.lines[slot];
        let mut rec = [b' '; RECORD_LEN];
        // Right-aligned offset in 5 columns, a space, the level, a newline.
        let mut n = offset.min(99_999);
        for i in (0..5).rev() {
            rec[i] = b'0' + (n % 10) as u8;
            n /= 10;
            if n == 0 {
                break;
            }
        }
        rec[6] = if level { b'1' } else { b'0' };
        rec[7] = b'\n';
        self.file.write_all_at(&rec, (slot * RECORD_LEN) as u64)
    }
}

/// One line of the file backend.
pub struct FileLine {
    gpio: Arc<FileGpio>,
    slot: usize,
    offset: u32,
}

impl OutputLine for FileLine {
    fn set_level(&self, high: bool) -> io::Result<()> {
        self.gpio.set(self.slot, high)
    }
    fn offset(&self) -> u32 {
        self.offset
    }
}

/// Parse a level file back into `(line, level)` pairs, in request order: what a
/// hardware-in-the-loop test does with the file.
pub fn read_level_file(text: &str) -> Result<Vec<(u32, bool)>, String> {
    text.lines()
        .map(|l| {
            let mut it = l.split_whitespace();
            let offset = it.next().and_then(|s| s.parse().ok());
            let level = match it.next() {
                Some("1") => Some(true),
                Some("0") => Some(false),
                _ => None,
            };
            match (offset, level, it.next()) {
                (Some(o), Some(v), None) => Ok((o, v)),
                _ => Err(format!("bad GPIO level record {l:?}")),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_backend_records_levels_in_request_order_and_rewrites_in_place() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("levels");
        let mut gpio = Gpio::open(&GpioParams::File { path: path.clone() }).unwrap();
        let keep = gpio.output(149, true, "t").unwrap();
        let in1 = gpio.output(38, false, "t").unwrap();
        let in2 = gpio.output(200, true, "t").unwrap();
        let read = || read_level_file(&std::fs::read_to_string(&path).unwrap()).unwrap();
        assert_eq!(read(), vec![(149, true), (38, false), (200, true)]);
        in1.set_level(true).unwrap();
        in2.set_level(false).unwrap();
        assert_eq!(read(), vec![(149, true), (38, true), (200, false)]);
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            "  149 1\n   38 1\n  200 0\n"
        );
        assert_eq!(keep.offset(), 149);
        // A line can be requested once, as with the character device.
        assert!(gpio.output(38, false, "t").is_err());
    }

    #[test]
    fn missing_chip_is_an_error_not_a_fallback() {
        let err = Gpio::open(&GpioParams::Cdev {
            chip: PathBuf::from("/nonexistent/gpiochip9"),
        })
        .err()
        .expect("must fail");
        assert_eq!(err.kind, FaultKind::Disconnected);
    }

    #[test]
    fn level_file_parser_rejects_garbage() {
        assert!(read_level_file("  38 1\n 200 2\n").is_err());
        assert_eq!(read_level_file("").unwrap(), vec![]);
    }
}
