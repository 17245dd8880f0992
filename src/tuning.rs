//! Live tuning: settings changed while the loop drives, prepared off the loop and swapped in at
//! a cycle boundary.
//!
//! ```text
//!  view thread                               loop thread (Executor::step, after capture)
//!  changes ──▶ Config (the config's own      take(): try_lock, pending → Perceive::retune,
//!  validation) ──▶ Retune (colour tables      Decide::retune (field stores and swaps only),
//!  built here) ──▶ offer()  ── pending ──▶    logged with the cycle, give_back() ── applied ──▶
//!  collect() drops the old tables  ◀───────────────────────────────────────────────┘
//! ```
//!
//! Everything that allocates (parsing, validation, the colour classifier's 64 KiB table) happens
//! on the offering thread; the loop only moves a `Box` and swaps fields, and hands what it
//! swapped out back so that it is freed off the loop too. The loop never waits: it uses
//! `try_lock` and tries again next cycle. A change is the cumulative overlay of every tuned key
//! since the run started ([`Overlay`]), so the log records it as text and a replay rebuilds the
//! same configuration from the log's header and that text.

use std::path::Path;
use std::sync::Mutex;

use crate::config::{Config, ConfigError};
use crate::vision::colour::ColourMasks;

/// The keys live tuning may change: perception thresholds and regions, speeds and gains. Other
/// keys size buffers or describe the robot and need a restart.
pub const TUNABLE_KEYS: &[&str] = &[
    "vision.grey_threshold",
    "vision.yellow_hsv_low",
    "vision.yellow_hsv_high",
    "vision.white_hsv_low",
    "vision.white_hsv_high",
    "vision.canny_low",
    "vision.canny_high",
    "vision.hough_threshold",
    "vision.hough_min_line_length_px",
    "vision.hough_max_line_gap_px",
    "vision.yellow_region",
    "vision.white_region",
    "control.base_speed_mps",
    "control.min_speed_mps",
    "control.kp",
    "control.ki",
    "control.kd",
    "control.speed_error_gain",
    "control.speed_curvature_gain_m",
    "control.lookahead_m",
];

/// The longest overlay text a change may have \[bytes\] (it travels in one log record).
pub const MAX_OVERLAY_BYTES: usize = 4096;

/// The name a tuned configuration's problems are reported under.
const SOURCE_NAME: &str = "live tuning";

/// Why a change was refused.
#[derive(Debug, thiserror::Error)]
pub enum TuningError {
    #[error("{key}: not a setting that can change while driving (tunable: {})", TUNABLE_KEYS.join(", "))]
    NotTunable { key: String },
    #[error("{key}: {message}")]
    BadValue { key: String, message: String },
    /// The changed configuration broke one of the config's rules (`config check`'s messages).
    #[error("{}", problems.join("; "))]
    Invalid { problems: Vec<String> },
}

impl TuningError {
    fn from_config(e: ConfigError) -> TuningError {
        TuningError::Invalid {
            problems: e
                .problems
                .iter()
                .map(|p| {
                    if p.key.is_empty() {
                        p.message.clone()
                    } else {
                        format!("{}: {}", p.key, p.message)
                    }
                })
                .collect(),
        }
    }
}

/// Every key tuned since the run started, with its latest value (a TOML table of sections).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Overlay {
    table: toml::Table,
}

impl Overlay {
    /// Parse an overlay as the log records it.
    pub fn from_text(text: &str) -> Result<Overlay, TuningError> {
        let table: toml::Table = toml::from_str(text).map_err(|e| TuningError::BadValue {
            key: String::new(),
            message: format!("not valid TOML: {}", e.message().trim()),
        })?;
        let mut overlay = Overlay::default();
        for (section, keys) in &table {
            let Some(keys) = keys.as_table() else {
                return Err(TuningError::NotTunable {
                    key: section.clone(),
                });
            };
            for (key, value) in keys {
                overlay.set(&format!("{section}.{key}"), value.clone())?;
            }
        }
        Ok(overlay)
    }

    /// Set `key` ("section.name", one of [`TUNABLE_KEYS`]) to `value`.
    pub fn set(&mut self, key: &str, value: toml::Value) -> Result<(), TuningError> {
        let not_tunable = || TuningError::NotTunable { key: key.into() };
        if !TUNABLE_KEYS.contains(&key) {
            return Err(not_tunable());
        }
        let (section, name) = key.split_once('.').ok_or_else(not_tunable)?;
        self.table
            .entry(section)
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .expect("sections are tables")
            .insert(name.into(), value);
        Ok(())
    }

    pub fn is_empty(&self) -> bool {
        self.table.is_empty()
    }

    /// The overlay as a config overrides file (what the page saves and the log records).
    pub fn to_text(&self) -> String {
        toml::to_string(&self.table).expect("TOML values serialise")
    }

    /// `base` with this overlay laid over it, validated by the config's own rules.
    pub fn apply_to(&self, base: &Config) -> Result<Config, TuningError> {
        let mut merged: toml::Table =
            toml::from_str(&base.to_toml()).expect("a config's own TOML parses");
        for (section, keys) in &self.table {
            let target = merged
                .get_mut(section)
                .and_then(toml::Value::as_table_mut)
                .expect("tunable keys are in existing sections");
            for (k, v) in keys.as_table().expect("sections are tables") {
                target.insert(k.clone(), v.clone());
            }
        }
        let text = toml::to_string(&merged).expect("TOML values serialise");
        Config::from_str_named(Path::new(SOURCE_NAME), &text).map_err(TuningError::from_config)
    }
}

/// A change, ready to swap in: the configuration it makes and what perception needs prebuilt.
/// After the loop applied it, it holds what the loop swapped out (freed by [`TuningExchange`]'s
/// offering side).
pub struct Retune {
    pub config: Config,
    /// The overlay's text, for the log.
    pub overlay_text: String,
    /// The colour classifier for `config.vision` (the loop swaps it with its own).
    pub colour: ColourMasks,
    /// The ROI columns of each marking for `config.vision`'s regions, checked for the
    /// pipeline's ROI width.
    pub regions: [std::ops::Range<usize>; 2],
}

impl Retune {
    /// The change `overlay` makes to `base`, validated, with the colour tables built, for a
    /// pipeline whose region of interest is `roi_width_px` wide.
    pub fn prepare(
        base: &Config,
        overlay: &Overlay,
        roi_width_px: usize,
    ) -> Result<Retune, TuningError> {
        let config = overlay.apply_to(base)?;
        let regions =
            crate::vision::pipeline::regions(&config.vision, roi_width_px).map_err(|e| {
                TuningError::Invalid {
                    problems: vec![format!("vision.yellow_region/white_region: {e}")],
                }
            })?;
        let overlay_text = overlay.to_text();
        if overlay_text.len() > MAX_OVERLAY_BYTES {
            return Err(TuningError::BadValue {
                key: String::new(),
                message: format!(
                    "the changes take {} bytes as TOML; at most {MAX_OVERLAY_BYTES}",
                    overlay_text.len()
                ),
            });
        }
        Ok(Retune {
            colour: ColourMasks::new(&config.vision),
            config,
            overlay_text,
            regions,
        })
    }
}

#[derive(Default)]
struct Slots {
    /// Offered, not yet taken by the loop.
    pending: Option<Box<Retune>>,
    /// Applied by the loop, holding what it swapped out.
    applied: Option<Box<Retune>>,
    /// Changes the loop has applied so far.
    applied_count: u64,
}

/// The hand-over between the thread that prepares changes and the loop. See the module docs.
#[derive(Default)]
pub struct TuningExchange {
    slots: Mutex<Slots>,
}

impl TuningExchange {
    /// Offer a change (replacing one not yet taken); frees what the loop gave back. Not for
    /// the loop thread: it locks and frees.
    pub fn offer(&self, change: Box<Retune>) {
        let (old_pending, old_applied) = {
            let mut s = self.slots.lock().unwrap_or_else(|p| p.into_inner());
            (s.pending.replace(change), s.applied.take())
        };
        drop((old_pending, old_applied));
    }

    /// Free what the loop gave back; returns the number of changes applied so far.
    pub fn collect(&self) -> u64 {
        let (applied, count) = {
            let mut s = self.slots.lock().unwrap_or_else(|p| p.into_inner());
            (s.applied.take(), s.applied_count)
        };
        drop(applied);
        count
    }

    /// The loop's side: the pending change, if any and if the lock is free now. Never blocks,
    /// never allocates.
    pub fn take(&self) -> Option<Box<Retune>> {
        self.slots.try_lock().ok()?.pending.take()
    }

    /// The loop's side: hand an applied change back to be freed off the loop. Gives it back
    /// when the lock is busy or the last one was not collected yet (the loop keeps it and tries
    /// again next cycle). Never blocks, never allocates, never frees.
    pub fn give_back(&self, applied: Box<Retune>) -> Result<(), Box<Retune>> {
        let Ok(mut s) = self.slots.try_lock() else {
            return Err(applied);
        };
        if s.applied.is_some() {
            return Err(applied);
        }
        s.applied = Some(applied);
        s.applied_count += 1;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn roi_width() -> usize {
        320
    }

    #[test]
    fn an_overlay_changes_only_its_keys_and_round_trips_as_text() {
        let base = Config::default();
        let mut o = Overlay::default();
        o.set("vision.canny_low", toml::Value::Integer(42)).unwrap();
        o.set("control.kp", toml::Value::Float(3.5)).unwrap();
        let c = o.apply_to(&base).unwrap();
        assert_eq!(c.vision.canny_low, 42);
        assert_eq!(c.control.kp, 3.5);
        assert_eq!(c.vision.canny_high, base.vision.canny_high);
        assert_eq!(Overlay::from_text(&o.to_text()).unwrap(), o);
    }

    #[test]
    fn keys_that_size_buffers_are_refused_by_name() {
        let mut o = Overlay::default();
        let e = o
            .set("vision.decimation", toml::Value::Integer(1))
            .unwrap_err();
        assert!(
            e.to_string()
                .starts_with("vision.decimation: not a setting")
        );
        assert!(Overlay::from_text("[camera]\nwidth = 320\n").is_err());
    }

    #[test]
    fn a_value_the_config_refuses_is_refused_with_the_configs_message() {
        let mut o = Overlay::default();
        o.set("vision.canny_low", toml::Value::Integer(-5)).unwrap();
        let e = Retune::prepare(&Config::default(), &o, roi_width())
            .err()
            .unwrap();
        assert!(e.to_string().contains("vision.canny_low"), "{e}");
        // The same text as `config check` of an overrides file with that value.
        let file =
            Config::from_str_named(Path::new("f.toml"), "[vision]\ncanny_low = -5\n").unwrap_err();
        assert!(e.to_string().contains(&file.problems[0].message), "{e}");
    }

    #[test]
    fn a_region_too_narrow_for_the_pipeline_is_refused() {
        let mut o = Overlay::default();
        o.set(
            "vision.yellow_region",
            toml::Value::Array(vec![toml::Value::Float(0.1), toml::Value::Float(0.11)]),
        )
        .unwrap();
        let e = Retune::prepare(&Config::default(), &o, roi_width())
            .err()
            .unwrap();
        assert!(e.to_string().contains("yellow"), "{e}");
    }

    #[test]
    fn the_exchange_hands_one_change_over_and_back() {
        let x = TuningExchange::default();
        assert!(x.take().is_none());
        let mut o = Overlay::default();
        o.set("control.kd", toml::Value::Float(0.3)).unwrap();
        x.offer(Box::new(
            Retune::prepare(&Config::default(), &o, roi_width()).unwrap(),
        ));
        let r = x.take().expect("pending");
        assert!(x.take().is_none());
        assert!(x.give_back(r).is_ok());
        // A second one cannot be given back before the first is collected.
        x.offer(Box::new(
            Retune::prepare(&Config::default(), &o, roi_width()).unwrap(),
        ));
        // offer() collected the first: the next give_back succeeds.
        let r = x.take().unwrap();
        assert!(x.give_back(r).is_ok());
        x.offer(Box::new(
            Retune::prepare(&Config::default(), &o, roi_width()).unwrap(),
        ));
        let r = x.take().unwrap();
        let held = x.slots.lock().unwrap();
        let r = x.give_back(r).expect_err("the lock is held");
        drop(held);
        assert!(x.give_back(r).is_ok());
        assert_eq!(x.collect(), 3);
    }
}
