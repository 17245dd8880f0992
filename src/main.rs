//! The `ducklane` command line. Parsing arguments, loading the configuration, building the chosen
//! world and running it; everything else lives in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use ducklane::config::{Config, ConfigError, DEFAULT_TOML};
use ducklane::exit::{self, OrExit};
use ducklane::logging::{self, LogFormat};
use ducklane::robot::cli::{self as robot_cli, HwCommand, RunArgs};

/// A failed allocation stops the wheels before the process aborts (`executor::alloc_guard`).
#[global_allocator]
static ALLOCATOR: ducklane::executor::alloc_guard::StopOnAllocFailure =
    ducklane::executor::alloc_guard::StopOnAllocFailure;

#[derive(Parser, Debug)]
#[command(
    name = "ducklane",
    version,
    about = "Lane-following autopilot for the Duckietown DB21M"
)]
struct Cli {
    /// Log line format.
    #[arg(long, value_enum, default_value = "pretty", global = true)]
    log_format: LogFormat,
    /// Log filter in RUST_LOG syntax (default: the RUST_LOG variable, else "info").
    #[arg(long, global = true)]
    log: Option<String>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Check or print configuration files.
    #[command(subcommand)]
    Config(ConfigCommand),
    /// The robot's Duckietown calibration in effect (`[calibration]`).
    #[command(subcommand)]
    Calibration(CalibrationCommand),
    /// Write simulator-rendered road frames to a V4L2 output device (hardware-in-the-loop VM).
    #[command(hide = true)]
    HilFeed(ducklane::dev::hil_feed::FeedArgs),
    /// Measure the V4L2 capture modes (drain, thread) side by side on a real device.
    #[command(hide = true)]
    HilCaptureBench(ducklane::dev::capture_bench::CaptureBenchArgs),
    /// Run the pipeline and controller on a recorded log in its recorded cycle times and report
    /// where the commands differ from the recorded ones.
    Replay {
        file: PathBuf,
        /// Configuration overrides [default: the ones recorded in the log's header].
        #[arg(long)]
        config: Option<PathBuf>,
        /// Write the comparison as JSON to this file.
        #[arg(long)]
        json: Option<PathBuf>,
        #[command(flatten)]
        view: ducklane::view::ViewArgs,
    },
    /// Export a log as a dataset: PNG frames in DIR/frames and their labels in DIR/labels.csv.
    Export {
        file: PathBuf,
        /// Output directory (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Scale frames to WxH (e.g. 160x120; each side 1..=4096) [default: the frame size].
        #[arg(long, value_parser = ducklane::record::export::parse_size)]
        size: Option<ducklane::record::export::ExportSize>,
        /// Export every Nth frame that has pixels (1 = all).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
        every: u32,
    },
    /// Drive the built-in Duckietown simulator and score the runs like the paper and AIDO.
    Sim(ducklane::sim::SimArgs),
    /// Drive the robot (or `--world pipe`: an external simulator); `--dry-run` checks every
    /// device and moves nothing.
    Run(RunArgs),
    /// Check the robot's hardware by hand (wheel polarity, LED order), or stop its wheels.
    #[command(subcommand)]
    Hw(HwCommand),
    /// Run lane detection on one PNG frame: a PNG per stage into --out, the estimate as JSON.
    Inspect {
        frame: PathBuf,
        /// Config file laid over the defaults (its [vision] and \[camera\] are used).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Directory for the stage images (created if missing).
        #[arg(long)]
        out: PathBuf,
    },
    /// Time each lane-detection stage and the whole pipeline per frame, beside the memory floor.
    Bench {
        /// Directory of PNG frames (default: frames rendered at the configured camera).
        #[arg(long)]
        frames: Option<PathBuf>,
        /// Number of timed frames (after 20 warm-up frames).
        #[arg(long, default_value_t = 1000)]
        frames_count: usize,
        /// Config file laid over the defaults.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Write the rendered frames as PNG into this directory (for tools/bench-vs-opencv).
        #[arg(long)]
        save_frames: Option<PathBuf>,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand, Debug)]
enum CalibrationCommand {
    /// The effective camera and kinematics, where each value came from, and the floor point of
    /// a grid of image pixels (to check the projection against the mat with a ruler).
    Show {
        #[arg(long)]
        config: Option<PathBuf>,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Render what the configured camera sees of Duckietown's extrinsic calibration board,
    /// placed as Duckietown's procedure places it (a test frame for
    /// tools/calibration/extrinsic.py).
    Board {
        #[arg(long)]
        config: Option<PathBuf>,
        /// The PNG to write.
        #[arg(long)]
        out: PathBuf,
        /// Also write the [camera] model as Duckietown calibration files under this directory
        /// (robot "sim"): the truth the helper should recover.
        #[arg(long)]
        truth: Option<PathBuf>,
    },
}

#[derive(Subcommand, Debug)]
enum ConfigCommand {
    /// Validate FILE (laid over the defaults); exit 0 if good, 2 with every problem if not.
    Check { file: PathBuf },
    /// Print the complete default configuration, with units and ranges as comments.
    Default,
}

fn main() -> ExitCode {
    let parsed = Cli::command()
        .try_get_matches()
        .and_then(|m| Cli::from_arg_matches(&m).map(|cli| (m, cli)));
    let (matches, cli) = match parsed {
        Ok(parsed) => parsed,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { exit::USAGE as u8 } else { 0 });
        }
    };
    if let Err(e) = logging::init(cli.log_format, cli.log.as_deref()) {
        eprintln!("ducklane: {e:#}");
        return ExitCode::from(exit::USAGE as u8);
    }
    // A malformed fault injection (a test's environment) is refused, not silently ignored.
    if let Err(e) = ducklane::hal::inject::from_environment() {
        eprintln!("ducklane: {e}");
        return ExitCode::from(exit::USAGE as u8);
    }
    // Commands that neither drive nor serve the live view end quietly when their reader
    // closes the pipe (`| head`).
    let serves_or_drives = match &cli.command {
        Command::Run(_) | Command::Hw(_) | Command::HilFeed(_) | Command::HilCaptureBench(_) => {
            true
        }
        Command::Sim(args) => args.view.view.is_some(),
        Command::Replay { view, .. } => view.view.is_some(),
        _ => false,
    };
    if !serves_or_drives {
        exit::end_quietly_on_closed_stdout();
    }
    // The subcommand's name as typed (a subcommand is required, so there is one).
    let name = matches.subcommand_name().unwrap_or_default();
    let outcome = match cli.command {
        Command::Sim(args) => ducklane::sim::run(args),
        Command::Config(ConfigCommand::Default) => {
            print!("{DEFAULT_TOML}");
            Ok(exit::OK)
        }
        Command::Config(ConfigCommand::Check { file }) => {
            Config::load(&file).or_exit(exit::USAGE).map(|_| {
                println!("{}: ok", file.display());
                exit::OK
            })
        }
        Command::Calibration(CalibrationCommand::Show { config, json }) => {
            Config::load_or_default(config.as_deref())
                .or_exit(exit::USAGE)
                .map(|c| {
                    let report = ducklane::calibration::show::report(&c);
                    let text = if json {
                        format!("{report:#}\n")
                    } else {
                        ducklane::calibration::show::text(&report)
                    };
                    print!("{text}");
                    exit::OK
                })
        }
        Command::Calibration(CalibrationCommand::Board { config, out, truth }) => {
            Config::load_or_default(config.as_deref())
                .or_exit(exit::USAGE)
                .and_then(|c| {
                    ducklane::calibration::board::run(&c, &out, truth.as_deref())
                        .or_exit(exit::USAGE)
                })
                .map(|()| exit::OK)
        }
        Command::HilFeed(args) => ducklane::dev::hil_feed::run(&args),
        Command::HilCaptureBench(args) => ducklane::dev::capture_bench::run(&args),
        Command::Run(args) => robot_cli::run(&args),
        Command::Replay {
            file,
            config,
            json,
            view,
        } => ducklane::lockstep::replay::run(&file, config.as_deref(), json.as_deref(), &view),
        Command::Export {
            file,
            out,
            size,
            every,
        } => ducklane::record::export::run(&file, &out, size, every),
        Command::Hw(cmd) => robot_cli::hw(&cmd),
        Command::Inspect { frame, config, out } => {
            ducklane::vision::inspect::run(&frame, config.as_deref(), &out)
                .or_exit(exit::USAGE)
                .map(|()| exit::OK)
        }
        Command::Bench {
            frames,
            frames_count,
            config,
            save_frames,
            json,
        } => ducklane::dev::bench::run(&ducklane::dev::bench::BenchOptions {
            frames_dir: frames,
            save_frames,
            config,
            frames_count,
            json,
        })
        .or_exit(exit::USAGE)
        .map(|()| exit::OK),
    };
    // Every failure is printed here, once, after the subcommand's name; a configuration error
    // begins with its file:line:column, as a compiler's does, so an editor can jump to it.
    let code = outcome.unwrap_or_else(|f| {
        if f.error.downcast_ref::<ConfigError>().is_some() {
            eprintln!("{}", f.message());
        } else {
            eprintln!("ducklane {name}: {}", f.message());
        }
        f.code
    });
    ExitCode::from(code as u8)
}
