//! # The executor: the one loop Camera → perception → control → Drive
//!
//! ```text
//!  release k ──sleep_until──▶ capture ──▶ perceive ──▶ decide ──▶ actuate ──▶ observe ──▶ release k+1
//!  (origin + k·period)        latest()    (new frame   (always,     set()      (recorder,
//!                             or None      only)        may coast)             no-op default)
//! ```
//!
//! One [`Executor`] owns the world's [`Camera`], [`Drive`] and [`Clock`] and the two stages
//! behind the small traits [`Perceive`] and [`Decide`]; the integrator implements them for the
//! vision pipeline and the controller. It runs the same against the robot, the simulator, a
//! replayed log and the test mocks, because everything it touches is a trait chosen at start-up.
//!
//! ## Schedule
//! Absolute release times `origin + k·period` from `executor.rate_hz` ([`schedule`]): on the
//! robot [`MonotonicClock`](ducklane_hal::MonotonicClock) sleeps with
//! `clock_nanosleep(TIMER_ABSTIME)`, in simulation the world's clock advances virtual time to the
//! release. A cycle that ends after the next release is a deadline miss; the periods already
//! begun are skipped, never run back to back ("no catch-up burst"). The compute budget
//! (`executor.compute_budget_ms`, capture start to actuation end) is monitored separately: a
//! cycle can be over budget and still on time.
//!
//! ## Latest frame wins
//! [`Camera::latest`] already returns only the newest complete frame, counting the ones it
//! dropped; the executor perceives each frame it gets exactly once, counts cycles with no new
//! frame, and then asks the controller anyway with `estimate: None` so it can coast on its
//! prediction. The age of the newest frame (now − capture timestamp) is measured every cycle at
//! control time and handed to the controller. The capture itself is the camera's concern: the
//! trait demands that `latest` never blocks. The V4L2 camera either drains its queue at the
//! tick (the default) or takes the newest copy a capture thread published through a triple
//! buffer (`camera.capture`); `ducklane_hal::v4l2` has the measurement behind the default. A
//! camera that nevertheless blocks is caught by the watchdog.
//!
//! ## Monitoring without allocation
//! [`Monitor`] holds fixed-size histograms ([`histogram`]) of every stage, the compute time,
//! the frame age and the period jitter (wake-up − release), and the counters. It is `Copy`; after
//! each cycle the loop copies it into a mutex-protected slot with `try_lock`, skipping the copy
//! when the reporter happens to hold the lock, so the loop never waits for a reader. The reporter
//! thread logs [`Monitor::one_line`] every `executor.report_interval_s`; [`RunReport`] is the full
//! report at exit, as text or JSON.
//!
//! ## Safety ([`safety`])
//! * Watchdog thread (wall clock, see [`safety`] for why): no completed cycle for
//!   `watchdog_periods` periods → [`EmergencyStop::stop_now`], then exit with
//!   [`exit::WATCHDOG`](crate::exit::WATCHDOG) through an injectable [`ExitAction`].
//! * SIGINT/SIGTERM set the stop flag ([`Executor::install_process_handlers`]); the loop ends at
//!   the next cycle, stops the wheels and returns its report (exit 0).
//! * A panic anywhere: the panic hook stops the wheels first, then reports, then exits with
//!   [`exit::PANIC`](crate::exit::PANIC).
//! * A camera or drive [`HalError`] stops the wheels and ends the run with
//!   [`StopReason::Fault`] ([`exit::HARDWARE`](crate::exit::HARDWARE)); retries and reopening
//!   belong to the drivers. A camera's `EndOfStream` (a replayed log ended) is a normal end.
//!
//! Every way out of [`Executor::run`] ends with [`Drive::stop`] (falling back to the emergency
//! stop if that fails), so the last command the motors received is stop.

pub mod alloc_guard;
pub mod histogram;
pub mod monitor;
pub mod realtime;
mod report;
pub mod safety;
pub mod schedule;
#[cfg(test)]
mod tests;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use ducklane_hal::{Camera, Clock, Drive, EmergencyStop, FaultKind, Frame, HalError, WheelDuty};

use crate::config::{Config, ExecutorConfig};
use crate::lane::{Adaptation, LaneEstimate};
use crate::tuning::{Retune, TuningExchange};

pub use monitor::{Counters, Monitor, StageTimes};
pub use realtime::RealtimeStatus;
pub use report::{RunReport, write_json_report};
pub use safety::{ExitAction, PanicHookGuard, SignalGuard, SnapshotSlot, process_exit};
use safety::{Heartbeat, Helper};
use schedule::Schedule;

/// Perception: one frame in, one lane estimate out. Implemented by the vision pipeline.
///
/// Budget: most of `executor.compute_budget_ms`. Must not allocate or block; buffers are the
/// implementor's, sized at start-up. A frame in which nothing is found is an estimate with
/// `found.any() == false`, not an error.
pub trait Perceive {
    fn perceive(&mut self, frame: &Frame<'_>, now_ns: u64) -> LaneEstimate;

    /// Take a live-tuning change before this cycle's frame ([`crate::tuning`]): field stores
    /// and swaps only. The default ignores it.
    fn retune(&mut self, change: &mut Retune) {
        let _ = change;
    }

    /// What this perception has learned of the camera and the road so far, if it learns any
    /// (the vision pipeline does). Read once, at the end of a run.
    fn adaptation(&self) -> Option<Adaptation> {
        None
    }
}

impl<F: FnMut(&Frame<'_>, u64) -> LaneEstimate> Perceive for F {
    fn perceive(&mut self, frame: &Frame<'_>, now_ns: u64) -> LaneEstimate {
        self(frame, now_ns)
    }
}

/// What the controller is told every cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlInput {
    /// The estimate from this cycle's new frame; `None` when no new frame arrived, so the
    /// controller may coast on its prediction.
    pub estimate: Option<LaneEstimate>,
    /// Loop-clock time when control runs \[ns\].
    pub now_ns: u64,
    /// Age of the newest frame ever received at `now_ns` \[ns\]; `None` before the first frame.
    pub frame_age_ns: Option<u64>,
    /// The loop period \[ns\].
    pub period_ns: u64,
}

/// Control: decide the wheel duties. Implemented by the controller. Called every cycle, with or
/// without a new estimate. Budget: a few microseconds; must not allocate or block.
pub trait Decide {
    fn decide(&mut self, input: &ControlInput) -> WheelDuty;

    /// Take a live-tuning change ([`crate::tuning`]); the default ignores it.
    fn retune(&mut self, change: &mut Retune) {
        let _ = change;
    }

    /// Start afresh, forgetting the past (the wheels were held stopped meanwhile). No
    /// allocation. The default keeps the state.
    fn restart(&mut self) {}
}

impl<F: FnMut(&ControlInput) -> WheelDuty> Decide for F {
    fn decide(&mut self, input: &ControlInput) -> WheelDuty {
        self(input)
    }
}

/// One completed cycle, as the observer sees it.
#[derive(Clone, Copy, Debug)]
pub struct CycleRecord<'a> {
    /// Index of the cycle (0 = the first).
    pub cycle: u64,
    /// Its scheduled release time [ns, loop clock].
    pub release_ns: u64,
    /// The new frame processed in this cycle, if any.
    pub frame: Option<&'a Frame<'a>>,
    /// What the controller was given (the estimate of `frame`, the frame age).
    pub input: &'a ControlInput,
    /// What was sent to the wheels.
    pub duty: WheelDuty,
    /// The live-tuning overlay applied at the start of this cycle, as text ([`crate::tuning`]).
    pub retuned: Option<&'a str>,
    /// The wheels are held stopped ([`Executor::with_hold`]); `duty` is stop.
    pub held: bool,
    /// `Drive::set` succeeded (if not, the run ends with a fault after this record).
    pub actuated: bool,
    pub times: StageTimes,
    /// Counters after this cycle (the camera's drop counts as of the previous cycle).
    pub counters: &'a Counters,
}

/// Sees every completed cycle (the recorder). Called on the loop thread after actuation, so its
/// time counts against the deadline. Must not allocate or block. The default does nothing.
pub trait Observer {
    fn on_cycle(&mut self, record: &CycleRecord<'_>) {
        let _ = record;
    }
}

/// No observer.
impl Observer for () {}

/// Two observers, in order.
impl<A: Observer, B: Observer> Observer for (A, B) {
    fn on_cycle(&mut self, record: &CycleRecord<'_>) {
        self.0.on_cycle(record);
        self.1.on_cycle(record);
    }
}

/// An observer that may be absent (e.g. the recorder, when `--record` was not given).
impl<O: Observer> Observer for Option<O> {
    fn on_cycle(&mut self, record: &CycleRecord<'_>) {
        if let Some(o) = self {
            o.on_cycle(record);
        }
    }
}

/// Oldest frame the loop uses \[ns\]: older ones are stale (the controller coasts instead).
pub const MAX_FRAME_AGE_NS: u64 = 1_000_000_000;

/// Whether a frame stamped `t_ns` may be used at `now_ns`: not from the future, at most
/// [`MAX_FRAME_AGE_NS`] old, not before the last frame used. A frame that fails is counted
/// (`bad_frame_times`) and treated as no frame, so a driver that sends zero, stale or jumping
/// timestamps cannot make the controller predict across years.
fn frame_time_ok(t_ns: u64, now_ns: u64, last_ns: Option<u64>) -> bool {
    t_ns <= now_ns && now_ns - t_ns <= MAX_FRAME_AGE_NS && last_ns.is_none_or(|l| t_ns >= l)
}

/// Whether a camera fault is worth a reopen: a device that vanished, failed or timed out may
/// come back; the end of a stream or malformed input will not.
fn recoverable(error: &HalError) -> bool {
    matches!(
        error.kind,
        FaultKind::Disconnected | FaultKind::Io | FaultKind::Timeout
    )
}

/// This cycle's live-tuning change from `tuning`, applied to both stages. None while an earlier
/// one is still waiting in `returned` to be handed back (so the loop never holds two, and never
/// frees one). Budget: one `try_lock`, and the stages' field stores when there is a change.
fn take_retune(
    tuning: &Option<Arc<TuningExchange>>,
    returned: &mut Option<Box<Retune>>,
    perceive: &mut impl Perceive,
    decide: &mut impl Decide,
) -> Option<Box<Retune>> {
    if let Some(r) = returned.take() {
        hand_back(tuning, returned, r);
    }
    if returned.is_some() {
        return None;
    }
    let mut change = tuning.as_ref()?.take()?;
    perceive.retune(&mut change);
    decide.retune(&mut change);
    Some(change)
}

/// Hand an applied change back to be freed off the loop; keep it in `returned` when the
/// exchange is busy.
fn hand_back(
    tuning: &Option<Arc<TuningExchange>>,
    returned: &mut Option<Box<Retune>>,
    applied: Box<Retune>,
) {
    if let Some(exchange) = tuning {
        *returned = exchange.give_back(applied).err();
    }
}

/// When the watchdog watches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WatchdogMode {
    /// No watchdog: for simulation in virtual time (see [`safety`]).
    Off,
    /// Stop the wheels and exit when no cycle completes within `limit` of wall time.
    Wall { limit: Duration },
}

/// Where a fault happened.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum FaultStage {
    Capture,
    Actuation,
}

/// Why a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// The stop flag was set (SIGINT/SIGTERM, or the caller).
    Stopped,
    /// [`RunLimits::max_cycles`] reached.
    CycleLimit,
    /// [`RunLimits::until_ns`] reached.
    TimeLimit,
    /// The camera's stream ended normally (a replayed log, a closed pipe).
    EndOfStream,
    /// The watchdog fired and stopped the wheels.
    Watchdog,
    /// A device failed; the wheels were stopped.
    Fault { stage: FaultStage, error: HalError },
}

impl StopReason {
    /// The process exit code this ending maps to ([`crate::exit`]).
    pub fn exit_code(&self) -> i32 {
        match self {
            StopReason::Stopped
            | StopReason::CycleLimit
            | StopReason::TimeLimit
            | StopReason::EndOfStream => crate::exit::OK,
            StopReason::Watchdog => crate::exit::WATCHDOG,
            StopReason::Fault { .. } => crate::exit::HARDWARE,
        }
    }
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StopReason::Stopped => write!(f, "stopped (signal or stop flag)"),
            StopReason::CycleLimit => write!(f, "cycle limit reached"),
            StopReason::TimeLimit => write!(f, "time limit reached"),
            StopReason::EndOfStream => write!(f, "the camera's stream ended"),
            StopReason::Watchdog => write!(f, "watchdog: the loop stalled"),
            StopReason::Fault { stage, error } => write!(
                f,
                "hardware fault in {}: {error}",
                match stage {
                    FaultStage::Capture => "capture",
                    FaultStage::Actuation => "actuation",
                }
            ),
        }
    }
}

/// When [`Executor::run`] stops besides the stop flag, a fault or the watchdog.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunLimits {
    /// Stop after this many completed cycles.
    pub max_cycles: Option<u64>,
    /// Stop before the first cycle released at or after this loop-clock time \[ns\].
    pub until_ns: Option<u64>,
}

impl RunLimits {
    /// Until stopped (the robot).
    pub fn forever() -> Self {
        RunLimits::default()
    }

    pub fn cycles(n: u64) -> Self {
        RunLimits {
            max_cycles: Some(n),
            until_ns: None,
        }
    }

    pub fn until_ns(t_ns: u64) -> Self {
        RunLimits {
            max_cycles: None,
            until_ns: Some(t_ns),
        }
    }
}

/// The signal handlers, the panic hook and the allocation-failure stop of one executor;
/// dropping it removes them.
pub struct ProcessGuard {
    _signals: SignalGuard,
    _panic: PanicHookGuard,
    _alloc: alloc_guard::AllocGuard,
}

/// The loop. See the module documentation. Generic over the world (camera, drive, clock),
/// the stages (perception, decision) and the observer, so each is called without dynamic
/// dispatch.
pub struct Executor<Cam, Drv, Clk, Per, Dec, Obs = ()> {
    camera: Cam,
    drive: Drv,
    clock: Clk,
    perceive: Per,
    decide: Dec,
    observer: Obs,
    cfg: ExecutorConfig,
    period_ns: u64,
    budget_ns: u64,
    schedule: Option<Schedule>,
    /// Capture timestamp of the newest frame received.
    last_frame_ns: Option<u64>,
    monitor: Monitor,
    stop: Arc<AtomicBool>,
    estop: Arc<dyn EmergencyStop>,
    snapshot: SnapshotSlot,
    heartbeat: Arc<Heartbeat>,
    watchdog: WatchdogMode,
    exit: ExitAction,
    /// Live-tuning changes arrive here ([`Executor::with_tuning`]).
    tuning: Option<Arc<TuningExchange>>,
    /// An applied change not yet handed back (the exchange was busy).
    returned: Option<Box<Retune>>,
    /// While set, the wheels are held stopped ([`Executor::with_hold`]).
    hold: Option<Arc<AtomicBool>>,
    /// The hold was on last cycle (the controller restarts when it is released).
    was_held: bool,
}

impl<Cam: Camera, Drv: Drive, Clk: Clock, Per: Perceive, Dec: Decide>
    Executor<Cam, Drv, Clk, Per, Dec, ()>
{
    /// An executor over the given world and stages, configured by `config.executor`: the
    /// watchdog on the wall clock with `watchdog_periods` periods, exit through
    /// `std::process::exit`, no observer. Allocates the shared state (snapshot slot, heartbeat,
    /// emergency-stop handle) once, here.
    pub fn new(
        config: &Config,
        camera: Cam,
        drive: Drv,
        clock: Clk,
        perceive: Per,
        decide: Dec,
    ) -> Self {
        let cfg = config.executor.clone();
        let period_ns = cfg.period_ns();
        let estop = drive.emergency_stop();
        Executor {
            camera,
            drive,
            clock,
            perceive,
            decide,
            observer: (),
            period_ns,
            budget_ns: (cfg.compute_budget_ms * 1e6).round() as u64,
            watchdog: WatchdogMode::Wall {
                limit: Duration::from_nanos(period_ns * u64::from(cfg.watchdog_periods)),
            },
            cfg,
            schedule: None,
            last_frame_ns: None,
            monitor: Monitor::default(),
            stop: Arc::new(AtomicBool::new(false)),
            estop,
            snapshot: Arc::new(Mutex::new(Monitor::default())),
            heartbeat: Arc::new(Heartbeat::default()),
            exit: process_exit(),
            tuning: None,
            returned: None,
            hold: None,
            was_held: false,
        }
    }
}

impl<Cam: Camera, Drv: Drive, Clk: Clock, Per: Perceive, Dec: Decide, Obs: Observer>
    Executor<Cam, Drv, Clk, Per, Dec, Obs>
{
    /// The same executor with `observer` called after every cycle.
    pub fn with_observer<Obs2: Observer>(
        self,
        observer: Obs2,
    ) -> Executor<Cam, Drv, Clk, Per, Dec, Obs2> {
        Executor {
            camera: self.camera,
            drive: self.drive,
            clock: self.clock,
            perceive: self.perceive,
            decide: self.decide,
            observer,
            cfg: self.cfg,
            period_ns: self.period_ns,
            budget_ns: self.budget_ns,
            schedule: self.schedule,
            last_frame_ns: self.last_frame_ns,
            monitor: self.monitor,
            stop: self.stop,
            estop: self.estop,
            snapshot: self.snapshot,
            heartbeat: self.heartbeat,
            watchdog: self.watchdog,
            exit: self.exit,
            tuning: self.tuning,
            returned: self.returned,
            hold: self.hold,
            was_held: self.was_held,
        }
    }

    /// Take live-tuning changes from `exchange`, each applied after a cycle's capture and
    /// before its perception ([`crate::tuning`]).
    pub fn with_tuning(mut self, exchange: Arc<TuningExchange>) -> Self {
        self.tuning = Some(exchange);
        self
    }

    /// While `hold` is set, perceive as usual but command stop instead of asking the
    /// controller (the live view's stop button). The controller starts afresh on release.
    pub fn with_hold(mut self, hold: Arc<AtomicBool>) -> Self {
        self.hold = Some(hold);
        self
    }

    /// Choose the watchdog (default: wall clock, `watchdog_periods` periods).
    pub fn with_watchdog(mut self, mode: WatchdogMode) -> Self {
        self.watchdog = mode;
        self
    }

    /// Replace `std::process::exit` for the watchdog and the panic hook (tests observe it).
    pub fn with_exit_action(mut self, exit: ExitAction) -> Self {
        self.exit = exit;
        self
    }

    /// Use `stop` as the stop flag (e.g. one shared with other threads of the process).
    pub fn with_stop_flag(mut self, stop: Arc<AtomicBool>) -> Self {
        self.stop = stop;
        self
    }

    /// The flag that ends the run at the start of the next cycle when set.
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.stop)
    }

    /// The drive's emergency stop, obtained once in [`Executor::new`].
    pub fn emergency_stop(&self) -> Arc<dyn EmergencyStop> {
        Arc::clone(&self.estop)
    }

    /// The snapshot slot the reporter reads (a copy of the monitor after the latest cycle).
    pub fn snapshot(&self) -> SnapshotSlot {
        Arc::clone(&self.snapshot)
    }

    /// Register the stop signals (SIGINT, SIGTERM, SIGHUP, SIGQUIT) on the stop flag, install the
    /// panic hook (emergency stop, then report, then exit [`exit::PANIC`](crate::exit::PANIC)) and
    /// register the emergency stop for a failed allocation ([`alloc_guard`]). Keep the guard
    /// alive for the run.
    pub fn install_process_handlers(&self) -> std::io::Result<ProcessGuard> {
        Ok(ProcessGuard {
            _signals: safety::install_signal_handlers(&self.stop)?,
            _panic: safety::install_panic_hook(
                self.emergency_stop(),
                self.snapshot(),
                Arc::clone(&self.exit),
            ),
            _alloc: alloc_guard::register(self.emergency_stop()),
        })
    }

    /// The perception stage.
    pub fn perception(&self) -> &Per {
        &self.perceive
    }

    /// What the loop measured so far.
    pub fn monitor(&self) -> &Monitor {
        &self.monitor
    }

    /// The observer, taken out after the run (e.g. the recorder, to finish its log).
    pub fn into_observer(self) -> Obs {
        self.observer
    }

    /// The observer (e.g. to take the recorder's state after a run).
    pub fn observer(&self) -> &Obs {
        &self.observer
    }

    pub fn camera(&self) -> &Cam {
        &self.camera
    }

    pub fn drive(&self) -> &Drv {
        &self.drive
    }

    pub fn clock(&self) -> &Clk {
        &self.clock
    }

    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Release time of the next cycle; the schedule starts at the clock's "now" on first use.
    pub fn next_release_ns(&mut self) -> u64 {
        let now = self.clock.now_ns();
        let period = self.period_ns;
        self.schedule
            .get_or_insert_with(|| Schedule::new(now, period))
            .release_ns()
    }

    /// Run one cycle: wait for its release, capture, perceive (if there is a new frame), decide,
    /// actuate, observe, then advance the schedule (skipping missed periods). No allocation.
    /// Budget: the stages' own time plus the executor's bookkeeping, a few microseconds
    /// (3–5 µs of compute per cycle with stand-in stages in `benches/executor_realtime.rs`,
    /// plus one copy of the ~30 KB monitor into the snapshot slot).
    ///
    /// On a device fault the wheels are stopped before this returns `Err`; on `EndOfStream` or
    /// a tripped watchdog no further command is sent. The caller ends the run on `Err`.
    pub fn step(&mut self) -> Result<(), StopReason> {
        let release_ns = self.next_release_ns();
        self.clock.sleep_until_ns(release_ns);
        let t0 = self.clock.now_ns();

        let captured = self.camera.latest();
        let t1 = self.clock.now_ns();
        let frame = match captured {
            Ok(f) => f,
            Err(error) if recoverable(&error) => {
                // Motors first; then let the camera reopen itself (it may take seconds, so
                // the watchdog is paused: the wheels are already stopped).
                self.stop_motors();
                tracing::warn!("camera fault ({error}); motors stopped, trying to reopen");
                self.heartbeat.pause();
                let recovered = self.camera.recover();
                self.heartbeat.resume();
                match recovered {
                    Ok(()) => {
                        self.monitor.counters.camera_recoveries += 1;
                        self.schedule_after_recovery();
                        return Ok(());
                    }
                    Err(final_error) => {
                        // The wheels were stopped above.
                        let reason = StopReason::Fault {
                            stage: FaultStage::Capture,
                            error,
                        };
                        tracing::error!("{reason}; reopening failed: {final_error}");
                        return Err(reason);
                    }
                }
            }
            Err(error) => return Err(self.device_failed(FaultStage::Capture, error)),
        };
        if self.heartbeat.tripped() {
            return Err(StopReason::Watchdog);
        }

        let retuned = take_retune(
            &self.tuning,
            &mut self.returned,
            &mut self.perceive,
            &mut self.decide,
        );
        self.monitor.counters.retunes += u64::from(retuned.is_some());
        let last_frame_ns = self.last_frame_ns;
        let counters = &mut self.monitor.counters;
        let frame = frame.filter(|f| {
            let ok = frame_time_ok(f.timestamp_ns, t1, last_frame_ns);
            counters.bad_frame_times += u64::from(!ok);
            ok
        });
        let pickup_age_ns = frame.as_ref().map(|f| t1.saturating_sub(f.timestamp_ns));
        let estimate = frame.as_ref().map(|f| {
            self.last_frame_ns = Some(f.timestamp_ns);
            self.perceive.perceive(f, t1)
        });
        let t2 = self.clock.now_ns();

        let input = ControlInput {
            estimate,
            now_ns: t2,
            frame_age_ns: self.last_frame_ns.map(|ts| t2.saturating_sub(ts)),
            period_ns: self.period_ns,
        };
        let held = self
            .hold
            .as_ref()
            .is_some_and(|h| h.load(Ordering::Acquire));
        if self.was_held && !held {
            self.decide.restart();
        }
        let duty = if held {
            WheelDuty::STOP
        } else {
            self.decide.decide(&input)
        };
        self.was_held = held;
        let t3 = self.clock.now_ns();
        let actuated = self.drive.set(duty);
        let t4 = self.clock.now_ns();

        let times = StageTimes {
            capture_ns: t1 - t0,
            vision_ns: t2 - t1,
            control_ns: t3 - t2,
            actuation_ns: t4 - t3,
            compute_ns: t4 - t0,
            jitter_ns: t0.saturating_sub(release_ns),
        };
        let m = &mut self.monitor;
        m.record(&times, input.frame_age_ns, pickup_age_ns);
        let c = &mut m.counters;
        match estimate {
            Some(e) => {
                c.frames_processed += 1;
                if !e.found.any() {
                    c.cycles_without_line += 1;
                }
            }
            None => c.cycles_without_frame += 1,
        }
        if times.compute_ns > self.budget_ns {
            c.budget_overruns += 1;
        }
        self.observer.on_cycle(&CycleRecord {
            cycle: c.cycles,
            release_ns,
            frame: frame.as_ref(),
            input: &input,
            duty,
            actuated: actuated.is_ok(),
            retuned: retuned.as_deref().map(|r| r.overlay_text.as_str()),
            held,
            times,
            counters: c,
        });
        if let Some(r) = retuned {
            hand_back(&self.tuning, &mut self.returned, r);
        }
        // The frame's borrow of the camera ends here.
        self.copy_device_counters();
        if let Err(error) = actuated {
            return Err(self.device_failed(FaultStage::Actuation, error));
        }

        let end_ns = self.clock.now_ns();
        let schedule = self.schedule.as_mut().expect("started above");
        let done = schedule.complete(end_ns);
        let c = &mut self.monitor.counters;
        c.cycles += 1;
        if done.missed {
            c.deadline_misses += 1;
            c.skipped_periods += done.skipped_periods;
        }
        self.heartbeat.beat();
        if let Ok(mut slot) = self.snapshot.try_lock() {
            *slot = self.monitor;
        }
        Ok(())
    }

    /// The camera's and the drive's own counters into the monitor. Budget: two `stats()`
    /// calls (a few atomic loads at most). No allocation.
    fn copy_device_counters(&mut self) {
        let capture = self.camera.stats();
        let drive = self.drive.stats();
        let c = &mut self.monitor.counters;
        c.frames_dropped = capture.dropped;
        c.sequence_gaps = capture.sequence_gaps;
        c.camera_errors = capture.errors;
        c.io_errors = drive.io_errors;
        c.retries = drive.retries;
    }

    /// After a recovery that took many periods, restart the schedule from now instead of
    /// counting every period spent reopening as missed.
    fn schedule_after_recovery(&mut self) {
        let now = self.clock.now_ns();
        self.schedule = Some(Schedule::new(now, self.period_ns));
    }

    /// A device failed: wheels first, then the explanation.
    fn device_failed(&mut self, stage: FaultStage, error: HalError) -> StopReason {
        if error.kind == FaultKind::EndOfStream && stage == FaultStage::Capture {
            return StopReason::EndOfStream;
        }
        self.stop_motors();
        let reason = StopReason::Fault { stage, error };
        tracing::error!("{reason}; motors stopped");
        reason
    }

    /// Command stop; if the drive refuses, use the emergency stop. Returns whether the normal
    /// stop got through.
    fn stop_motors(&mut self) -> bool {
        match self.drive.stop() {
            Ok(()) => true,
            Err(e) => {
                self.estop.stop_now();
                tracing::error!("stopping the motors failed ({e}); used the emergency stop");
                false
            }
        }
    }

    /// Run until the stop flag, a limit, a fault or the watchdog ends it; then stop the wheels
    /// and return the report. Applies the real-time settings to the calling thread and starts
    /// the watchdog and reporter threads for the duration of the run.
    pub fn run(&mut self, limits: RunLimits) -> RunReport {
        let realtime = realtime::apply(&self.cfg);
        self.heartbeat.restart();
        let start_ns = self.clock.now_ns();
        let _watchdog: Option<Helper> = match self.watchdog {
            WatchdogMode::Off => None,
            WatchdogMode::Wall { limit } => Some(safety::spawn_watchdog(
                Arc::clone(&self.heartbeat),
                self.emergency_stop(),
                limit,
                self.snapshot(),
                Arc::clone(&self.exit),
                realtime.fifo_priority,
            )),
        };
        let _reporter: Option<Helper> = (self.cfg.report_interval_s > 0.0).then(|| {
            safety::spawn_reporter(
                Arc::clone(&self.heartbeat),
                Duration::from_secs_f64(self.cfg.report_interval_s),
                self.snapshot(),
            )
        });
        let cycles_at_start = self.monitor.counters.cycles;
        let reason = loop {
            if self.stop.load(Ordering::Acquire) {
                break StopReason::Stopped;
            }
            if self.heartbeat.tripped() {
                break StopReason::Watchdog;
            }
            if limits
                .max_cycles
                .is_some_and(|n| self.monitor.counters.cycles - cycles_at_start >= n)
            {
                break StopReason::CycleLimit;
            }
            if limits.until_ns.is_some_and(|t| self.next_release_ns() >= t) {
                break StopReason::TimeLimit;
            }
            if let Err(reason) = self.step() {
                break reason;
            }
        };
        let stopped_cleanly = self.stop_motors();
        self.heartbeat.finish();
        // A fault that ended the run (or a recovery in its last cycle) left a cycle
        // uncompleted: its errors are counted here.
        self.copy_device_counters();
        if let Ok(mut slot) = self.snapshot.lock() {
            *slot = self.monitor;
        }
        RunReport {
            reason,
            exit_code: reason.exit_code(),
            rate_hz: self.cfg.rate_hz,
            compute_budget_ms: self.cfg.compute_budget_ms,
            elapsed_ns: self.clock.now_ns().saturating_sub(start_ns),
            stopped_cleanly,
            capture: self.camera.stats(),
            monitor: self.monitor,
            realtime,
            adaptation: self.perceive.adaptation(),
        }
    }
}
