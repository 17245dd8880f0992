//! The results of a series: a table laid out like the paper's Figure 2 (time/tiles per round and
//! cumulative), the per-run details, and the same as JSON.

use serde::Serialize;

use super::episode::RunResult;
use crate::sim::world::EndReason;

/// One run, as written to JSON.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct RunRecord {
    pub run: usize,
    pub start_tile: [usize; 2],
    pub survival_s: f64,
    pub tiles: u32,
    pub distance_m: f64,
    pub out_of_lane_s: f64,
    pub mean_abs_offset_m: f64,
    pub deadline_misses: u64,
    pub frames_dropped: u64,
    /// "time" (ran the full time), "left_lane", "off_road" or "no_progress" (no new tile for
    /// 15 s).
    pub ended: &'static str,
}

/// A series, as written to JSON.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct SeriesRecord {
    pub map: String,
    pub mode: String,
    pub perception: String,
    pub seconds_per_run: f64,
    /// The effects randomised: "none", "all" or a list (`ducklane sim --list-effects`).
    pub randomize: String,
    pub actuation_delay_s: f64,
    pub runs: Vec<RunRecord>,
    pub cumulative_survival_s: f64,
    pub cumulative_tiles: u32,
    pub total_out_of_lane_s: f64,
    /// Time-weighted over all runs.
    pub mean_abs_offset_m: f64,
    /// Simulated seconds per wall-clock second.
    pub speedup: f64,
}

pub fn record(r: &RunResult) -> RunRecord {
    let m = &r.metrics;
    RunRecord {
        run: r.run,
        start_tile: [r.start_tile.0, r.start_tile.1],
        survival_s: m.survival_s,
        tiles: m.tiles,
        distance_m: m.distance_m,
        out_of_lane_s: m.out_of_lane_s,
        mean_abs_offset_m: m.mean_abs_offset_m,
        deadline_misses: r.deadline_misses,
        frames_dropped: r.frames_dropped,
        ended: match m.ended {
            None => "time",
            Some(EndReason::LeftLane) => "left_lane",
            Some(EndReason::OffRoad) => "off_road",
            Some(EndReason::NoProgress) => "no_progress",
        },
    }
}

/// Totals over the runs.
pub fn summarise(series: &mut SeriesRecord) {
    let runs = &series.runs;
    series.cumulative_survival_s = runs.iter().map(|r| r.survival_s).sum();
    series.cumulative_tiles = runs.iter().map(|r| r.tiles).sum();
    series.total_out_of_lane_s = runs.iter().map(|r| r.out_of_lane_s).sum();
    let weighted: f64 = runs
        .iter()
        .map(|r| r.mean_abs_offset_m * r.survival_s)
        .sum();
    series.mean_abs_offset_m = if series.cumulative_survival_s > 0.0 {
        weighted / series.cumulative_survival_s
    } else {
        0.0
    };
}

/// The text report: Figure 2's row for this series, then one line per run.
pub fn table(s: &SeriesRecord) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "map {} · mode {} · perception {} · {} run(s) × {} s · delay {} s{}",
        s.map,
        s.mode,
        s.perception,
        s.runs.len(),
        s.seconds_per_run,
        s.actuation_delay_s,
        if s.randomize == "none" {
            String::new()
        } else {
            format!(" · randomized: {}", s.randomize)
        }
    );
    let _ = write!(out, "{:<14}", "Contestant");
    for r in &s.runs {
        let _ = write!(out, " | {:>10}", format!("Round {}", r.run));
    }
    let _ = writeln!(out, " | {:>11}", "Cumulative");
    let _ = write!(out, "{:<14}", format!("ducklane {}", s.mode));
    for r in &s.runs {
        let _ = write!(out, " | {:>10}", format!("{:.1}/{}", r.survival_s, r.tiles));
    }
    let _ = writeln!(
        out,
        " | {:>11}",
        format!("{:.1}/{}", s.cumulative_survival_s, s.cumulative_tiles)
    );
    let _ = writeln!(
        out,
        "(time survived [s] / tiles traversed, as in the paper's Figure 2; paper: 37.4/12)"
    );
    let _ = writeln!(
        out,
        "\n{:>3}  {:>7}  {:>8}  {:>5}  {:>9}  {:>10}  {:>11}  {:>6}  {:>7}  ended",
        "run",
        "start",
        "survival",
        "tiles",
        "distance",
        "out of ln",
        "mean |off|",
        "misses",
        "dropped"
    );
    for r in &s.runs {
        let _ = writeln!(
            out,
            "{:>3}  {:>7}  {:>7.1}s  {:>5}  {:>8.2}m  {:>9.2}s  {:>9.1}cm  {:>6}  {:>7}  {}",
            r.run,
            format!("{},{}", r.start_tile[0], r.start_tile[1]),
            r.survival_s,
            r.tiles,
            r.distance_m,
            r.out_of_lane_s,
            r.mean_abs_offset_m * 100.0,
            r.deadline_misses,
            r.frames_dropped,
            r.ended
        );
    }
    let _ = writeln!(
        out,
        "total: {:.1} s survived, {} tiles, {:.2} s out of lane, mean |offset| {:.1} cm; {:.0}x real time",
        s.cumulative_survival_s,
        s.cumulative_tiles,
        s.total_out_of_lane_s,
        s.mean_abs_offset_m * 100.0,
        s.speedup
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn totals_and_table_follow_the_runs() {
        let run = |n, survival_s, tiles| RunRecord {
            run: n,
            start_tile: [1, 2],
            survival_s,
            tiles,
            distance_m: 1.0,
            out_of_lane_s: 0.5,
            mean_abs_offset_m: 0.02,
            deadline_misses: 0,
            frames_dropped: 3,
            ended: "time",
        };
        let mut s = SeriesRecord {
            map: "loop".into(),
            mode: "fused".into(),
            perception: "oracle".into(),
            seconds_per_run: 60.0,
            randomize: "none".into(),
            actuation_delay_s: 0.1,
            runs: vec![run(1, 60.0, 30), run(2, 12.8, 4)],
            cumulative_survival_s: 0.0,
            cumulative_tiles: 0,
            total_out_of_lane_s: 0.0,
            mean_abs_offset_m: 0.0,
            speedup: 100.0,
        };
        summarise(&mut s);
        assert_eq!(s.cumulative_tiles, 34);
        assert!((s.cumulative_survival_s - 72.8).abs() < 1e-9);
        assert!((s.mean_abs_offset_m - 0.02).abs() < 1e-12);
        let t = table(&s);
        assert!(
            t.contains("60.0/30") && t.contains("12.8/4") && t.contains("72.8/34"),
            "{t}"
        );
    }
}
