//! Arguments of `ducklane run` and `ducklane hw`, and what they do (main.rs only dispatches).

use std::path::PathBuf;

use clap::{Args, Subcommand};

use crate::config::Config;
use crate::exit;

#[derive(Args, Debug)]
pub struct RunArgs {
    /// Configuration file laid over the defaults (e.g. config/db21m.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Open and check every device (camera frames, I2C, GPIO, encoders) without moving the
    /// wheels. For now the only mode: the control loop is not wired in yet.
    #[arg(long)]
    pub dry_run: bool,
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
        /// Length of each run [s], 0.1..=5.
        #[arg(long, default_value_t = 1.0)]
        seconds: f64,
    },
    /// Light each physical LED in turn (to check their order), then each status colour.
    Leds {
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
    if !args.dry_run {
        eprintln!(
            "ducklane run: only `--dry-run` is available in this build (the control loop is not \
             wired to the robot yet)"
        );
        return exit::USAGE;
    }
    match load(&args.config) {
        Ok(c) => hardware_result(super::checks::dry_run(&c)),
        Err(code) => code,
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
    }
}
