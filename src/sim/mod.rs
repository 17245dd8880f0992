//! `ducklane sim`: the autopilot against the built-in simulator, scored like the paper and AIDO.
//!
//! * [`world`]: the simulated world itself (map, renderer, physics, devices, metrics);
//! * [`episode`]: the world from the config, the start tiles, one run through the real
//!   executor, the series of runs;
//! * [`oracle`]: ground-truth perception, **for tests and tuning only**;
//! * [`report`]: the Figure 2 table and the JSON;
//! * [`plot`]: trajectories over the map.
//!
//! The paper's protocol: N runs (default 5) from start tiles about 3 tiles apart, each until the
//! robot leaves its lane (> 0.5 s out, or off the road) or time runs out (default 60 s).

pub mod episode;
pub mod oracle;
pub mod plot;
pub mod report;
pub mod world;

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};

pub use crate::compose::Perception;
pub use episode::{RunResult, SeriesSpec, run_episode, run_series};

use crate::config::{Config, ControlMode};
use crate::exit::{self, OrExit, Outcome};
use world::{Effects, Map, Track};

/// The maps shipped in `config/maps/`, compiled in so `--map NAME` works from any directory.
pub const BUILTIN_MAPS: [(&str, &str); 5] = [
    ("loop", include_str!("../../config/maps/loop.yaml")),
    (
        "small_loop",
        include_str!("../../config/maps/small_loop.yaml"),
    ),
    ("zigzag", include_str!("../../config/maps/zigzag.yaml")),
    ("town", include_str!("../../config/maps/town.yaml")),
    (
        "crossings",
        include_str!("../../config/maps/crossings.yaml"),
    ),
];

/// A map by built-in name or file path.
pub fn load_map(name: &str) -> Result<Map> {
    if let Some((_, text)) = BUILTIN_MAPS.iter().find(|(n, _)| *n == name) {
        return Map::parse(text).with_context(|| format!("built-in map {name}"));
    }
    let path = std::path::Path::new(name);
    if path.exists() {
        return Map::load(path).with_context(|| format!("map {}", path.display()));
    }
    let names: Vec<&str> = BUILTIN_MAPS.iter().map(|(n, _)| *n).collect();
    bail!(
        "no map {name:?}: give a built-in name ({}) or the path of a Duckietown map YAML file",
        names.join(", ")
    )
}

/// `ducklane sim` arguments.
#[derive(clap::Args, Debug)]
pub struct SimArgs {
    /// Built-in map name (loop, small_loop, zigzag, town, crossings) or a Duckietown map YAML file
    /// [default: `[sim] map`].
    #[arg(long)]
    pub map: Option<String>,
    /// Number of runs, each from a start tile about 3 tiles further along; 1..=100.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=100))]
    pub runs: u32,
    /// Length of each run \[s\]; 0 < s <= 3600.
    #[arg(long, default_value_t = 60.0)]
    pub seconds: f64,
    /// `paper`: the paper's whole algorithm, controller and image pipeline (as
    /// `config/paper.toml`); `fused`: the fused controller [default: `[control] mode`].
    #[arg(long, value_enum)]
    pub mode: Option<ControlMode>,
    /// Domain randomisation per run, seeded: alone, every effect; or a comma-separated list of
    /// colour, texture, light, floor, lens, mount, motors, start (`ducklane sim --list-effects`
    /// says what each varies) [default: none, or all with `[sim] randomize = true`].
    #[arg(long, num_args = 0..=1, default_missing_value = "all", value_parser = Effects::parse)]
    pub randomize: Option<Effects>,
    /// Print what each `--randomize` effect varies, and exit.
    #[arg(long)]
    pub list_effects: bool,
    /// Actuation delay of the simulated robot \[s\], 0..=1 [default: `[sim] actuation_delay_s`].
    #[arg(long, value_parser = crate::cli::in_range(0.0, 1.0))]
    pub delay: Option<f64>,
    /// Write the results as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Draw the trajectories over the map into this PNG file.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Configuration overrides (laid over the defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Record every cycle of each run to this log (`STEM.runK.EXT` when there are several runs).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Pace the simulation to the wall clock instead of running in virtual time.
    #[arg(long)]
    pub realtime: bool,
    /// Perception used to drive.
    #[arg(long, value_enum, default_value = "vision")]
    pub perception: Perception,
    /// With --realtime.
    #[command(flatten)]
    pub view: crate::view::ViewArgs,
}

/// Run `ducklane sim`; returns the process exit code: 0 when every run lasted its full time,
/// 1 (`exit::FAILED`) when a run ended early (left its lane or the road), 2 on bad arguments,
/// configuration or map.
pub fn run(args: SimArgs) -> Outcome {
    if args.list_effects {
        for (name, _, what) in Effects::NAMES {
            println!("{name:<8} {what}");
        }
        return Ok(exit::OK);
    }
    let series = drive_series(&args).or_exit(exit::USAGE)?;
    let early = series.runs.iter().filter(|r| r.ended != "time").count();
    if early == 0 {
        return Ok(exit::OK);
    }
    eprintln!(
        "ducklane sim: {early} of {} run(s) ended before {} s",
        series.runs.len(),
        series.seconds_per_run
    );
    Ok(exit::FAILED)
}

/// The series `args` asks for, driven, reported and written where asked.
fn drive_series(args: &SimArgs) -> Result<report::SeriesRecord> {
    let mut config = Config::load_or_default(args.config.as_deref())?;
    if !(args.seconds > 0.0 && args.seconds <= 3600.0) {
        bail!(
            "--seconds {} is out of range; allowed 0 < s <= 3600",
            args.seconds
        );
    }
    match args.mode {
        Some(ControlMode::Paper) => config.use_paper_mode(),
        Some(ControlMode::Fused) => config.control.mode = ControlMode::Fused,
        None => {}
    }
    let map_name = args.map.clone().unwrap_or_else(|| config.sim.map.clone());
    let track = Arc::new(Track::new(load_map(&map_name)?));
    let spec = SeriesSpec {
        runs: args.runs as usize,
        seconds: args.seconds,
        randomize: args.randomize.unwrap_or(Effects::NONE),
        delay_s: args.delay,
        realtime: args.realtime,
    };
    let effects = spec.effects(&config);
    if config.calibrated.is_some()
        && (effects.contains(Effects::LENS) || effects.contains(Effects::MOUNT))
    {
        bail!(
            "the simulated camera is the robot's Duckietown calibration ([calibration]): the lens \
             and mount effects vary the [camera] model, so leave them out of --randomize (and \
             [sim] randomize = false)"
        );
    }
    let perception = args.perception;
    let view = match &args.view.view {
        Some(_) if !args.realtime => bail!(
            "--view watches a run in real time: add --realtime (virtual time runs as fast as \
             the CPU allows)"
        ),
        Some(addr) => {
            let v = crate::view::Session::start(&config, addr, crate::view::WorldKind::Sim)?;
            v.set_map(&track.map);
            Some(v)
        }
        None => None,
    };
    let live = view.as_ref().map(|v| v.live()).unwrap_or_default();
    let bar = if std::io::stdout().is_terminal() && args.seconds * f64::from(args.runs) > 5.0 {
        indicatif::ProgressBar::new((args.seconds * f64::from(args.runs)) as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    let started = Instant::now();
    let results = run_series(
        &track,
        &config,
        &spec,
        perception,
        args.record.as_deref(),
        &live,
        &mut || bar.inc(1),
    )?;
    bar.finish_and_clear();
    let wall_s = started.elapsed().as_secs_f64();
    let mut series = report::SeriesRecord {
        map: map_name,
        mode: format!("{:?}", config.control.mode).to_lowercase(),
        perception: format!("{:?}", args.perception).to_lowercase(),
        seconds_per_run: args.seconds,
        randomize: spec.effects(&config).to_string(),
        actuation_delay_s: args.delay.unwrap_or(config.sim.actuation_delay_s),
        runs: results.iter().map(report::record).collect(),
        cumulative_survival_s: 0.0,
        cumulative_tiles: 0,
        total_out_of_lane_s: 0.0,
        mean_abs_offset_m: 0.0,
        speedup: 0.0,
    };
    report::summarise(&mut series);
    series.speedup = series.cumulative_survival_s / wall_s.max(1e-9);
    print!("{}", report::table(&series));
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&series)?;
        std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &args.plot {
        plot::plot(path, &track, &results)?;
    }
    Ok(series)
}
