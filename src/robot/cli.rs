//! Arguments of `ducklane run` and `ducklane hw`, and what they do (main.rs only dispatches).

use std::path::PathBuf;

use anyhow::anyhow;
use clap::{Args, Subcommand};

use crate::cli::in_range;
use crate::config::Config;
use crate::exit::{self, Failure, OrExit, Outcome};
use crate::view::WorldKind as ViewWorld;

/// What `ducklane run` drives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum World {
    /// The DB21M: V4L2 camera, HUT motor board over I2C, GPIO.
    Robot,
    /// An external simulator: frames on stdin, commands on stdout (pipe protocol v1).
    Pipe,
}

#[derive(Args, Debug)]
pub struct RunArgs {
    /// Configuration file laid over the defaults (e.g. config/db21m.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Open and check every device (camera frames, I2C, GPIO, encoders) without moving the
    /// wheels, then exit.
    #[arg(long)]
    pub dry_run: bool,
    /// What to drive.
    #[arg(long, value_enum, default_value = "robot")]
    pub world: World,
    /// Write the run report (per-stage times, counters) as JSON to this file at exit.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Record every cycle (frame, estimate, command, counters) to this log file.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// With --record: keep the pixels of every Nth frame only (metadata of all).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub record_every: u32,
    #[command(flatten)]
    pub view: crate::view::ViewArgs,
}

#[derive(Subcommand, Debug)]
pub enum HwCommand {
    /// Turn each wheel forward then backward at low duty, to check direction polarity.
    /// Wheels off the ground! Stops at the end and on Ctrl-C.
    Wheels {
        #[arg(long)]
        config: Option<PathBuf>,
        /// Duty of each run, 0.05..=0.6.
        #[arg(long, default_value_t = 0.3, value_parser = in_range(0.05, 0.6))]
        duty: f64,
        /// Length of each run \[s\], 0.1..=5.
        #[arg(long, default_value_t = 1.0, value_parser = in_range(0.1, 5.0))]
        seconds: f64,
    },
    /// Measure Duckietown's wheel trim with the encoders: straight runs at low speed (wheels on
    /// the floor, about a metre clear ahead) until two agree, then write it into the robot's
    /// Duckietown kinematics file (its other keys kept). Ctrl-C stops at any time.
    Trim {
        #[arg(long)]
        config: Option<PathBuf>,
        /// Speed of each run \[m/s\], 0.05..=0.3.
        #[arg(long, default_value_t = 0.15, value_parser = in_range(0.05, 0.3))]
        speed: f64,
        /// Counting time of each run \[s\], 1..=10.
        #[arg(long, default_value_t = 2.0, value_parser = in_range(1.0, 10.0))]
        seconds: f64,
        /// Write here instead of `[calibration] directory`/kinematics/ROBOT.yaml.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Measure in the built-in simulator instead, its right motor 1 + X times the nominal
        /// rate and its left 1 - X times, -0.3..=0.3 (the trim found should be -gain·X).
        #[arg(long, allow_hyphen_values = true, value_parser = in_range(-0.3, 0.3))]
        simulate: Option<f64>,
    },
    /// Measure how the wheels answer a command, for `[kinematics] actuation_delay_s` and
    /// `motor_time_constant_s`: straight runs (wheels on the floor, about a metre clear
    /// ahead per run) that step from a low to a higher speed, the encoders fitted with a delay
    /// and a first-order lag. Prints the lines to put in the configuration; writes nothing.
    /// Ctrl-C stops at any time.
    Response {
        #[arg(long)]
        config: Option<PathBuf>,
        /// Speed before the step \[m/s\], 0.05..=0.3.
        #[arg(long, default_value_t = 0.1, value_parser = in_range(0.05, 0.3))]
        from: f64,
        /// Speed after the step \[m/s\], 0.1..=0.5; at least 0.1 above --from.
        #[arg(long, default_value_t = 0.3, value_parser = in_range(0.1, 0.5))]
        to: f64,
        /// Time recorded after each step \[s\], 0.5..=3.
        #[arg(long, default_value_t = 1.5, value_parser = in_range(0.5, 3.0))]
        seconds: f64,
        /// Step runs, 1..=5.
        #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u8).range(1..=5))]
        runs: u8,
        /// Measure in the built-in simulator instead, its motors with this delay and time
        /// constant \[s\] (each 0..=0.4): what the measurement should find.
        #[arg(long, num_args = 2, value_names = ["DELAY_S", "TIME_CONSTANT_S"],
              value_parser = in_range(0.0, 0.4))]
        simulate: Option<Vec<f64>>,
    },
    /// Light each physical LED in turn (to check their order), then each status colour.
    Leds {
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Command both wheels to stop (PWM 0, RELEASE) from a fresh process: the systemd unit's
    /// ExecStopPost, or by hand after a crash. Needs only the motor board and GPIO.
    Stop {
        #[arg(long)]
        config: Option<PathBuf>,
    },
}

fn load(path: &Option<PathBuf>) -> Result<Config, Failure> {
    Config::load_or_default(path.as_deref()).or_exit(exit::USAGE)
}

/// `ducklane run`.
pub fn run(args: &RunArgs) -> Outcome {
    let c = load(&args.config)?;
    match (args.world, args.dry_run) {
        (World::Robot, true) => super::checks::dry_run(&c)
            .or_exit(exit::HARDWARE)
            .map(|()| exit::OK),
        (World::Pipe, true) => Err(Failure::usage(anyhow!(
            "--dry-run checks the robot's devices; the pipe has none"
        ))),
        (World::Pipe, false) => {
            let view = start_view(&c, &args.view, ViewWorld::Pipe)?;
            let record = args
                .record
                .as_deref()
                .map(|path| crate::lockstep::pipe::Recording {
                    path,
                    keep_every_nth: args.record_every,
                });
            crate::lockstep::pipe::run(&c, args.report.as_deref(), record, live(&view))
        }
        (World::Robot, false) => {
            let recorder = match &args.record {
                Some(path) => Some(
                    crate::record::open_recorder(path, &c, args.record_every)
                        .or_exit(exit::USAGE)?,
                ),
                None => None,
            };
            let view = start_view(&c, &args.view, ViewWorld::Robot)?;
            super::drive::drive(&c, args.report.as_deref(), recorder, live(&view))
                .or_exit(exit::HARDWARE)
        }
    }
}

/// The live view `--view` asks for, started (a bad address is a usage error).
pub fn start_view(
    c: &Config,
    args: &crate::view::ViewArgs,
    world: ViewWorld,
) -> Result<Option<crate::view::Session>, Failure> {
    args.view
        .as_deref()
        .map(|addr| crate::view::Session::start(c, addr, world))
        .transpose()
        .or_exit(exit::USAGE)
}

/// What the loop gets of a view, if there is one.
pub fn live(view: &Option<crate::view::Session>) -> crate::view::Live {
    view.as_ref().map(|v| v.live()).unwrap_or_default()
}

/// `ducklane hw ...`.
pub fn hw(cmd: &HwCommand) -> Outcome {
    let done = match cmd {
        HwCommand::Wheels {
            config,
            duty,
            seconds,
        } => super::checks::wheels(&load(config)?, *duty as f32, *seconds),
        HwCommand::Leds { config } => super::checks::leds(&load(config)?),
        HwCommand::Trim {
            config,
            speed,
            seconds,
            out,
            simulate,
        } => super::checks::trim(
            &load(config)?,
            super::trim::TrimDrive {
                speed_mps: *speed,
                seconds: *seconds,
            },
            out.as_deref(),
            *simulate,
        ),
        HwCommand::Response {
            config,
            from,
            to,
            seconds,
            runs,
            simulate,
        } => {
            if to - from < 0.1 {
                return Err(Failure::usage(anyhow!(
                    "--to {to} m/s is less than 0.1 above --from {from} m/s: too small a step \
                     to measure"
                )));
            }
            super::checks::response(
                &load(config)?,
                super::response::StepDrive {
                    from_mps: *from,
                    to_mps: *to,
                    seconds: *seconds,
                },
                *runs as usize,
                simulate.as_deref().map(|s| (s[0], s[1])),
            )
        }
        HwCommand::Stop { config } => super::stop_motors(&load(config)?).map(|report| {
            for line in report {
                println!("{line}");
            }
        }),
    };
    done.or_exit(exit::HARDWARE).map(|()| exit::OK)
}
