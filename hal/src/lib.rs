//! # ducklane-hal: the boundary between the autopilot and the world
//!
//! Everything the control loop touches outside its own memory goes through the traits in this
//! crate: [`Camera`] hands out frames, [`Drive`] takes wheel duties, [`Clock`] tells and waits for
//! time, [`Encoders`] counts wheel ticks. The robot, the built-in simulator, a recorded log, an
//! external simulator over a pipe and the test mocks all implement the same traits, so the one
//! loop in `ducklane::executor` runs unchanged against each of them. Which world is used is chosen
//! once at start-up, never by `cfg` inside the loop.
//!
//! ## Shapes that keep the loop allocation-free
//! * [`Frame`] *borrows* its bytes from the camera's own buffer (an mmap'd V4L2 buffer, a
//!   simulator's render target, a log reader's scratch buffer). Nothing is copied or allocated to
//!   hand a frame to the pipeline; the borrow ends before the camera is asked for the next one.
//! * [`Camera::latest`] is non-blocking and returns only the newest complete frame: older ones are
//!   dropped inside the camera and counted in [`CaptureStats`]. This is "latest frame wins".
//! * [`Drive::set`] takes a `Copy` [`WheelDuty`]; errors are small enums, never boxed.
//! * [`Clock`] is a trait so simulations and tests run in virtual time.
//!
//! ## Safety
//! Every [`Drive`] also hands out an [`EmergencyStop`] at start-up: a `Send + Sync` handle that a
//! watchdog thread, a signal handler thread or the panic hook can use to stop the wheels without
//! going through the loop (which may be the thing that is stuck).

pub mod calibrated_camera;
pub mod camera_model;
pub mod clock;
pub mod encoders;
pub mod gpio;
pub mod hut;
pub mod i2c;
pub mod inject;
pub mod leds;
/// Test doubles (feature `test-support`, on for this workspace's tests and benchmarks).
#[cfg(any(test, feature = "test-support"))]
pub mod mock;
pub mod projection;
#[cfg(any(test, feature = "test-support"))]
pub mod recording;
pub mod sched;
pub mod triple;
pub mod v4l2;

use core::fmt;

pub use camera_model::CameraModel;
pub use clock::{ManualClock, MonotonicClock};
pub use projection::Projection;

/// How the bytes of a [`Frame`] encode pixels. The names follow V4L2's fourcc codes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PixelFormat {
    /// 8-bit R, G, B per pixel (V4L2 `RGB3`).
    Rgb24,
    /// 4:2:2 packed Y0 U Y1 V, two pixels per 4 bytes (V4L2 `YUYV`).
    Yuyv,
    /// 8-bit luma only (V4L2 `GREY`).
    Grey,
    /// 8-bit Bayer, RGGB order: even rows R G R G…, odd rows G B G B… (V4L2 `RGGB`).
    BayerRggb8,
    /// 10-bit Bayer RGGB, one sample per little-endian 16-bit word, value in the low 10 bits
    /// (V4L2 `RG10`). This is what the Jetson's IMX219 gives over raw V4L2, without the ISP.
    BayerRggb10,
}

impl PixelFormat {
    /// Every supported format, for tests and benchmarks that must cover them all.
    pub const ALL: [PixelFormat; 5] = [
        PixelFormat::Rgb24,
        PixelFormat::Yuyv,
        PixelFormat::Grey,
        PixelFormat::BayerRggb8,
        PixelFormat::BayerRggb10,
    ];

    /// The V4L2 fourcc code.
    pub const fn fourcc(self) -> [u8; 4] {
        match self {
            PixelFormat::Rgb24 => *b"RGB3",
            PixelFormat::Yuyv => *b"YUYV",
            PixelFormat::Grey => *b"GREY",
            PixelFormat::BayerRggb8 => *b"RGGB",
            PixelFormat::BayerRggb10 => *b"RG10",
        }
    }

    /// The format for a V4L2 fourcc code, if ducklane supports it.
    pub fn from_fourcc(code: [u8; 4]) -> Option<PixelFormat> {
        PixelFormat::ALL.into_iter().find(|f| f.fourcc() == code)
    }

    /// The name used in configuration files (`pixel_format = "yuyv"`).
    pub const fn config_name(self) -> &'static str {
        match self {
            PixelFormat::Rgb24 => "rgb24",
            PixelFormat::Yuyv => "yuyv",
            PixelFormat::Grey => "grey",
            PixelFormat::BayerRggb8 => "rggb8",
            PixelFormat::BayerRggb10 => "rg10",
        }
    }

    /// The format with the given configuration name.
    pub fn from_config_name(name: &str) -> Option<PixelFormat> {
        PixelFormat::ALL
            .into_iter()
            .find(|f| f.config_name() == name)
    }

    /// Bytes needed for one row of `width` pixels without padding.
    pub const fn min_stride(self, width: u32) -> usize {
        let w = width as usize;
        match self {
            PixelFormat::Rgb24 => w * 3,
            PixelFormat::Yuyv | PixelFormat::BayerRggb10 => w * 2,
            PixelFormat::Grey | PixelFormat::BayerRggb8 => w,
        }
    }

    /// Whether the format needs an even width (YUYV pairs, Bayer cells) and height (Bayer cells).
    pub const fn needs_even(self) -> (bool, bool) {
        match self {
            PixelFormat::Rgb24 | PixelFormat::Grey => (false, false),
            PixelFormat::Yuyv => (true, false),
            PixelFormat::BayerRggb8 | PixelFormat::BayerRggb10 => (true, true),
        }
    }
}

impl fmt::Display for PixelFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let code = self.fourcc();
        write!(
            f,
            "{} ({})",
            self.config_name(),
            core::str::from_utf8(&code).unwrap_or("????")
        )
    }
}

/// Why a byte slice cannot be a [`Frame`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("frame size {width}x{height} is empty")]
    Empty { width: u32, height: u32 },
    #[error(
        "{format} needs an even width and height (Bayer) or width (YUYV), got {width}x{height}"
    )]
    OddSize {
        format: PixelFormat,
        width: u32,
        height: u32,
    },
    #[error("stride {stride} is shorter than one row of {width} {format} pixels ({min} bytes)")]
    StrideTooSmall {
        format: PixelFormat,
        width: u32,
        stride: usize,
        min: usize,
    },
    #[error("{len} bytes cannot hold {height} rows of stride {stride} (need {need})")]
    TooShort {
        len: usize,
        height: u32,
        stride: usize,
        need: usize,
    },
}

/// One camera image, borrowed from the buffer of whoever captured it.
///
/// Rows run top first; row `y` starts at byte `y * stride`. `timestamp_ns` is the capture time on
/// the same clock as [`Clock::now_ns`] (CLOCK_MONOTONIC on the robot, virtual time in simulation),
/// so `now - timestamp_ns` is the frame's age.
#[derive(Clone, Copy, Debug)]
pub struct Frame<'a> {
    data: &'a [u8],
    width: u32,
    height: u32,
    stride: usize,
    format: PixelFormat,
    /// Sequence number from the driver; gaps mean frames the driver itself dropped.
    pub sequence: u64,
    /// Capture time in nanoseconds on the loop's clock.
    pub timestamp_ns: u64,
}

impl<'a> Frame<'a> {
    /// A frame over `data`, checked so that every row the pipeline reads is in bounds.
    pub fn new(
        data: &'a [u8],
        width: u32,
        height: u32,
        stride: usize,
        format: PixelFormat,
        sequence: u64,
        timestamp_ns: u64,
    ) -> Result<Self, FrameError> {
        if width == 0 || height == 0 {
            return Err(FrameError::Empty { width, height });
        }
        let (even_w, even_h) = format.needs_even();
        if (even_w && !width.is_multiple_of(2)) || (even_h && !height.is_multiple_of(2)) {
            return Err(FrameError::OddSize {
                format,
                width,
                height,
            });
        }
        let min = format.min_stride(width);
        if stride < min {
            return Err(FrameError::StrideTooSmall {
                format,
                width,
                stride,
                min,
            });
        }
        // The last row needs only its pixels, not the padding after them.
        let need = stride * (height as usize - 1) + min;
        if data.len() < need {
            return Err(FrameError::TooShort {
                len: data.len(),
                height,
                stride,
                need,
            });
        }
        Ok(Frame {
            data,
            width,
            height,
            stride,
            format,
            sequence,
            timestamp_ns,
        })
    }

    pub fn data(&self) -> &'a [u8] {
        self.data
    }
    pub fn width(&self) -> u32 {
        self.width
    }
    pub fn height(&self) -> u32 {
        self.height
    }
    pub fn stride(&self) -> usize {
        self.stride
    }
    pub fn format(&self) -> PixelFormat {
        self.format
    }

    /// The pixel bytes of row `y` (without padding). Panics if `y >= height`.
    #[inline]
    pub fn row(&self, y: u32) -> &'a [u8] {
        let start = y as usize * self.stride;
        &self.data[start..start + self.format.min_stride(self.width)]
    }
}

/// Normalised wheel commands: the duty each motor gets, in [-1, 1], positive = forward.
/// This is Duckietown's `WheelsCmdStamped.vel_left/right`: what the HUT's PWM mapping consumes.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct WheelDuty {
    pub left: f32,
    pub right: f32,
}

impl WheelDuty {
    pub const STOP: WheelDuty = WheelDuty {
        left: 0.0,
        right: 0.0,
    };

    /// Duties clamped to [-1, 1]; NaN becomes 0 (stop), so a numeric fault can never spin a wheel.
    pub fn new(left: f32, right: f32) -> WheelDuty {
        fn clean(d: f32) -> f32 {
            if d.is_nan() { 0.0 } else { d.clamp(-1.0, 1.0) }
        }
        WheelDuty {
            left: clean(left),
            right: clean(right),
        }
    }

    pub fn is_stop(&self) -> bool {
        self.left == 0.0 && self.right == 0.0
    }
}

/// Counters a camera keeps about frames the loop never saw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CaptureStats {
    /// Complete frames that were replaced by a newer one before the loop asked (latest wins).
    pub dropped: u64,
    /// Frames missing from the driver's sequence numbers (dropped before they reached us).
    pub sequence_gaps: u64,
    /// Frames handed to the loop.
    pub delivered: u64,
    /// Capture faults the camera saw: failed dequeue/queue ioctls, buffers the driver flagged as
    /// bad (`V4L2_BUF_FLAG_ERROR`, short `bytesused`), capture timeouts, scripted faults. A
    /// fault that reaches the loop is counted here as well as ending in a stop and a reopen.
    pub errors: u64,
}

/// What kind of fault a device reported. Kept small and `Copy` so the loop can carry it by value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultKind {
    /// The device node vanished or was closed (ENODEV, camera unplugged, module removed).
    Disconnected,
    /// An I/O error from the driver (EIO, NACK on the bus, ...).
    Io,
    /// The device did not answer in time.
    Timeout,
    /// The device sent something that is not a valid frame or reply.
    BadData,
    /// The world ended normally (a replayed log or a pipe reached its end).
    EndOfStream,
    /// The emergency stop has tripped: the drive refuses every command from then on.
    Stopped,
}

/// A device fault: what failed, on which device, and the OS error number if there was one.
/// `device` and `what` are `'static` so raising a fault never allocates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{device}: {what}: {kind:?}{}", errno_suffix(*.errno))]
pub struct HalError {
    pub kind: FaultKind,
    pub device: &'static str,
    pub what: &'static str,
    pub errno: Option<i32>,
}

fn errno_suffix(errno: Option<i32>) -> String {
    match errno {
        Some(e) => format!(" ({})", std::io::Error::from_raw_os_error(e)),
        None => String::new(),
    }
}

impl HalError {
    pub const fn new(kind: FaultKind, device: &'static str, what: &'static str) -> Self {
        HalError {
            kind,
            device,
            what,
            errno: None,
        }
    }

    /// A fault carrying the OS error of `err` (kind derived from the errno).
    pub fn from_io(device: &'static str, what: &'static str, err: &std::io::Error) -> Self {
        let errno = err.raw_os_error();
        let kind = match errno {
            Some(libc::ENODEV) | Some(libc::ENXIO) | Some(libc::ENOENT) | Some(libc::EBADF) => {
                FaultKind::Disconnected
            }
            Some(libc::ETIMEDOUT) | Some(libc::EAGAIN) => FaultKind::Timeout,
            _ => FaultKind::Io,
        };
        HalError {
            kind,
            device,
            what,
            errno,
        }
    }
}

/// A source of frames. Implementations keep their own buffers, sized when they are opened.
pub trait Camera {
    /// The newest complete frame captured since the last call, or `Ok(None)` if no new frame has
    /// arrived. Never blocks for longer than it takes to drain what is already queued. Older
    /// complete frames are dropped (and counted), never queued for later: latest frame wins.
    /// A frame is never returned twice.
    fn latest(&mut self) -> Result<Option<Frame<'_>>, HalError>;

    /// Counters about frames the loop did not get.
    fn stats(&self) -> CaptureStats;

    /// Try to bring the camera back after `latest` failed. The loop calls this only after it
    /// has stopped the motors. `Ok(())`: frames will come again; `Err`: the fault is final (the
    /// hardware-fault exit). The default cannot recover.
    fn recover(&mut self) -> Result<(), HalError> {
        Err(HalError::new(
            FaultKind::Disconnected,
            "camera",
            "this camera cannot be reopened",
        ))
    }
}

/// Counters a drive keeps about the bus, for the executor's monitor.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DriveStats {
    /// Failed bus transactions, including those that a retry then fixed.
    pub io_errors: u64,
    /// Retries made inside `set`/`stop` after a failed transaction.
    pub retries: u64,
}

/// The wheels.
pub trait Drive {
    /// Command both wheels. Must not allocate; may retry a bounded number of times internally.
    fn set(&mut self, duty: WheelDuty) -> Result<(), HalError>;

    /// Stop both wheels. Idempotent; the last thing every exit path calls.
    fn stop(&mut self) -> Result<(), HalError> {
        self.set(WheelDuty::STOP)
    }

    /// A handle that stops the wheels from another thread, bypassing the loop.
    /// Called once at start-up (it may allocate).
    fn emergency_stop(&self) -> std::sync::Arc<dyn EmergencyStop>;

    /// Counters about failed and retried commands. Cheap, non-blocking; drives without a bus
    /// report zeros.
    fn stats(&self) -> DriveStats {
        DriveStats::default()
    }
}

/// Stops the wheels from any thread: the watchdog, the signal thread, the panic hook.
/// Implementations must not take a lock the loop may hold while blocked, and must be best effort:
/// they try every wheel even if one write fails.
pub trait EmergencyStop: Send + Sync {
    fn stop_now(&self);
}

/// Monotonic time in nanoseconds, and waiting for it.
pub trait Clock {
    /// Nanoseconds since an arbitrary fixed origin; never goes backwards.
    fn now_ns(&self) -> u64;
    /// Return at or after `deadline_ns` (absolute). Returns immediately if it has passed.
    /// Virtual clocks advance to the deadline instead of sleeping.
    fn sleep_until_ns(&self, deadline_ns: u64);
}

/// Cumulative wheel ticks, signed by the commanded direction (the encoders sense no direction).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EncoderTicks {
    pub left: i64,
    pub right: i64,
}

/// Wheel encoders.
pub trait Encoders {
    /// The cumulative tick counts now. Lock-free and non-blocking.
    fn ticks(&self) -> EncoderTicks;
}
