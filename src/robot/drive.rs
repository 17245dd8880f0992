//! `ducklane run` on the robot: the devices brought up from the config, the executor with the
//! vision pipeline and the controller, until a stop signal, a fault or the watchdog.

use std::path::Path;
use std::time::Duration;

use anyhow::{Context, Result};

use super::bring_up;
use crate::compose::{self, FrameShape, Pace, PerceptionSource, World};
use crate::config::Config;
use crate::executor::{CycleRecord, Observer, RunLimits, StopReason, write_json_report};
use crate::hal::MonotonicClock;
use crate::hal::leds::{LedWorker, Status};
use crate::record::RecordingObserver;

/// How often the LED thread looks at the status, and for how many looks a new one must hold
/// before it is shown (0.3 s).
const LED_POLL: Duration = Duration::from_millis(50);
const LED_HOLD: u32 = 6;

/// Publishes the loop's state to the LED thread (driving / searching: one atomic store; the
/// thread writes the bus) and records the cycles when asked.
struct RobotObserver {
    leds: LedWorker,
    recorder: Option<RecordingObserver>,
}

impl Observer for RobotObserver {
    fn on_cycle(&mut self, r: &CycleRecord<'_>) {
        self.recorder.on_cycle(r);
        if let Some(e) = &r.input.estimate {
            self.leds.publish(if e.found.any() {
                Status::Driving
            } else {
                Status::Searching
            });
        }
    }
}

/// Drive until stopped; returns the process exit code.
pub fn drive(
    c: &Config,
    report: Option<&Path>,
    recorder: Option<RecordingObserver>,
    live: crate::view::Live,
) -> Result<i32> {
    let robot = bring_up(c)?;
    for line in &robot.report {
        println!("{line}");
    }
    let perceive = compose::perception(c, PerceptionSource::Vision(FrameShape::of_camera(c)))
        .context("vision pipeline for the camera's frames")?;
    let observer = RobotObserver {
        leds: LedWorker::start(robot.leds, LED_POLL, LED_HOLD).context("the LED thread")?,
        recorder,
    };
    // The encoders count on their own thread for as long as this binding lives.
    let _encoders = robot.encoders;
    let world = World {
        camera: robot.camera,
        drive: robot.drive,
        clock: MonotonicClock,
        pace: Pace::Wall,
        stop: None,
    };
    let mut ex = compose::assemble(c, world, perceive, observer, live);
    let _handlers = ex
        .install_process_handlers()
        .context("installing the stop-signal handlers")?;
    let r = ex.run(RunLimits::forever());
    let (observer, _) = ex.into_observer();
    observer.leds.finish(match r.reason {
        StopReason::Fault { .. } | StopReason::Watchdog => Status::Fault,
        _ => Status::Off,
    });
    print!("{}", r.to_text());
    if let Some(path) = report {
        write_json_report(&r, path)?;
    }
    if let Some(rec) = observer.recorder {
        let stats = rec.into_recorder().finish().context("finishing the log")?;
        println!("{stats}");
    }
    Ok(r.exit_code)
}
