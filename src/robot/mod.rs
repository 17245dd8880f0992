//! The robot world: the DB21M's devices brought up from the configuration.
//!
//! [`bring_up`] opens everything in the order the hardware needs: the
//! GPIO chip, the HUT keep-alive line high (the MCU is held in reset otherwise), the right
//! motor's direction lines at RELEASE, the I2C bus (checking that 0x60 and 0x40 answer), both
//! motors commanded to stop, the encoders' edge thread, the LEDs, and last the camera, which
//! must deliver a first frame. Each step says what it found ([`Robot::report`]) and each failure
//! says what to check. Nothing here moves a wheel.
//!
//! The executor gets the devices as [`Robot`]'s fields, which implement the `ducklane-hal`
//! traits (`Camera`, `Drive`, `Encoders`, `StatusLights`).
//!
//! [`checks`] holds the commands that do move things on purpose (`ducklane hw wheels`, `hw
//! leds`) and `run --dry-run`; [`cli`] their arguments.

pub mod checks;
pub mod cli;
pub mod drive;
pub mod response;
pub mod trim;

use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};

use crate::config::{Config, GpioBackend};
use crate::hal::encoders::GpioEncoders;
use crate::hal::gpio::{Gpio, GpioParams, OutputLine};
use crate::hal::hut::{HutDrive, HutParams, PwmMapping, RightLines};
use crate::hal::i2c::{I2cBus, LinuxI2c};
use crate::hal::leds::HutLeds;
use crate::hal::v4l2::exposure::AeParams;
use crate::hal::v4l2::{V4l2Camera, V4l2Params};

/// The camera parameters from `[camera]`, `[hardware]` and the vision ROI.
pub fn camera_params(c: &Config) -> V4l2Params {
    let h = &c.hardware;
    V4l2Params {
        device: h.video_device.clone(),
        width: c.camera.width,
        height: c.camera.height,
        fps: c.camera.fps,
        format: c.camera.pixel_format,
        buffers: h.video_buffers,
        timeout_ms: h.video_timeout_ms,
        reopen_attempts: h.camera_reopen_attempts,
        exposure_us: h.exposure_us,
        analogue_gain: h.analogue_gain,
        auto_exposure: h.auto_exposure.then(|| AeParams {
            target: h.ae_target as f32,
            deadband: h.ae_deadband as f32,
            max_step: h.ae_max_step as f32,
            interval_ns: u64::from(h.ae_interval_ms) * 1_000_000,
            min_us: 1,
            max_us: h.ae_max_exposure_us,
        }),
        ae_roi_top_fraction: c.vision.roi_top_fraction as f32,
        capture: c.camera.capture,
    }
}

/// The motor driver's parameters from `[hardware]`.
pub fn hut_params(c: &Config) -> HutParams {
    let h = &c.hardware;
    HutParams {
        mapping: PwmMapping {
            min: h.pwm_min,
            max: h.pwm_max,
            deadzone: h.duty_deadzone as f32,
        },
        invert_left: h.invert_left,
        invert_right: h.invert_right,
        retries: h.i2c_retries,
        fault_cycles: h.i2c_fault_cycles,
    }
}

/// The GPIO backend from `hardware.gpio_backend`.
pub fn gpio_params(c: &Config) -> GpioParams {
    match &c.hardware.gpio_backend {
        GpioBackend::Cdev => GpioParams::Cdev {
            chip: c.hardware.gpio_chip.clone(),
        },
        GpioBackend::File(path) => GpioParams::File { path: path.clone() },
    }
}

/// The HUT side of the robot: GPIO, motors, LEDs (everything but the camera and encoders).
pub struct Board {
    pub gpio: Gpio,
    pub drive: HutDrive<LinuxI2c>,
    pub leds: HutLeds<LinuxI2c>,
    pub report: Vec<String>,
}

/// Everything the control loop drives on the DB21M.
pub struct Robot {
    pub camera: V4l2Camera,
    pub drive: HutDrive<LinuxI2c>,
    /// `None` with the file GPIO backend (no edge events there).
    pub encoders: Option<GpioEncoders>,
    pub leds: HutLeds<LinuxI2c>,
    /// One line per device: what was found.
    pub report: Vec<String>,
}

fn probe(bus: &mut LinuxI2c, what: &str) -> Result<u8> {
    // The MCU may just have left reset (keep-alive was low): give it one more chance.
    bus.read_byte(0x00)
        .or_else(|_| {
            std::thread::sleep(Duration::from_millis(200));
            bus.read_byte(0x00)
        })
        .with_context(|| {
            format!(
                "{what} at 0x{:02x} on {} does not answer: is the HUT powered and its keep-alive \
                 line high, and is nothing else using the bus (the Duckietown containers)?",
                bus.address(),
                bus.path().display()
            )
        })
}

/// The GPIO lines the motor board needs: its microcontroller's keep-alive (RESET) and the right
/// motor's direction.
struct MotorLines {
    keepalive: Arc<dyn OutputLine>,
    right: RightLines,
}

/// Open the GPIO chip and the motor lines: keep-alive high (the MCU runs), the right motor's
/// direction at RELEASE. `report` gets one line per line.
fn open_motor_lines(c: &Config, report: &mut Vec<String>) -> Result<(Gpio, MotorLines)> {
    let h = &c.hardware;
    let mut gpio = Gpio::open(&gpio_params(c)).with_context(|| match gpio_params(c) {
        GpioParams::Cdev { chip } => format!("GPIO chip {}", chip.display()),
        GpioParams::File { path } => format!("GPIO level file {}", path.display()),
    })?;
    report.push(format!("gpio: {}", gpio.describe()));
    let line =
        |gpio: &mut Gpio, offset: u32, level: bool, name: &str| -> Result<Arc<dyn OutputLine>> {
            let l = gpio
                .output(offset, level, name)
                .with_context(|| format!("GPIO line {offset} ({name})"))?;
            Ok(l)
        };
    let keepalive = line(&mut gpio, h.keepalive_line, true, "ducklane-hut-keepalive")?;
    let in1 = line(&mut gpio, h.right_in1_line, true, "ducklane-right-in1")?;
    let in2 = line(&mut gpio, h.right_in2_line, true, "ducklane-right-in2")?;
    for (what, offset) in [
        ("keep-alive (high)", h.keepalive_line),
        ("right IN1", h.right_in1_line),
        ("right IN2", h.right_in2_line),
    ] {
        report.push(format!("gpio {what}: {}", gpio.line_info(offset)));
    }
    let right = RightLines { in1, in2 };
    Ok((gpio, MotorLines { keepalive, right }))
}

/// Open the motor board over I2C and command both motors to stop (what `HutDrive::new` does
/// first).
fn open_motor_board(
    c: &Config,
    lines: &MotorLines,
    report: &mut Vec<String>,
) -> Result<HutDrive<LinuxI2c>> {
    let h = &c.hardware;
    let (mut motor, motor_stop) = (open_i2c(c, h.motor_address)?, open_i2c(c, h.motor_address)?);
    let mode1 = probe(&mut motor, "the HUT motor board")?;
    report.push(format!(
        "i2c {} 0x{:02x}: motor board answers (MODE1 0x{mode1:02x})",
        h.i2c_bus.display(),
        h.motor_address
    ));
    let drive = HutDrive::new(
        motor,
        motor_stop,
        lines.right.clone(),
        Arc::clone(&lines.keepalive),
        hut_params(c),
    )
    .context("commanding the motors to stop at start-up")?;
    report.push("motors: both commanded to RELEASE, PWM 0".into());
    Ok(drive)
}

/// Open the GPIO lines and the motor board, and command both motors to stop. `report` gets one
/// line per device.
fn bring_up_motors(c: &Config, report: &mut Vec<String>) -> Result<(Gpio, HutDrive<LinuxI2c>)> {
    let (gpio, lines) = open_motor_lines(c, report)?;
    let drive = open_motor_board(c, &lines, report)?;
    Ok((gpio, drive))
}

fn open_i2c(c: &Config, addr: u16) -> Result<LinuxI2c> {
    let bus = &c.hardware.i2c_bus;
    LinuxI2c::open(bus, addr)
        .with_context(|| format!("I2C bus {} address 0x{addr:02x}", bus.display()))
}

/// `ducklane hw stop`: open the motor board and command both wheels to stop, from a fresh
/// process (the systemd unit's `ExecStopPost`, or by hand after a crash). Needs neither the
/// camera nor the LED controller.
///
/// When the board does not answer over I2C, its microcontroller is held in reset through the
/// keep-alive line for [`RESET_HOLD`] instead (a stop that needs no bus: see `HutStop`), and
/// the error says so.
pub fn stop_motors(c: &Config) -> Result<Vec<String>> {
    let mut report = Vec::new();
    let (_gpio, lines) = open_motor_lines(c, &mut report)?;
    if let Err(e) = open_motor_board(c, &lines, &mut report) {
        let reset = lines.keepalive.set_level(false);
        std::thread::sleep(RESET_HOLD);
        return Err(match reset {
            Ok(()) => e.context(format!(
                "the motor board did not take the stop over I2C, so its microcontroller was held \
                 in reset through the keep-alive line (GPIO {}) for {} ms, which stops both \
                 motors; it restarts with PWM 0 when this process releases the line",
                c.hardware.keepalive_line,
                RESET_HOLD.as_millis()
            )),
            Err(r) => e.context(format!(
                "the motor board did not take the stop over I2C, and the keep-alive line \
                 (GPIO {}) could not be pulled low either ({r}): the wheels may still be turning",
                c.hardware.keepalive_line
            )),
        });
    }
    Ok(report)
}

/// How long `hw stop` holds a board that does not answer in reset before it exits.
pub const RESET_HOLD: Duration = Duration::from_millis(100);

/// Open the GPIO lines, the motor board (stopped) and the LEDs.
pub fn bring_up_board(c: &Config) -> Result<Board> {
    let mut report = Vec::new();
    let (gpio, drive) = bring_up_motors(c, &mut report)?;
    let h = &c.hardware;
    let mut led = open_i2c(c, h.led_address)?;
    let mode1 = probe(&mut led, "the HUT LED controller")?;
    report.push(format!(
        "i2c {} 0x{:02x}: LED controller answers (MODE1 0x{mode1:02x})",
        h.i2c_bus.display(),
        h.led_address
    ));
    Ok(Board {
        gpio,
        drive,
        leds: HutLeds::new(led),
        report,
    })
}

/// Bring up every device of the robot, motors stopped. What the integrator's `run` calls.
pub fn bring_up(c: &Config) -> Result<Robot> {
    let Board {
        mut gpio,
        drive,
        leds,
        mut report,
    } = bring_up_board(c)?;
    let h = &c.hardware;
    let encoders = match gpio.chip() {
        Some(chip) => {
            let e = GpioEncoders::start(
                chip,
                h.encoder_left_line,
                h.encoder_right_line,
                drive.directions(),
            )
            .context("wheel encoders")?;
            report.push(format!(
                "encoders: rising edges on lines {} (left) and {} (right), {} ticks/rev",
                h.encoder_left_line, h.encoder_right_line, h.encoder_ticks_per_rev
            ));
            Some(e)
        }
        None => {
            report.push("encoders: none (the file GPIO backend has no edge events)".into());
            None
        }
    };
    let camera = V4l2Camera::open(camera_params(c)).context(
        "camera (stop the Duckietown containers that hold it: see README \"On the robot\")",
    )?;
    report.push(format!("camera: {}", camera.info()));
    Ok(Robot {
        camera,
        drive,
        encoders,
        leds,
        report,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hal::PixelFormat;
    use crate::hal::v4l2::CaptureMode;
    use std::path::{Path, PathBuf};

    #[test]
    fn defaults_map_to_duckietown_values() {
        let c = Config::default();
        let hp = hut_params(&c);
        assert_eq!(hp.mapping, PwmMapping::DUCKIETOWN);
        assert_eq!((hp.retries, hp.fault_cycles), (2, 5));
        assert!(!hp.invert_left && !hp.invert_right);
        assert_eq!(
            gpio_params(&c),
            GpioParams::Cdev {
                chip: PathBuf::from("/dev/gpiochip0")
            }
        );
        let cp = camera_params(&c);
        assert_eq!(cp.device, Path::new("/dev/video0"));
        assert_eq!((cp.width, cp.height, cp.fps, cp.buffers), (640, 480, 30, 4));
        let ae = cp.auto_exposure.unwrap();
        assert_eq!(ae.interval_ns, 200_000_000);
        assert_eq!(ae.max_us, 20_000);
        assert_eq!(cp.ae_roi_top_fraction, 0.5);
        assert_eq!(cp.capture, CaptureMode::Drain);
    }

    #[test]
    fn robot_config_and_overrides_reach_the_drivers() {
        let c = Config::from_str_named(
            Path::new("t.toml"),
            "[hardware]\ninvert_right = true\nauto_exposure = false\ngpio_backend = \"file:/tmp/x\"\n\
             i2c_bus = \"/dev/i2c-7\"\n[camera]\npixel_format = \"rg10\"\ncapture = \"thread\"\n",
        )
        .unwrap();
        assert!(hut_params(&c).invert_right);
        assert_eq!(camera_params(&c).auto_exposure, None);
        assert_eq!(camera_params(&c).format, PixelFormat::BayerRggb10);
        assert_eq!(camera_params(&c).capture, CaptureMode::Thread);
        assert_eq!(
            gpio_params(&c),
            GpioParams::File {
                path: PathBuf::from("/tmp/x")
            }
        );
    }

    #[test]
    fn a_missing_bus_fails_with_the_path_and_no_fallback() {
        let dir = tempfile::tempdir().unwrap();
        let levels = dir.path().join("levels");
        let c = Config::from_str_named(
            Path::new("t.toml"),
            &format!(
                "[hardware]\ngpio_backend = \"file:{}\"\ni2c_bus = \"/nonexistent/i2c-9\"\n",
                levels.display()
            ),
        )
        .unwrap();
        let err = format!("{:#}", bring_up_board(&c).err().expect("no bus here"));
        assert!(err.contains("/nonexistent/i2c-9 address 0x60"), "{err}");
        // The keep-alive went high and the right wheel's lines to RELEASE before the bus.
        let lv = crate::hal::gpio::read_level_file(&std::fs::read_to_string(&levels).unwrap());
        assert_eq!(lv.unwrap(), vec![(149, true), (38, true), (200, true)]);
    }
}
