//! The V4L2 camera: the IMX219 of the DB21M over raw V4L2 (RG10 Bayer, no ISP), or any V4L2
//! capture device delivering RG10, RGGB8, YUYV, GREY or RGB24 (a UVC webcam, v4l2loopback in the
//! hardware-in-the-loop VM).
//!
//! ## Design
//! * Opening, format, frame rate and controls go through the `v4l` crate (the setup path may
//!   allocate). What the driver granted is checked against the configuration ([`format`](mod@format)) and
//!   reported in [`CameraInfo`].
//! * Streaming is our own mmap code (`stream`) with 3–4 buffers, in one of two modes
//!   ([`CaptureMode`], `camera.capture`):
//!   - **drain** (the default): [`Camera::latest`] drains the queue to the newest complete frame
//!     at the loop's tick ([`queue`]): latest frame wins, older ones are requeued at once and
//!     counted. No thread, nothing to synchronise; the fd is non-blocking.
//!   - **thread**: a capture thread blocks in `poll()`, copies each frame into a triple buffer
//!     ([`crate::triple`]) and requeues it at once ([`thread`]); `latest` takes the newest copy.
//!
//!   [`V4l2Camera::wait_frame`] waits with a timeout for callers that want to (not the loop).
//!
//!   **Drain is the default, by measurement** (README, "Capture: drain or thread";
//!   `tools/hil/scenarios/capture-bench.sh` measures both on v4l2loopback): the thread only
//!   shortens `latest()`, small against the period, and costs a copy of every frame, three
//!   frame copies of memory and freshness (a frame that completes just before the tick is
//!   still being copied, so the loop gets the previous one or none). It stays selectable for
//!   drivers whose DQBUF is slow, and for drivers that do not flag monotonic timestamps: its
//!   dequeue-time fallback is taken as the frame arrives, while the drain's is taken at the
//!   tick and understates the age by up to a period.
//! * Timestamps are the driver's when it flags them `TIMESTAMP_MONOTONIC` (the same clock as
//!   [`crate::MonotonicClock`]), else the dequeue time (at the tick in the drain mode, as the
//!   frame arrives in the thread mode).
//! * Raw Bayer has no ISP: [`exposure`] runs a bounded, rate-limited auto-exposure on the region
//!   of interest, writing the exposure control with one `VIDIOC_S_CTRL` (no allocation).
//! * Faults: a failed DQBUF/QBUF (ENODEV when the device goes away, EIO) or no frame for
//!   `timeout_ms` closes the stream and returns a [`HalError`] (in the thread mode the thread
//!   publishes it as its last slot and ends). Each is counted in [`CaptureStats::errors`], as
//!   are buffers the driver flagged `V4L2_BUF_FLAG_ERROR`. The loop stops the motors first,
//!   then calls [`Camera::recover`], which reopens up to `reopen_attempts` times (and restarts
//!   the thread); if that fails too, the fault is final (hardware-fault exit).

pub mod exposure;
pub mod format;
pub mod queue;
mod stream;
pub mod thread;

use std::fmt;
use std::io;
use std::path::{Path, PathBuf};

use v4l::capability::Flags as CapFlags;
use v4l::control::{Description, Type as CtrlType, Value};
use v4l::prelude::*;
use v4l::video::Capture;
use v4l::video::capture::Parameters;
use v4l::{Format, FourCC};

use exposure::{AeParams, AutoExposure, roi_brightness};
use format::{Geometry, Granted, Requested, negotiate};
use queue::Drain;
use stream::{DEVICE, MmapStream, xioctl};
use thread::{ThreadCapture, ThreadParams};

use crate::{Camera, CaptureStats, Clock, FaultKind, Frame, HalError, MonotonicClock, PixelFormat};

/// How to open the camera; filled from `[camera]` and `[hardware]` by the application.
#[derive(Clone, Debug, PartialEq)]
pub struct V4l2Params {
    pub device: PathBuf,
    pub width: u32,
    pub height: u32,
    pub fps: u32,
    pub format: PixelFormat,
    /// mmap buffers to request (the driver may grant more).
    pub buffers: u32,
    /// No frame for this long is a fault; also the wait for the first frame \[ms\].
    pub timeout_ms: u32,
    /// Reopen attempts per [`Camera::recover`].
    pub reopen_attempts: u32,
    /// Exposure to set \[µs\]; 0 = leave the driver's.
    pub exposure_us: u32,
    /// Analogue gain to set (driver units); 0 = leave the driver's.
    pub analogue_gain: u32,
    /// Auto-exposure for Bayer formats (`None` = off).
    pub auto_exposure: Option<AeParams>,
    /// Fraction of the frame height above the auto-exposure's region (the vision ROI's top).
    pub ae_roi_top_fraction: f32,
    /// Drain at the loop's tick or copy on a capture thread.
    pub capture: CaptureMode,
}

/// A control the camera offers.
#[derive(Clone, Debug, PartialEq)]
pub struct ControlInfo {
    pub id: u32,
    pub name: String,
    pub min: i64,
    pub max: i64,
    pub value: i64,
    /// Microseconds per control unit (exposure controls; 1 otherwise).
    pub unit_us: f64,
}

/// What the device is and what it granted.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraInfo {
    pub path: PathBuf,
    pub driver: String,
    pub card: String,
    pub geometry: Geometry,
    /// Frame rate the driver granted, if it supports `VIDIOC_S_PARM`.
    pub fps: Option<f64>,
    pub buffers: u32,
    pub exposure: Option<ControlInfo>,
    pub gain: Option<ControlInfo>,
    pub auto_exposure: bool,
    /// Things worth knowing (a control that could not be set, ...).
    pub notes: Vec<String>,
}

impl fmt::Display for CameraInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let g = &self.geometry;
        write!(
            f,
            "{}: {} ({}), {}x{} {}, stride {} B, {} buffers, ",
            self.path.display(),
            self.card,
            self.driver,
            g.width,
            g.height,
            g.format,
            g.stride,
            self.buffers
        )?;
        match self.fps {
            Some(fps) => write!(f, "{fps:.2} fps")?,
            None => write!(f, "frame rate not settable")?,
        }
        for (label, c) in [("exposure", &self.exposure), ("gain", &self.gain)] {
            match c {
                Some(c) => write!(
                    f,
                    ", {label} {:?} = {} [{}..={}]",
                    c.name, c.value, c.min, c.max
                )?,
                None => write!(f, ", no {label} control")?,
            }
        }
        write!(
            f,
            ", auto-exposure {}",
            if self.auto_exposure { "on" } else { "off" }
        )?;
        for n in &self.notes {
            write!(f, "; {n}")?;
        }
        Ok(())
    }
}

/// Why the camera could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    #[error("{}: {what}: {source} (is it the right device, and is nothing else using it?)", .path.display())]
    Io {
        path: PathBuf,
        what: &'static str,
        source: io::Error,
    },
    #[error("{}: {source}", .path.display())]
    Format {
        path: PathBuf,
        source: format::FormatMismatch,
    },
    #[error("{}: {what}", .path.display())]
    Unsupported { path: PathBuf, what: &'static str },
}

impl OpenError {
    fn io(path: &Path, what: &'static str, source: io::Error) -> Self {
        OpenError::Io {
            path: path.to_path_buf(),
            what,
            source,
        }
    }

    /// The fault kind, for the loop.
    pub fn to_hal(&self) -> HalError {
        match self {
            OpenError::Io { what, source, .. } => HalError::from_io(DEVICE, what, source),
            OpenError::Format { .. } => {
                HalError::new(FaultKind::BadData, DEVICE, "the granted format changed")
            }
            OpenError::Unsupported { what, .. } => HalError::new(FaultKind::BadData, DEVICE, what),
        }
    }
}

/// An open, streaming device. Field order matters: the stream (STREAMOFF, munmap) is dropped
/// before the device closes its fd. `Send`: in the thread mode it lives on the capture thread.
struct Open {
    stream: MmapStream,
    dev: Device,
    ae: Option<AutoExposure>,
    exposure: Option<ControlInfo>,
}

impl Open {
    /// Wait up to `timeout_ms` until a frame is ready (`poll`); `Ok(false)` on timeout.
    fn wait_frame(&self, timeout_ms: u32) -> Result<bool, HalError> {
        match self
            .dev
            .handle()
            .poll(libc::POLLIN, timeout_ms.min(i32::MAX as u32) as i32)
        {
            Ok(n) => Ok(n > 0),
            Err(e) if e.raw_os_error() == Some(libc::EINTR) => Ok(false),
            Err(e) => Err(HalError::from_io(DEVICE, "poll failed", &e)),
        }
    }

    /// Feed `frame` to the auto-exposure, if it runs, and write the exposure it asks for.
    /// Budget: ~600 samples and at most one VIDIOC_S_CTRL per `interval`. No allocation.
    fn auto_expose(
        ae: &mut Option<AutoExposure>,
        exposure: Option<&ControlInfo>,
        fd: i32,
        frame: &Frame<'_>,
        roi_top_fraction: f32,
        now_ns: u64,
    ) {
        if let (Some(ae), Some(c)) = (ae.as_mut(), exposure)
            && let Some(brightness) = roi_brightness(frame, roi_top_fraction)
            && let Some(us) = ae.update(brightness, now_ns)
        {
            let v = ((f64::from(us) / c.unit_us).round() as i64).clamp(c.min, c.max);
            // A failed exposure write is not worth stopping for: the next update retries.
            let _ = set_control(fd, c.id, v);
        }
    }
}

/// A frame of `g` over `data` (a buffer's bytes or the capture thread's copy of them).
fn frame_of<'a>(
    g: &Geometry,
    data: &'a [u8],
    sequence: u64,
    timestamp_ns: u64,
) -> Result<Frame<'a>, HalError> {
    Frame::new(
        data,
        g.width,
        g.height,
        g.stride,
        g.format,
        sequence,
        timestamp_ns,
    )
    .map_err(|_| HalError::new(FaultKind::BadData, DEVICE, "buffer is not a frame"))
}

/// How frames get from the driver to the loop: `camera.capture` in the configuration.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CaptureMode {
    /// [`Camera::latest`] drains the queue to the newest buffer at the loop's tick ([`queue`]).
    Drain,
    /// A capture thread waits for each buffer, copies it into a triple buffer and requeues it
    /// at once ([`thread`]); [`Camera::latest`] takes the newest copy.
    Thread,
}

impl CaptureMode {
    pub const ALL: [CaptureMode; 2] = [CaptureMode::Drain, CaptureMode::Thread];

    /// The name used in configuration files (`capture = "drain"`).
    pub const fn config_name(self) -> &'static str {
        match self {
            CaptureMode::Drain => "drain",
            CaptureMode::Thread => "thread",
        }
    }

    pub fn from_config_name(name: &str) -> Option<CaptureMode> {
        CaptureMode::ALL
            .into_iter()
            .find(|m| m.config_name() == name)
    }
}

/// The capture state of one mode.
enum Mode {
    Drain(DrainCapture),
    Thread(ThreadCapture),
}

/// The drain mode: the loop's thread owns the stream and drains it in [`Camera::latest`].
struct DrainCapture {
    open: Option<Open>,
    drain: Drain,
    last_frame_ns: u64,
}

/// A V4L2 capture device, streaming.
pub struct V4l2Camera {
    params: V4l2Params,
    mode: Mode,
    info: CameraInfo,
    clock: MonotonicClock,
    reopens: u64,
}

const fn fourcc(f: PixelFormat) -> FourCC {
    FourCC { repr: f.fourcc() }
}

/// Find a control among the device's: first by id, in order of preference, then by name.
/// Returns its index in `controls` and microseconds per unit.
fn find_control(controls: &[Description], ids: &[(u32, f64)], name: &str) -> Option<(usize, f64)> {
    let integer = |c: &Description| matches!(c.typ, CtrlType::Integer | CtrlType::Integer64);
    for &(id, unit) in ids {
        if let Some(i) = controls.iter().position(|c| integer(c) && c.id == id) {
            return Some((i, unit));
        }
    }
    controls
        .iter()
        .position(|c| integer(c) && c.name.to_ascii_lowercase().contains(name))
        .map(|i| (i, 1.0))
}

/// Ask for the configured size and pixel format and check what the driver granted.
fn set_format(dev: &Device, p: &V4l2Params) -> Result<Geometry, OpenError> {
    let path = &p.device;
    let granted = dev
        .set_format(&Format::new(p.width, p.height, fourcc(p.format)))
        .map_err(|e| OpenError::io(path, "VIDIOC_S_FMT failed", e))?;
    negotiate(
        Requested {
            width: p.width,
            height: p.height,
            format: p.format,
        },
        Granted {
            width: granted.width,
            height: granted.height,
            fourcc: granted.fourcc.repr,
            stride: granted.stride,
            size: granted.size,
        },
    )
    .map_err(|source| OpenError::Format {
        path: path.clone(),
        source,
    })
}

/// Ask for the configured frame rate; the granted one, if the driver says.
fn set_frame_rate(dev: &Device, p: &V4l2Params, notes: &mut Vec<String>) -> Option<f64> {
    match dev.set_params(&Parameters::with_fps(p.fps)) {
        Ok(g) if g.interval.numerator > 0 => {
            Some(f64::from(g.interval.denominator) / f64::from(g.interval.numerator))
        }
        Ok(_) => None,
        Err(e) => {
            notes.push(format!("VIDIOC_S_PARM failed ({e}): frame rate left as is"));
            None
        }
    }
}

/// Find the exposure and gain controls, set the configured values, and describe both.
fn set_exposure_and_gain(
    dev: &Device,
    p: &V4l2Params,
    notes: &mut Vec<String>,
) -> (Option<ControlInfo>, Option<ControlInfo>) {
    use v4l::v4l_sys as sys;
    let fd = dev.handle().fd();
    let controls = dev.query_controls().unwrap_or_default();
    let exposure = find_control(
        &controls,
        &[
            (sys::V4L2_CID_EXPOSURE_ABSOLUTE, 100.0),
            (sys::V4L2_CID_EXPOSURE, 1.0),
        ],
        "exposure",
    );
    let gain = find_control(
        &controls,
        &[
            (sys::V4L2_CID_ANALOGUE_GAIN, 1.0),
            (sys::V4L2_CID_GAIN, 1.0),
        ],
        "gain",
    );
    if p.exposure_us > 0 || p.auto_exposure.is_some() {
        // UVC cameras ignore a manual exposure unless auto exposure is switched to manual.
        if controls.iter().any(|c| c.id == sys::V4L2_CID_EXPOSURE_AUTO) {
            let _ = set_control(fd, sys::V4L2_CID_EXPOSURE_AUTO, 1);
        }
    }
    let exposure = exposure.map(|(i, unit)| (&controls[i], unit));
    let gain = gain.map(|(i, unit)| (&controls[i], unit));
    if let Some((d, unit)) = exposure
        && p.exposure_us > 0
    {
        let v = ((f64::from(p.exposure_us) / unit).round() as i64).clamp(d.minimum, d.maximum);
        if let Err(e) = set_control(fd, d.id, v) {
            notes.push(format!("cannot set {:?} to {v}: {e}", d.name));
        }
    } else if p.exposure_us > 0 {
        notes.push("no exposure control: hardware.exposure_us ignored".into());
    }
    if let Some((d, _)) = gain
        && p.analogue_gain > 0
    {
        let v = i64::from(p.analogue_gain).clamp(d.minimum, d.maximum);
        if let Err(e) = set_control(fd, d.id, v) {
            notes.push(format!("cannot set {:?} to {v}: {e}", d.name));
        }
    } else if p.analogue_gain > 0 {
        notes.push("no gain control: hardware.analogue_gain ignored".into());
    }
    (
        exposure.map(|(d, unit)| control_info(dev, d, unit)),
        gain.map(|(d, unit)| control_info(dev, d, unit)),
    )
}

/// The auto-exposure of a raw Bayer camera with an exposure control, within its range.
fn auto_exposure(
    p: &V4l2Params,
    exposure: Option<&ControlInfo>,
    notes: &mut Vec<String>,
) -> Option<AutoExposure> {
    let bayer = matches!(p.format, PixelFormat::BayerRggb8 | PixelFormat::BayerRggb10);
    match (&p.auto_exposure, exposure) {
        (Some(ae), Some(c)) if bayer => {
            let lo = (c.min.max(0) as f64 * c.unit_us).ceil() as u32;
            let hi = (c.max.max(0) as f64 * c.unit_us).floor() as u32;
            let params = AeParams {
                min_us: ae.min_us.max(lo),
                max_us: ae.max_us.min(hi),
                ..*ae
            };
            Some(AutoExposure::new(
                params,
                (c.value.max(0) as f64 * c.unit_us) as u32,
            ))
        }
        (Some(_), None) if bayer => {
            notes.push("no exposure control: auto-exposure off".into());
            None
        }
        _ => None,
    }
}

fn control_info(dev: &Device, d: &Description, unit_us: f64) -> ControlInfo {
    let value = match dev.control(d.id).map(|c| c.value) {
        Ok(Value::Integer(v)) => v,
        _ => d.default,
    };
    ControlInfo {
        id: d.id,
        name: d.name.clone(),
        min: d.minimum,
        max: d.maximum,
        value,
        unit_us,
    }
}

fn set_control(fd: i32, id: u32, value: i64) -> io::Result<()> {
    let mut c = v4l::v4l_sys::v4l2_control {
        id,
        value: value as i32,
    };
    xioctl(fd, v4l::v4l2::vidioc::VIDIOC_S_CTRL, &mut c)
}

impl V4l2Camera {
    /// Open, configure and start streaming in `params.capture` mode; wait up to `timeout_ms`
    /// for the first frame.
    pub fn open(params: V4l2Params) -> Result<V4l2Camera, OpenError> {
        let (open, info) = Self::open_device(&params)?;
        wait_first_frame(&open, &params)?;
        let clock = MonotonicClock;
        let g = info.geometry;
        let mode = match params.capture {
            CaptureMode::Drain => Mode::Drain(DrainCapture {
                open: Some(open),
                drain: Drain::new(g.frame_bytes),
                last_frame_ns: clock.now_ns(),
            }),
            CaptureMode::Thread => Mode::Thread(
                ThreadCapture::start(open, thread_params(&params, g)).map_err(|e| {
                    OpenError::io(&params.device, "cannot start the capture thread", e)
                })?,
            ),
        };
        let cam = V4l2Camera {
            params,
            mode,
            info,
            clock,
            reopens: 0,
        };
        tracing::info!(camera = %cam.info, capture = cam.params.capture.config_name(), "camera streaming");
        Ok(cam)
    }

    /// Open the device, set its format, frame rate and controls, and start streaming.
    fn open_device(p: &V4l2Params) -> Result<(Open, CameraInfo), OpenError> {
        let path = &p.device;
        let dev = Device::with_path(path).map_err(|e| OpenError::io(path, "cannot open", e))?;
        let caps = dev
            .query_caps()
            .map_err(|e| OpenError::io(path, "VIDIOC_QUERYCAP failed", e))?;
        if !caps.capabilities.contains(CapFlags::VIDEO_CAPTURE)
            || !caps.capabilities.contains(CapFlags::STREAMING)
        {
            return Err(OpenError::Unsupported {
                path: path.clone(),
                what: "not a single-planar streaming capture device (multi-planar is not supported)",
            });
        }
        let geometry = set_format(&dev, p)?;
        let mut notes = Vec::new();
        let fps = set_frame_rate(&dev, p, &mut notes);
        let (exposure, gain) = set_exposure_and_gain(&dev, p, &mut notes);
        let ae = auto_exposure(p, exposure.as_ref(), &mut notes);
        let stream = MmapStream::start(dev.handle().fd(), p.buffers)
            .map_err(|(what, e)| OpenError::io(path, what, e))?;
        let info = CameraInfo {
            path: path.clone(),
            driver: caps.driver.clone(),
            card: caps.card.clone(),
            geometry,
            fps,
            buffers: stream.buffers(),
            exposure: exposure.clone(),
            gain,
            auto_exposure: ae.is_some(),
            notes,
        };
        Ok((
            Open {
                stream,
                dev,
                ae,
                exposure,
            },
            info,
        ))
    }

    /// What the device granted at the last (re)open.
    pub fn info(&self) -> &CameraInfo {
        &self.info
    }

    /// The capture mode it runs in.
    pub fn capture_mode(&self) -> CaptureMode {
        self.params.capture
    }

    /// Bytes of frame memory beyond the driver's mmap buffers: the capture thread's three
    /// copies, 0 in the drain mode.
    pub fn copy_bytes(&self) -> usize {
        match &self.mode {
            Mode::Drain(_) => 0,
            Mode::Thread(_) => 3 * self.info.geometry.frame_bytes,
        }
    }

    /// Successful reopens so far.
    pub fn reopens(&self) -> u64 {
        self.reopens
    }

    /// Whether the driver stamps buffers on CLOCK_MONOTONIC (known after the first frame).
    pub fn monotonic_timestamps(&self) -> Option<bool> {
        match &self.mode {
            Mode::Drain(d) => d.drain.monotonic_timestamps(),
            Mode::Thread(t) => t.monotonic_timestamps(),
        }
    }

    /// The exposure the auto-exposure last set \[µs\], if it runs.
    pub fn auto_exposure_us(&self) -> Option<u32> {
        match &self.mode {
            Mode::Drain(d) => d
                .open
                .as_ref()
                .and_then(|o| o.ae.as_ref())
                .map(AutoExposure::exposure_us),
            Mode::Thread(t) => t.auto_exposure_us(),
        }
    }

    /// Wait up to `timeout_ms` until a frame is ready for [`Camera::latest`]; `Ok(false)` on
    /// timeout. Not for the loop (it blocks): for checks such as `run --dry-run`.
    pub fn wait_frame(&self, timeout_ms: u32) -> Result<bool, HalError> {
        match &self.mode {
            Mode::Drain(d) => d.open.as_ref().ok_or_else(closed)?.wait_frame(timeout_ms),
            Mode::Thread(t) => Ok(t.wait_frame(timeout_ms)),
        }
    }

    /// Stop capturing (thread joined, stream off, device closed); counters are kept.
    fn close(&mut self) {
        match &mut self.mode {
            Mode::Drain(d) => {
                d.open = None;
                d.drain.reset();
            }
            Mode::Thread(t) => t.stop(),
        }
    }

    /// Capture again on a freshly opened device whose first frame is ready.
    fn restart(&mut self, open: Open) -> Result<(), HalError> {
        let now = self.clock.now_ns();
        let params = thread_params(&self.params, self.info.geometry);
        match &mut self.mode {
            Mode::Drain(d) => {
                d.open = Some(open);
                d.last_frame_ns = now;
                Ok(())
            }
            Mode::Thread(t) => t
                .restart(open, params)
                .map_err(|e| HalError::from_io(DEVICE, "cannot restart the capture thread", &e)),
        }
    }
}

/// What the capture thread needs to know from the parameters.
fn thread_params(p: &V4l2Params, geometry: Geometry) -> ThreadParams {
    ThreadParams {
        geometry,
        timeout_ns: u64::from(p.timeout_ms) * 1_000_000,
        ae_roi_top_fraction: p.ae_roi_top_fraction,
    }
}

/// Wait up to `timeout_ms` for the first frame of a just opened stream.
fn wait_first_frame(open: &Open, p: &V4l2Params) -> Result<(), OpenError> {
    match open.wait_frame(p.timeout_ms) {
        Ok(true) => Ok(()),
        Ok(false) => Err(OpenError::io(
            &p.device,
            "no frame within hardware.video_timeout_ms of starting the stream",
            io::Error::from_raw_os_error(libc::ETIMEDOUT),
        )),
        Err(e) => Err(OpenError::io(
            &p.device,
            "poll for the first frame failed",
            io::Error::from_raw_os_error(e.errno.unwrap_or(libc::EIO)),
        )),
    }
}

fn closed() -> HalError {
    HalError::new(
        FaultKind::Disconnected,
        DEVICE,
        "the stream was closed after a fault (recover() reopens it)",
    )
}

impl DrainCapture {
    /// Budget: the drain (a few ioctls) plus, when auto-exposure runs, ~600 samples and at most
    /// one VIDIOC_S_CTRL per `interval`. No allocation.
    fn latest(
        &mut self,
        p: &V4l2Params,
        g: &Geometry,
        now: u64,
    ) -> Result<Option<Frame<'_>>, HalError> {
        let newest = match self.open.as_mut() {
            Some(open) => self.drain.next(&mut open.stream.queue(now)),
            None => return Err(closed()),
        };
        let b = match newest {
            Ok(Some(b)) => b,
            Ok(None) => {
                let timeout_ns = u64::from(p.timeout_ms) * 1_000_000;
                if now.saturating_sub(self.last_frame_ns) <= timeout_ns {
                    return Ok(None);
                }
                self.drain.count_error();
                self.open = None;
                self.drain.reset();
                return Err(HalError::new(
                    FaultKind::Timeout,
                    DEVICE,
                    "no frame within hardware.video_timeout_ms",
                ));
            }
            Err(e) => {
                self.open = None;
                self.drain.reset();
                return Err(e);
            }
        };
        self.last_frame_ns = now;
        let Some(open) = self.open.as_mut() else {
            return Err(closed());
        };
        let data = open.stream.data(b.index, b.bytesused as usize);
        let frame = frame_of(g, data, u64::from(b.sequence), b.timestamp_ns)?;
        Open::auto_expose(
            &mut open.ae,
            open.exposure.as_ref(),
            open.dev.handle().fd(),
            &frame,
            p.ae_roi_top_fraction,
            now,
        );
        Ok(Some(frame))
    }
}

impl Camera for V4l2Camera {
    /// Drain mode: see `DrainCapture::latest` (a few ioctls, ~10–40 µs). Thread mode: one
    /// atomic swap of the triple buffer (well under a microsecond). No allocation in either.
    fn latest(&mut self) -> Result<Option<Frame<'_>>, HalError> {
        let g = self.info.geometry;
        match &mut self.mode {
            Mode::Drain(d) => {
                let now = self.clock.now_ns();
                d.latest(&self.params, &g, now)
            }
            Mode::Thread(t) => t.latest(&g),
        }
    }

    fn stats(&self) -> CaptureStats {
        match &self.mode {
            Mode::Drain(d) => d.drain.stats(),
            Mode::Thread(t) => t.stats(),
        }
    }

    /// Reopen with the same parameters, up to `reopen_attempts` times, 200 ms·attempt apart.
    fn recover(&mut self) -> Result<(), HalError> {
        self.close();
        let mut last = closed();
        for attempt in 1..=self.params.reopen_attempts {
            std::thread::sleep(std::time::Duration::from_millis(200 * u64::from(attempt)));
            let opened = Self::open_device(&self.params).and_then(|(open, info)| {
                if info.geometry != self.info.geometry {
                    return Ok(Err(HalError::new(
                        FaultKind::BadData,
                        DEVICE,
                        "the reopened camera grants another format",
                    )));
                }
                wait_first_frame(&open, &self.params)?;
                Ok(Ok((open, info)))
            });
            match opened {
                Ok(Ok((open, info))) => {
                    self.info = info;
                    self.restart(open)?;
                    self.reopens += 1;
                    tracing::warn!(attempt, "camera reopened");
                    return Ok(());
                }
                Ok(Err(final_error)) => return Err(final_error),
                Err(e) => {
                    tracing::warn!(attempt, error = %e, "camera reopen failed");
                    last = e.to_hal();
                }
            }
        }
        Err(last)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_device_is_a_clear_open_error() {
        let p = V4l2Params {
            device: PathBuf::from("/nonexistent/video9"),
            width: 640,
            height: 480,
            fps: 30,
            format: PixelFormat::Yuyv,
            buffers: 4,
            timeout_ms: 100,
            reopen_attempts: 0,
            exposure_us: 0,
            analogue_gain: 0,
            auto_exposure: None,
            ae_roi_top_fraction: 0.5,
            capture: CaptureMode::Drain,
        };
        let e = V4l2Camera::open(p).err().expect("must fail");
        assert!(
            e.to_string()
                .starts_with("/nonexistent/video9: cannot open"),
            "{e}"
        );
        assert_eq!(e.to_hal().kind, FaultKind::Disconnected);
    }
}
