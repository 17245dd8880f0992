//! A panic on a helper thread while the loop drives the real HUT driver: the process-wide panic
//! hook commands the emergency stop, which latches the driver, so no command reaches the bus
//! after it, though the loop runs on. The helpers are the real ones, each made to panic inside
//! its own body through what it drives: the LED thread through its lights, the reporter through
//! the `tracing` subscriber it logs to, the recorder's writer through its sink; and a plain
//! thread of the process. In its own file because the panic hook and the subscriber are
//! process-wide; the cases run one after another in one test for the same reason.
//!
//! The capture and encoder threads talk to kernel devices only (a V4L2 stream, GPIO line
//! events); the HIL scenario `helper-panic` makes them panic on a real kernel, through the
//! binary's fault injection (`hal::inject`).

use std::io::{self, Write};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ducklane::config::Config;
use ducklane::executor::{ControlInput, Executor, RunLimits, StopReason, WatchdogMode};
use ducklane::hal::HalError;
use ducklane::hal::hut::MOTOR_ADDRESS;
use ducklane::hal::leds::{LedWorker, Status, StatusLights};
use ducklane::hal::mock::{OwnedImage, ScriptedCamera};
use ducklane::hal::recording::{RecordingBus, TxLog};
use ducklane::hal::{Frame, ManualClock, PixelFormat, WheelDuty};
use ducklane::lane::LaneEstimate;
use ducklane::record::{LogSink, Recorder, RecorderOptions, RecordingObserver};
use tracing_subscriber::layer::SubscriberExt;

mod common;

/// The cycle at which the helper is made to panic. The loop waits for the panic in the next
/// cycle's decision, so that the record of this cycle reaches the recorder's writer (which
/// otherwise sleeps until a record arrives) and the LED and reporter threads get their turn.
const TRIGGER_CYCLE: u32 = 20;

/// Set by whatever panics: the name of the thread it panicked on.
static PANICKED_ON: Mutex<Option<String>> = Mutex::new(None);

fn panic_here(what: &str) -> ! {
    let name = std::thread::current()
        .name()
        .unwrap_or("unnamed")
        .to_string();
    *PANICKED_ON.lock().unwrap() = Some(name);
    panic!("a bug in {what}");
}

/// Lights that panic on their first change once `armed`.
struct PanickingLights(Arc<AtomicBool>);

impl StatusLights for PanickingLights {
    fn show(&mut self, status: Status) -> Result<(), HalError> {
        if status != Status::Off && self.0.swap(false, Ordering::SeqCst) {
            panic_here("the LED driver");
        }
        Ok(())
    }
}

/// A log sink that panics on its first write once `armed`.
struct PanickingSink(Arc<AtomicBool>);

impl Write for PanickingSink {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if self.0.swap(false, Ordering::SeqCst) {
            panic_here("the log sink");
        }
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl LogSink for PanickingSink {
    fn sync(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// A `tracing` layer that panics on the first event of the reporter thread once `armed`.
struct PanickingLayer(Arc<AtomicBool>);

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for PanickingLayer {
    fn on_event(&self, _: &tracing::Event<'_>, _: tracing_subscriber::layer::Context<'_, S>) {
        if std::thread::current().name() == Some("ducklane-reporter")
            && self.0.swap(false, Ordering::SeqCst)
        {
            panic_here("a log subscriber");
        }
    }
}

#[derive(Clone, Copy, Debug)]
enum Helper {
    /// A thread of the process that is none of ducklane's.
    Plain,
    Leds,
    Reporter,
    Recorder,
}

/// Drive with the real HUT driver over a recording bus; at [`TRIGGER_CYCLE`] make `helper`
/// panic and wait for the hook; check that the stop is the bus's last word.
fn panic_while_driving(helper: Helper, reporter_armed: &Arc<AtomicBool>) {
    let log = TxLog::default();
    let bus = || RecordingBus::new(MOTOR_ADDRESS, &log);
    let drive = common::hut::drive(bus(), bus(), &log);
    let mut config = Config::default();
    config.executor.report_interval_s = match helper {
        Helper::Reporter => 0.005,
        _ => 0.0,
    };
    let clock = ManualClock::new(0);
    let camera = ScriptedCamera::new(
        vec![OwnedImage::filled(8, 4, PixelFormat::Grey, 9)],
        clock.clone(),
    )
    .periodic(0, config.executor.period_ns(), 1_000_000);

    let (lights_armed, sink_armed) = (
        Arc::new(AtomicBool::new(false)),
        Arc::new(AtomicBool::new(false)),
    );
    let leds = LedWorker::start(
        PanickingLights(Arc::clone(&lights_armed)),
        Duration::from_millis(1),
        1,
    )
    .unwrap();
    let recorder = Recorder::start(
        PanickingSink(Arc::clone(&sink_armed)),
        Path::new("a panicking sink"),
        "",
        RecorderOptions {
            slots: 4,
            max_frame_bytes: 64,
            keep_every_nth_frame: 1,
        },
    )
    .unwrap();
    let exit_code = Arc::new(AtomicI32::new(-1));
    let trigger: Box<dyn FnMut() + Send> = match helper {
        Helper::Plain => Box::new(|| {
            std::thread::spawn(|| {
                let _ = std::panic::catch_unwind(|| panic_here("a plain thread"));
            });
        }),
        Helper::Leds => Box::new(move || {
            lights_armed.store(true, Ordering::SeqCst);
            leds.publish(Status::Driving);
        }),
        Helper::Recorder => Box::new(move || sink_armed.store(true, Ordering::SeqCst)),
        Helper::Reporter => {
            let armed = Arc::clone(reporter_armed);
            Box::new(move || armed.store(true, Ordering::SeqCst))
        }
    };
    let trigger = Mutex::new(trigger);
    let waiting = Arc::clone(&exit_code);
    let mut cycle = 0;
    let decide = move |_: &ControlInput| {
        cycle += 1;
        if cycle == TRIGGER_CYCLE {
            (trigger.lock().unwrap())();
        } else if cycle == TRIGGER_CYCLE + 1 {
            let until = Instant::now() + Duration::from_secs(30);
            while waiting.load(Ordering::SeqCst) == -1 && Instant::now() < until {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        WheelDuty::new(0.5, 0.5)
    };
    let perceive = |_: &Frame<'_>, _: u64| LaneEstimate::default();
    let seen = Arc::clone(&exit_code);
    let mut ex = Executor::new(&config, camera, drive, clock, perceive, decide)
        .with_observer(RecordingObserver::new(recorder))
        // The decision blocks until the panic: a wall-clock watchdog would race the hook.
        .with_watchdog(WatchdogMode::Off)
        .with_exit_action(Arc::new(move |code| seen.store(code, Ordering::SeqCst)));
    let guard = ex.install_process_handlers().expect("install the handlers");
    let report = ex.run(RunLimits::cycles(100));
    drop(guard);
    drop(ex);

    let expected_thread = match helper {
        Helper::Plain => None,
        Helper::Leds => Some("leds"),
        Helper::Reporter => Some("ducklane-reporter"),
        Helper::Recorder => Some("ducklane-recorder"),
    };
    let on = PANICKED_ON.lock().unwrap().take();
    assert!(on.is_some(), "{helper:?}: nothing panicked");
    if let Some(name) = expected_thread {
        assert_eq!(on.as_deref(), Some(name), "{helper:?}");
    }
    assert_eq!(exit_code.load(Ordering::SeqCst), ducklane::exit::PANIC);
    assert!(
        matches!(report.reason, StopReason::Fault { .. }),
        "{helper:?}: the loop's next command was refused: {:?}",
        report.reason
    );
    common::hut::assert_the_stop_is_the_last_word(&log.take(), &format!("{helper:?}"));
}

#[test]
fn a_panic_on_any_helper_thread_stops_the_motors_and_no_command_follows() {
    let reporter_armed = Arc::new(AtomicBool::new(false));
    let subscriber =
        tracing_subscriber::registry().with(PanickingLayer(Arc::clone(&reporter_armed)));
    tracing::subscriber::set_global_default(subscriber).unwrap();
    for helper in [
        Helper::Plain,
        Helper::Leds,
        Helper::Reporter,
        Helper::Recorder,
    ] {
        panic_while_driving(helper, &reporter_armed);
    }
}
