//! The composition seam: the one place where a [`Config`] and a world's devices become the
//! running loop.
//!
//! A world (the robot, the simulator, the pipe bridge, a replayed log, the capture benchmark)
//! brings a camera, a drive, a clock and how it keeps time ([`World`]). Perception comes from
//! [`perception`], keyed by [`PerceptionSource`]; control from [`control`], keyed by
//! `[control] mode`. [`assemble`] is the only caller of [`Executor::new`] outside the
//! executor's own tests, so a new perception mode is one module, one [`PerceptionSource`] value
//! and one arm in [`perception`], and a new robot is one world handing its devices to
//! [`assemble`].

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use crate::config::Config;
use crate::control::Controller;
use crate::executor::{Executor, Observer, Perceive, WatchdogMode};
use crate::hal::{Camera, Clock, Drive, Frame, PixelFormat};
use crate::lane::{Adaptation, LaneEstimate};
use crate::sim::oracle::OracleStage;
use crate::tuning::Retune;
use crate::view::{Live, Tap, TapObserver};
use crate::vision::{Pipeline, VisionError};

/// Size and pixel format of the frames a world delivers: what the vision pipeline is built for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameShape {
    pub width: u32,
    pub height: u32,
    pub format: PixelFormat,
}

impl FrameShape {
    /// The configured camera's frames (`[camera]` size and pixel format).
    pub fn of_camera(config: &Config) -> FrameShape {
        let c = &config.camera;
        FrameShape {
            width: c.width,
            height: c.height,
            format: c.pixel_format,
        }
    }
}

/// Where the lane estimate comes from (`ducklane sim --perception`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Perception {
    /// The vision pipeline on the camera's frames (what every score means).
    Vision,
    /// Ground truth from the simulator (tests and controller tuning only; no frames rendered).
    Oracle,
    /// Nothing is ever found: the capture benchmark measures the camera alone.
    Blind,
}

/// The perception stage the loop runs (boxed: both are large and built once per run).
pub enum PerceptionStage {
    Vision(Box<Pipeline>),
    Oracle(Box<OracleStage>),
    Blind,
}

impl PerceptionStage {
    /// The vision pipeline, when this stage is one.
    pub fn pipeline(&self) -> Option<&Pipeline> {
        match self {
            PerceptionStage::Vision(p) => Some(p),
            _ => None,
        }
    }
}

impl Perceive for PerceptionStage {
    fn perceive(&mut self, frame: &Frame<'_>, now_ns: u64) -> LaneEstimate {
        match self {
            PerceptionStage::Vision(p) => p.perceive(frame, now_ns),
            PerceptionStage::Oracle(o) => o.perceive(frame, now_ns),
            PerceptionStage::Blind => {
                LaneEstimate::nothing_found(frame.sequence, frame.timestamp_ns, now_ns)
            }
        }
    }

    fn retune(&mut self, change: &mut Retune) {
        if let PerceptionStage::Vision(p) = self {
            p.retune(change);
        }
    }

    fn adaptation(&self) -> Option<Adaptation> {
        self.pipeline().and_then(Perceive::adaptation)
    }
}

/// The perception stage with the live view's tap after it (when a view watches).
pub struct Viewed {
    pub stage: PerceptionStage,
    tap: Option<Arc<Tap>>,
}

impl Perceive for Viewed {
    fn perceive(&mut self, frame: &Frame<'_>, now_ns: u64) -> LaneEstimate {
        let estimate = self.stage.perceive(frame, now_ns);
        if let Some(tap) = &self.tap {
            tap.offer_frame(frame, now_ns, self.stage.pipeline(), &estimate);
        }
        estimate
    }

    fn retune(&mut self, change: &mut Retune) {
        self.stage.retune(change);
    }

    fn adaptation(&self) -> Option<Adaptation> {
        self.stage.adaptation()
    }
}

/// A [`Perception`] with what building it needs: the frames' shape for vision, the simulated
/// world for the oracle.
pub enum PerceptionSource<'a> {
    Vision(FrameShape),
    Oracle(&'a crate::sim::world::SimWorld),
    Blind,
}

/// The perception factory: the stage for `source`.
pub fn perception(
    config: &Config,
    source: PerceptionSource<'_>,
) -> Result<PerceptionStage, VisionError> {
    Ok(match source {
        PerceptionSource::Vision(s) => PerceptionStage::Vision(Box::new(Pipeline::for_frame(
            config, s.width, s.height, s.format,
        )?)),
        PerceptionSource::Oracle(world) => PerceptionStage::Oracle(Box::new(OracleStage::new(
            world,
            config.control.lookahead_m,
        ))),
        PerceptionSource::Blind => PerceptionStage::Blind,
    })
}

/// The control factory: the controller of `[control] mode` (each mode is an arm of
/// [`Controller`]).
pub fn control(config: &Config) -> Controller {
    Controller::new(config)
}

/// How a world keeps time, which decides whether a wall-clock watchdog guards the loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pace {
    /// Real time on the wall clock (the robot): the watchdog of `[executor] watchdog_periods`
    /// watches.
    Wall,
    /// Virtual time or a stream's timestamps (the simulator, the pipe bridge, replay): the
    /// other side sets the pace, so a slow one is not a stalled loop.
    External,
}

/// What a world hands the loop.
pub struct World<Cam, Drv, Clk> {
    pub camera: Cam,
    pub drive: Drv,
    pub clock: Clk,
    pub pace: Pace,
    /// A stop flag the world sets to end the run (the simulator, when the robot left its lane).
    pub stop: Option<Arc<AtomicBool>>,
}

impl<Cam, Drv, Clk> World<Cam, Drv, Clk> {
    /// A world whose other side sets the pace ([`Pace::External`]) and that ends the run only
    /// through its stream (the pipe bridge, replay).
    pub fn external(camera: Cam, drive: Drv, clock: Clk) -> Self {
        World {
            camera,
            drive,
            clock,
            pace: Pace::External,
            stop: None,
        }
    }
}

/// The loop every world runs: the world's observer first, then the live view's.
pub type Loop<Cam, Drv, Clk, Obs> =
    Executor<Cam, Drv, Clk, Viewed, Controller, (Obs, Option<TapObserver>)>;

/// The running loop: the world's devices, the perception stage, the controller of the config,
/// the observer (the recorder, the LEDs, the simulator's metrics) and, when a view watches
/// ([`Live`]), its tap, its tuning changes, its hold and its stop.
pub fn assemble<Cam: Camera, Drv: Drive, Clk: Clock, Obs: Observer>(
    config: &Config,
    world: World<Cam, Drv, Clk>,
    perceive: PerceptionStage,
    observer: Obs,
    live: Live,
) -> Loop<Cam, Drv, Clk, Obs> {
    let shape = perceive.pipeline().map(Pipeline::frame_shape);
    let perceive = Viewed {
        stage: perceive,
        tap: live.tap.clone(),
    };
    let ex = Executor::new(
        config,
        world.camera,
        world.drive,
        world.clock,
        perceive,
        control(config),
    );
    if let (Some(tap), Some(shape)) = (&live.tap, shape) {
        let camera = config.camera_projection(shape.width, shape.height);
        tap.prepare(
            shape,
            ex.perception().stage.pipeline(),
            ex.snapshot(),
            camera,
        );
    }
    let ex = match live.tuning {
        Some(exchange) => ex.with_tuning(exchange),
        None => ex,
    };
    let ex = match live.hold {
        Some(hold) => ex.with_hold(hold),
        None => ex,
    };
    let ex = match world.pace {
        Pace::Wall => ex,
        Pace::External => ex.with_watchdog(WatchdogMode::Off),
    };
    let ex = match world.stop.or(live.stop) {
        Some(flag) => ex.with_stop_flag(flag),
        None => ex,
    };
    ex.with_observer((observer, live.tap.map(TapObserver)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_source_builds_its_stage() {
        let c = Config::default();
        let shape = FrameShape::of_camera(&c);
        assert!(matches!(
            perception(&c, PerceptionSource::Vision(shape)),
            Ok(PerceptionStage::Vision(_))
        ));
        assert!(matches!(
            perception(&c, PerceptionSource::Blind),
            Ok(PerceptionStage::Blind)
        ));
    }

    #[test]
    fn blind_perception_stamps_the_frame_and_finds_nothing() {
        let px = [0u8; 12];
        let frame = Frame::new(&px, 2, 2, 6, PixelFormat::Rgb24, 7, 1_000).expect("a 2x2 frame");
        let e = PerceptionStage::Blind.perceive(&frame, 4_000);
        assert_eq!((e.frame_seq, e.frame_age_ns), (7, 3_000));
        assert!(!e.found.any());
    }
}
