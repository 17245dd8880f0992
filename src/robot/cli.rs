//! Arguments of `ducklane run` and `ducklane hw`, and what they do (main.rs only dispatches).

use std::path::PathBuf;

use clap::{Args, Subcommand};

use crate::config::Config;
use crate::exit;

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
    /// With --record: keep the pixels of every Nth frame only (metadata of all); 1..=1000.
    #[arg(long, default_value_t = 1)]
    pub record_every: u32,
}

#[derive(Subcommand, Debug)]
pub enum HwCommand {
    /// Turn each wheel forward then backward at low duty, to check direction polarity.
    /// Wheels off the ground! Stops at the end and on Ctrl-C.
    Wheels {
        #[arg(long)]
        config: Option<PathBuf>,
        /// Duty of each run, 0.05..=0.6.
        #[arg(long, default_value_t = 0.3)]
        duty: f32,
        /// Length of each run \[s\], 0.1..=5.
        #[arg(long, default_value_t = 1.0)]
        seconds: f64,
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

fn load(path: &Option<PathBuf>) -> Result<Config, i32> {
    match path {
        Some(p) => Config::load(p).map_err(|e| {
            eprintln!("{e}");
            exit::USAGE
        }),
        None => Ok(Config::default()),
    }
}

fn hardware_result(r: anyhow::Result<()>) -> i32 {
    match r {
        Ok(()) => exit::OK,
        Err(e) => {
            eprintln!("ducklane: {e:#}");
            exit::HARDWARE
        }
    }
}

/// `ducklane run`.
pub fn run(args: &RunArgs) -> i32 {
    let c = match load(&args.config) {
        Ok(c) => c,
        Err(code) => return code,
    };
    if !(1..=1000).contains(&args.record_every) {
        eprintln!("ducklane run: --record-every must be 1..=1000");
        return exit::USAGE;
    }
    match (args.world, args.dry_run) {
        (World::Robot, true) => hardware_result(super::checks::dry_run(&c)),
        (World::Pipe, true) => {
            eprintln!("ducklane run: --dry-run checks the robot's devices; the pipe has none");
            exit::USAGE
        }
        (World::Pipe, false) => {
            if args.record.is_some() {
                eprintln!("ducklane run: --record is for the robot and the simulator");
                return exit::USAGE;
            }
            crate::lockstep::pipe::run(&c, args.report.as_deref())
        }
        (World::Robot, false) => {
            let recorder = match &args.record {
                Some(path) => match crate::record::open_recorder(path, &c, args.record_every) {
                    Ok(r) => Some(r),
                    Err(e) => {
                        eprintln!("ducklane run: {e:#}");
                        return exit::USAGE;
                    }
                },
                None => None,
            };
            match super::drive::drive(&c, args.report.as_deref(), recorder) {
                Ok(code) => code,
                Err(e) => {
                    eprintln!("ducklane: {e:#}");
                    exit::HARDWARE
                }
            }
        }
    }
}

/// `ducklane hw ...`.
pub fn hw(cmd: &HwCommand) -> i32 {
    match cmd {
        HwCommand::Wheels {
            config,
            duty,
            seconds,
        } => {
            if !(0.05..=0.6).contains(duty) || !(0.1..=5.0).contains(seconds) {
                eprintln!("ducklane hw wheels: --duty must be 0.05..=0.6 and --seconds 0.1..=5");
                return exit::USAGE;
            }
            match load(config) {
                Ok(c) => hardware_result(super::checks::wheels(&c, *duty, *seconds)),
                Err(code) => code,
            }
        }
        HwCommand::Leds { config } => match load(config) {
            Ok(c) => hardware_result(super::checks::leds(&c)),
            Err(code) => code,
        },
        HwCommand::Stop { config } => match load(config) {
            Ok(c) => hardware_result(super::stop_motors(&c).map(|report| {
                for line in report {
                    println!("{line}");
                }
            })),
            Err(code) => code,
        },
    }
}
