//! `ducklane run` on the robot: the devices brought up from the config, the executor with the
//! vision pipeline and the controller, until SIGINT/SIGTERM, a fault or the watchdog.

use std::path::Path;

use anyhow::{Context, Result};

use super::bring_up;
use crate::config::Config;
use crate::control::Controller;
use crate::executor::{CycleRecord, Executor, Observer, RunLimits, StopReason, write_json_report};
use crate::hal::MonotonicClock;
use crate::hal::i2c::LinuxI2c;
use crate::hal::leds::HutLeds;
use crate::hal::leds::{Status, StatusLights};
use crate::record::RecordingObserver;
use crate::vision::Pipeline;

/// Shows the loop's state on the HUT's LEDs (driving / searching) and records the cycles when
/// asked. An LED write happens only when the status changes: a few bytes on the bus, no
/// allocation.
struct RobotObserver {
    leds: HutLeds<LinuxI2c>,
    recorder: Option<RecordingObserver>,
}

impl Observer for RobotObserver {
    fn on_cycle(&mut self, r: &CycleRecord<'_>) {
        self.recorder.on_cycle(r);
        if let Some(e) = &r.input.estimate {
            let status = if e.found.any() {
                Status::Driving
            } else {
                Status::Searching
            };
            // The LEDs are a courtesy: a failed write must not stop the robot.
            let _ = self.leds.show(status);
        }
    }
}

/// Drive until stopped; returns the process exit code.
pub fn drive(
    c: &Config,
    report: Option<&Path>,
    recorder: Option<RecordingObserver>,
) -> Result<i32> {
    let robot = bring_up(c)?;
    for line in &robot.report {
        println!("{line}");
    }
    let pipeline = Pipeline::new(c).context("vision pipeline for the camera's frames")?;
    let observer = RobotObserver {
        leds: robot.leds,
        recorder,
    };
    // The encoders count on their own thread for as long as this binding lives.
    let _encoders = robot.encoders;
    let mut ex = Executor::new(
        c,
        robot.camera,
        robot.drive,
        MonotonicClock,
        pipeline,
        Controller::new(c),
    )
    .with_observer(observer);
    let _handlers = ex
        .install_process_handlers()
        .context("installing the SIGINT/SIGTERM handlers")?;
    let r = ex.run(RunLimits::forever());
    let mut observer = ex.into_observer();
    let _ = observer.leds.show(match r.reason {
        StopReason::Fault { .. } | StopReason::Watchdog => Status::Fault,
        _ => Status::Off,
    });
    print!("{}", r.to_text());
    if let Some(path) = report {
        write_json_report(&r, path)?;
    }
    if let Some(rec) = observer.recorder {
        let stats = rec.into_recorder().finish().context("finishing the log")?;
        println!(
            "log: {} records written, {} dropped (writer behind)",
            stats.records_written, stats.records_dropped
        );
    }
    Ok(r.exit_code)
}
