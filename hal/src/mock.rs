//! Mocks for tests: a camera that plays a script of frame arrivals and faults on a virtual clock,
//! and a drive that records every command. Both are allocation-free once built, so the
//! no-allocation tests can run the real loop against them.

use std::sync::{Arc, Mutex};

use crate::{
    CaptureStats, Clock, Drive, DriveStats, EmergencyStop, FaultKind, Frame, HalError, ManualClock,
    PixelFormat, WheelDuty,
};

/// An image the mock owns; [`ScriptedCamera`] lends it out as a [`Frame`].
#[derive(Clone, Debug)]
pub struct OwnedImage {
    pub data: Vec<u8>,
    pub width: u32,
    pub height: u32,
    pub format: PixelFormat,
}

impl OwnedImage {
    /// A tightly packed image (stride = row length) filled with `fill`.
    pub fn filled(width: u32, height: u32, format: PixelFormat, fill: u8) -> Self {
        let len = format.min_stride(width) * height as usize;
        OwnedImage {
            data: vec![fill; len],
            width,
            height,
            format,
        }
    }
}

/// One thing that happens to the scripted camera at a given virtual time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraEvent {
    /// Image `index` finishes capture; its timestamp is the event time.
    Frame { index: usize },
    /// The next `latest()` call at or after this time fails with this fault.
    Fault(FaultKind),
}

/// A camera driven by a script of `(time_ns, event)` in time order, read against a shared
/// [`ManualClock`]. `latest()` consumes every event up to "now": of the frames among them, only
/// the newest is returned and the others are counted as dropped, exactly as a V4L2 drain would.
#[derive(Debug)]
pub struct ScriptedCamera {
    images: Vec<OwnedImage>,
    script: Vec<(u64, CameraEvent)>,
    next_event: usize,
    clock: ManualClock,
    stats: CaptureStats,
    sequence: u64,
    /// How many more times `recover` succeeds.
    recoveries_left: u32,
    /// How many times `recover` was called.
    pub recover_calls: u32,
}

impl ScriptedCamera {
    /// A camera over `images`; the script starts empty.
    pub fn new(images: Vec<OwnedImage>, clock: ManualClock) -> Self {
        ScriptedCamera {
            images,
            script: Vec::new(),
            next_event: 0,
            clock,
            stats: CaptureStats::default(),
            sequence: 0,
            recoveries_left: 0,
            recover_calls: 0,
        }
    }

    /// Let `recover` succeed `n` times (after a scripted fault), as a reopened camera would.
    pub fn recoverable(mut self, n: u32) -> Self {
        self.recoveries_left = n;
        self
    }

    /// Frames cycling through the images every `period_ns`, starting at `start_ns`, `count` of them.
    pub fn periodic(mut self, start_ns: u64, period_ns: u64, count: usize) -> Self {
        for i in 0..count {
            let index = i % self.images.len();
            self.script.push((
                start_ns + i as u64 * period_ns,
                CameraEvent::Frame { index },
            ));
        }
        self
    }

    /// Add one event; events must be added in time order.
    pub fn at(mut self, time_ns: u64, event: CameraEvent) -> Self {
        assert!(
            self.script.last().is_none_or(|&(t, _)| t <= time_ns),
            "script events must be in time order"
        );
        if let CameraEvent::Frame { index } = event {
            assert!(index < self.images.len(), "no image {index}");
        }
        self.script.push((time_ns, event));
        self
    }

    /// Events not yet consumed.
    pub fn remaining(&self) -> usize {
        self.script.len() - self.next_event
    }
}

impl crate::Camera for ScriptedCamera {
    fn latest(&mut self) -> Result<Option<Frame<'_>>, HalError> {
        let now = self.clock.now_ns();
        let mut newest: Option<(u64, usize)> = None;
        while let Some(&(t, event)) = self.script.get(self.next_event) {
            if t > now {
                break;
            }
            self.next_event += 1;
            match event {
                CameraEvent::Frame { index } => {
                    self.sequence += 1;
                    if newest.is_some() {
                        self.stats.dropped += 1;
                    }
                    newest = Some((t, index));
                }
                CameraEvent::Fault(kind) => {
                    // The end of a stream is how a log ends, not a fault of the camera.
                    if kind != FaultKind::EndOfStream {
                        self.stats.errors += 1;
                    }
                    return Err(HalError::new(kind, "scripted camera", "scripted fault"));
                }
            }
        }
        let Some((t, index)) = newest else {
            return Ok(None);
        };
        self.stats.delivered += 1;
        let img = &self.images[index];
        let frame = Frame::new(
            &img.data,
            img.width,
            img.height,
            img.format.min_stride(img.width),
            img.format,
            self.sequence,
            t,
        )
        .map_err(|_| {
            HalError::new(
                FaultKind::BadData,
                "scripted camera",
                "image is not a frame",
            )
        })?;
        Ok(Some(frame))
    }

    fn stats(&self) -> CaptureStats {
        self.stats
    }

    fn recover(&mut self) -> Result<(), HalError> {
        self.recover_calls += 1;
        if self.recoveries_left == 0 {
            return Err(HalError::new(
                FaultKind::Disconnected,
                "scripted camera",
                "no recovery scripted",
            ));
        }
        self.recoveries_left -= 1;
        Ok(())
    }
}

/// What [`RecordingDrive`] saw, in order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DriveEvent {
    Set(WheelDuty),
    Stop,
    /// A stop through the [`EmergencyStop`] handle (watchdog, signal, panic hook).
    EmergencyStop,
}

/// The shared log of a [`RecordingDrive`], readable by the test after the loop has ended.
#[derive(Debug)]
pub struct DriveLog {
    /// Preallocated; once full, further events are counted in `overflow` instead of stored,
    /// so recording never allocates inside the loop.
    pub events: Vec<DriveEvent>,
    pub overflow: u64,
}

impl DriveLog {
    fn push(&mut self, e: DriveEvent) {
        if self.events.len() < self.events.capacity() {
            self.events.push(e);
        } else {
            self.overflow += 1;
        }
    }

    /// The last command the wheels received, as a duty (a stop is `WheelDuty::STOP`).
    pub fn last_duty(&self) -> Option<WheelDuty> {
        self.events.last().map(|e| match e {
            DriveEvent::Set(d) => *d,
            DriveEvent::Stop | DriveEvent::EmergencyStop => WheelDuty::STOP,
        })
    }
}

/// A drive that records every command, and can be told to fail.
#[derive(Debug, Clone)]
pub struct RecordingDrive {
    log: Arc<Mutex<DriveLog>>,
    /// `set` fails with this fault once this many commands have succeeded.
    fail_after: Option<(usize, FaultKind)>,
    accepted: usize,
    failed: u64,
}

impl RecordingDrive {
    /// Room for `capacity` events before further ones are only counted.
    pub fn new(capacity: usize) -> Self {
        RecordingDrive {
            log: Arc::new(Mutex::new(DriveLog {
                events: Vec::with_capacity(capacity),
                overflow: 0,
            })),
            fail_after: None,
            accepted: 0,
            failed: 0,
        }
    }

    /// Make `set` fail with `kind` after `n` successful commands (stop still succeeds).
    pub fn failing_after(mut self, n: usize, kind: FaultKind) -> Self {
        self.fail_after = Some((n, kind));
        self
    }

    /// The shared log (clone it before handing the drive to the loop).
    pub fn log(&self) -> Arc<Mutex<DriveLog>> {
        Arc::clone(&self.log)
    }

    fn record(&self, e: DriveEvent) {
        // A poisoned lock means a test thread panicked while holding it; keep recording anyway.
        let mut log = self.log.lock().unwrap_or_else(|p| p.into_inner());
        log.push(e);
    }
}

impl Drive for RecordingDrive {
    fn set(&mut self, duty: WheelDuty) -> Result<(), HalError> {
        if let Some((n, kind)) = self.fail_after
            && self.accepted >= n
        {
            self.failed += 1;
            return Err(HalError::new(kind, "recording drive", "injected fault"));
        }
        self.accepted += 1;
        self.record(DriveEvent::Set(duty));
        Ok(())
    }

    fn stop(&mut self) -> Result<(), HalError> {
        self.record(DriveEvent::Stop);
        Ok(())
    }

    fn emergency_stop(&self) -> Arc<dyn EmergencyStop> {
        Arc::new(RecordingStop(Arc::clone(&self.log)))
    }

    /// Injected faults count as I/O errors; the mock never retries.
    fn stats(&self) -> DriveStats {
        DriveStats {
            io_errors: self.failed,
            retries: 0,
        }
    }
}

struct RecordingStop(Arc<Mutex<DriveLog>>);

impl EmergencyStop for RecordingStop {
    fn stop_now(&self) {
        let mut log = self.0.lock().unwrap_or_else(|p| p.into_inner());
        log.push(DriveEvent::EmergencyStop);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Camera;

    fn images() -> Vec<OwnedImage> {
        (0..3)
            .map(|i| OwnedImage::filled(4, 2, PixelFormat::Grey, i as u8))
            .collect()
    }

    #[test]
    fn burst_of_three_yields_only_the_newest_and_counts_two_dropped() {
        let clock = ManualClock::new(0);
        let mut cam = ScriptedCamera::new(images(), clock.clone())
            .at(10, CameraEvent::Frame { index: 0 })
            .at(11, CameraEvent::Frame { index: 1 })
            .at(12, CameraEvent::Frame { index: 2 });
        assert!(
            cam.latest().unwrap().is_none(),
            "nothing has arrived at t=0"
        );
        clock.advance_to_ns(20);
        let f = cam.latest().unwrap().expect("a frame");
        assert_eq!(f.row(0)[0], 2, "the newest image wins");
        assert_eq!(f.timestamp_ns, 12);
        assert_eq!(f.sequence, 3);
        assert!(
            cam.latest().unwrap().is_none(),
            "a frame is never returned twice"
        );
        assert_eq!(
            cam.stats(),
            CaptureStats {
                dropped: 2,
                sequence_gaps: 0,
                delivered: 1,
                errors: 0,
            }
        );
    }

    #[test]
    fn scripted_fault_is_returned_once_at_its_time() {
        let clock = ManualClock::new(0);
        let mut cam = ScriptedCamera::new(images(), clock.clone())
            .at(5, CameraEvent::Fault(FaultKind::Disconnected))
            .at(6, CameraEvent::Frame { index: 1 });
        clock.advance_to_ns(5);
        let err = cam.latest().unwrap_err();
        assert_eq!(err.kind, FaultKind::Disconnected);
        assert_eq!(cam.stats().errors, 1, "the fault is counted");
        clock.advance_to_ns(6);
        assert!(cam.latest().unwrap().is_some());
        assert_eq!(cam.remaining(), 0);
        assert_eq!(cam.stats().errors, 1, "a recovered camera adds no error");
    }

    #[test]
    fn periodic_script_cycles_images() {
        let clock = ManualClock::new(0);
        let mut cam = ScriptedCamera::new(images(), clock.clone()).periodic(0, 100, 5);
        let mut seen = Vec::new();
        for step in 0..5 {
            clock.advance_to_ns(step * 100);
            seen.push(cam.latest().unwrap().unwrap().row(0)[0]);
        }
        assert_eq!(seen, [0, 1, 2, 0, 1]);
    }

    #[test]
    fn recording_drive_logs_commands_stops_and_emergency_stops() {
        let mut drive = RecordingDrive::new(8);
        let log = drive.log();
        let estop = drive.emergency_stop();
        drive.set(WheelDuty::new(0.5, 0.25)).unwrap();
        drive.stop().unwrap();
        estop.stop_now();
        let log = log.lock().unwrap();
        assert_eq!(
            log.events,
            [
                DriveEvent::Set(WheelDuty::new(0.5, 0.25)),
                DriveEvent::Stop,
                DriveEvent::EmergencyStop
            ]
        );
        assert_eq!(log.last_duty(), Some(WheelDuty::STOP));
    }

    #[test]
    fn recording_drive_counts_overflow_instead_of_growing() {
        let mut drive = RecordingDrive::new(2);
        let log = drive.log();
        for _ in 0..5 {
            drive.set(WheelDuty::STOP).unwrap();
        }
        let log = log.lock().unwrap();
        assert_eq!(log.events.len(), 2);
        assert_eq!(log.events.capacity(), 2);
        assert_eq!(log.overflow, 3);
    }

    #[test]
    fn injected_drive_fault_after_n_commands() {
        let mut drive = RecordingDrive::new(8).failing_after(2, FaultKind::Io);
        assert!(drive.set(WheelDuty::STOP).is_ok());
        assert!(drive.set(WheelDuty::STOP).is_ok());
        assert_eq!(drive.set(WheelDuty::STOP).unwrap_err().kind, FaultKind::Io);
        assert!(drive.stop().is_ok(), "stop always gets through");
        assert_eq!(drive.stats().io_errors, 1);
    }

    #[test]
    fn wheel_duty_clamps_and_turns_nan_into_stop() {
        let d = WheelDuty::new(2.0, f32::NAN);
        assert_eq!(d, WheelDuty::new(1.0, 0.0));
        assert_eq!(WheelDuty::new(-3.0, 0.5).left, -1.0);
    }

    #[test]
    fn frame_validation_rejects_bad_geometry() {
        let buf = [0u8; 24];
        use crate::FrameError::*;
        assert!(matches!(
            Frame::new(&buf, 0, 2, 4, PixelFormat::Grey, 0, 0),
            Err(Empty { .. })
        ));
        assert!(matches!(
            Frame::new(&buf, 3, 2, 6, PixelFormat::BayerRggb8, 0, 0),
            Err(OddSize { .. })
        ));
        assert!(matches!(
            Frame::new(&buf, 4, 2, 7, PixelFormat::Yuyv, 0, 0),
            Err(StrideTooSmall { .. })
        ));
        assert!(matches!(
            Frame::new(&buf, 4, 4, 8, PixelFormat::Yuyv, 0, 0),
            Err(TooShort { need: 32, .. })
        ));
        // Padding after the last row is not required.
        let f = Frame::new(&buf[..21], 3, 2, 12, PixelFormat::Rgb24, 0, 0).unwrap();
        assert_eq!(f.row(1).len(), 9);
    }

    #[test]
    fn fourcc_and_config_names_round_trip() {
        for f in PixelFormat::ALL {
            assert_eq!(PixelFormat::from_fourcc(f.fourcc()), Some(f));
            assert_eq!(PixelFormat::from_config_name(f.config_name()), Some(f));
        }
        assert_eq!(PixelFormat::from_fourcc(*b"MJPG"), None);
    }
}
