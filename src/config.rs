//! The one typed configuration.
//!
//! ## Layers
//! `config/default.toml` is compiled into the binary and is the single source of every default
//! (and of its documentation: `ducklane config default` prints it verbatim). A file given by the
//! user holds only the keys it changes and is laid on top of the defaults, key by key.
//!
//! ## Errors a user can act on
//! Loading is three passes, each of which reports *every* problem it finds, located as
//! `file:line:column: key: message`:
//! 1. TOML syntax (position from the parser);
//! 2. the merge: an unknown key (with the keys that are allowed there) or a value of the wrong
//!    TOML type (a string where a number belongs, ...);
//! 3. typed decoding (enumerations such as `mode = "fused"`) and range checks of every field
//!    (`rate_hz = -5`: "allowed 1..=200"), NaN included.
//!
//! Nothing here runs inside the control loop: loading allocates freely.

mod calibration;
mod camera;
mod control;
mod executor;
mod hardware;
mod kinematics;
mod sim;
mod view;
mod vision;

use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use toml::de::{DeTable, DeValue};

pub use calibration::CalibrationConfig;
pub use camera::CameraConfig;
pub use control::{ControlConfig, ControlMode};
pub use executor::ExecutorConfig;
pub use hardware::{GpioBackend, HardwareConfig};
pub use kinematics::KinematicsConfig;
pub use sim::SimConfig;
pub use view::ViewConfig;
pub use vision::{MAX_SEGMENTS, MaskMode, VisionConfig};

/// The text of `config/default.toml`, compiled in.
pub const DEFAULT_TOML: &str = include_str!("../config/default.toml");
/// How the compiled-in defaults are named in messages.
pub const DEFAULT_NAME: &str = "<built-in config/default.toml>";

/// Every setting ducklane has. See `config/default.toml` for units and ranges.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub camera: CameraConfig,
    pub vision: VisionConfig,
    pub control: ControlConfig,
    pub kinematics: KinematicsConfig,
    pub calibration: CalibrationConfig,
    pub executor: ExecutorConfig,
    pub hardware: HardwareConfig,
    pub sim: SimConfig,
    pub view: ViewConfig,
    /// The calibration files `[calibration]` names, read when the configuration is loaded;
    /// their kinematics are already in `kinematics`.
    #[serde(skip)]
    pub calibrated: Option<std::sync::Arc<crate::calibration::Calibration>>,
}

impl Default for Config {
    /// The compiled-in defaults. Panics only if `config/default.toml` itself is invalid, which
    /// the test suite rules out.
    fn default() -> Self {
        Config::from_layers(None).expect("config/default.toml is valid")
    }
}

/// `config/paper.toml`: the paper's whole algorithm as an overrides file.
pub const PAPER_TOML: &str = include_str!("../config/paper.toml");

impl Config {
    /// Switch to the paper's whole algorithm, as `config/paper.toml` states it: its controller
    /// and its image pipeline (crop the top half, greyscale and threshold, each marking in its
    /// half of the view). What `ducklane sim --mode paper` runs.
    pub fn use_paper_mode(&mut self) {
        self.control.mode = ControlMode::Paper;
        self.control.crossing_m = 0.0;
        self.vision.mask = MaskMode::Grey;
        self.vision.roi_top_fraction = 0.5;
        self.vision.yellow_region = [0.0, 0.5];
        self.vision.white_region = [0.5, 1.0];
        self.vision.nearest_white_only = false;
        self.vision.white_contrast = false;
    }

    /// Load `path` on top of the defaults.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = read_text(path)?;
        Config::from_layers(Some((path, &text)))
    }

    /// The defaults, with `path` laid over them when one is given (every subcommand's
    /// `--config`).
    pub fn load_or_default(path: Option<&Path>) -> Result<Config, ConfigError> {
        path.map_or_else(|| Ok(Config::default()), Config::load)
    }

    /// Parse overrides given as text (named `name` in messages) on top of the defaults.
    pub fn from_str_named(name: &Path, text: &str) -> Result<Config, ConfigError> {
        Config::from_layers(Some((name, text)))
    }

    fn from_layers(user: Option<(&Path, &str)>) -> Result<Config, ConfigError> {
        let default_src = Source {
            name: PathBuf::from(DEFAULT_NAME),
            text: DEFAULT_TOML,
        };
        let defaults = parse_table(&default_src)?;
        let mut merged: toml::Table = toml::from_str(DEFAULT_TOML).map_err(|e| {
            ConfigError::single(Problem {
                file: default_src.name.clone(),
                position: None,
                key: String::new(),
                message: e.to_string(),
            })
        })?;
        let user_src = user.map(|(name, text)| Source {
            name: name.to_path_buf(),
            text,
        });
        let mut user_table = None;
        if let Some(src) = &user_src {
            if src.text.trim().is_empty() {
                return Err(ConfigError::single(Problem {
                    file: src.name.clone(),
                    position: None,
                    key: String::new(),
                    message: "the file is empty: an overrides file needs at least one key \
                              (`ducklane config default` prints every key there is)"
                        .into(),
                }));
            }
            let table = parse_table(src)?;
            let mut problems = Vec::new();
            check_keys(&table, &defaults, "", src, &mut problems);
            if !problems.is_empty() {
                return Err(ConfigError { problems });
            }
            let values: toml::Table = toml::from_str(src.text).map_err(|e| {
                ConfigError::single(Problem {
                    file: src.name.clone(),
                    position: e.span().map(|s| Position::at(src.text, s.start)),
                    key: String::new(),
                    message: format!("not valid TOML: {}", e.message().trim()),
                })
            })?;
            merge_values(&mut merged, &values);
            user_table = Some(table);
        }
        // Locate a key path in the user's file first (that is where a value came from when it is
        // there), else in the defaults.
        let locate = |key: &str| -> (PathBuf, Option<Position>) {
            if let (Some(src), Some(table)) = (&user_src, &user_table)
                && let Some(pos) = find_key(table, key, src.text)
            {
                return (src.name.clone(), Some(pos));
            }
            (
                default_src.name.clone(),
                find_key(&defaults, key, DEFAULT_TOML),
            )
        };

        let config: Config =
            serde_path_to_error::deserialize(toml::Value::Table(merged)).map_err(|e| {
                let key = e.path().to_string();
                let (file, position) = locate(&key);
                ConfigError::single(Problem {
                    file,
                    position,
                    key,
                    message: e.into_inner().message().trim().to_string(),
                })
            })?;

        let mut v = Validator::default();
        config.validate(&mut v);
        if v.problems.is_empty() {
            let mut config = config;
            config.read_calibration()?;
            Ok(config)
        } else {
            let problems = v
                .problems
                .into_iter()
                .map(|(keys, message)| {
                    let key = keys
                        .iter()
                        .find(|k| {
                            matches!((&user_src, &user_table), (Some(src), Some(t))
                                if find_key(t, k, src.text).is_some())
                        })
                        .unwrap_or(&keys[0])
                        .clone();
                    let (file, position) = locate(&key);
                    Problem {
                        file,
                        position,
                        key,
                        message,
                    }
                })
                .collect();
            Err(ConfigError { problems })
        }
    }

    /// Read the calibration files `[calibration]` names (if any) and lay their kinematics over
    /// `[kinematics]`.
    fn read_calibration(&mut self) -> Result<(), ConfigError> {
        let Some((dir, robot)) = self.calibration.files() else {
            return Ok(());
        };
        let c = crate::calibration::load(&dir, &robot, self.camera.width, self.camera.height)
            .map_err(|e| {
                ConfigError::single(Problem {
                    file: e.file,
                    position: e.line.map(|line| Position { line, column: 1 }),
                    key: e.key,
                    message: e.message,
                })
            })?;
        self.kinematics = c.kinematics.apply_to(&self.kinematics);
        self.calibrated = Some(std::sync::Arc::new(c));
        Ok(())
    }

    /// Pixel ↔ floor for frames of `width`×`height`: the calibration's when there is one, else
    /// `[camera]`'s model.
    pub fn camera_projection(&self, width: u32, height: u32) -> crate::hal::Projection {
        match &self.calibrated {
            Some(c) => crate::hal::Projection::calibrated(c.camera.clone(), width),
            None => crate::hal::Projection::Model(self.camera.model_for_size(width, height)),
        }
    }

    /// The complete configuration as TOML (every key): what a log's header records, so a
    /// replay runs with exactly the settings of the recorded run.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("every config value is representable in TOML")
    }

    fn validate(&self, v: &mut Validator) {
        v.section("camera", |v| self.camera.validate(v));
        v.section("vision", |v| self.vision.validate(v));
        v.section("control", |v| self.control.validate(v));
        v.section("kinematics", |v| self.kinematics.validate(v));
        v.section("calibration", |v| self.calibration.validate(v));
        v.section("executor", |v| self.executor.validate(v));
        v.section("hardware", |v| self.hardware.validate(v));
        v.section("sim", |v| self.sim.validate(v));
        v.section("view", |v| self.view.validate(v));
    }
}

/// Line and column, both counted from 1 (columns in characters).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Position {
    pub line: usize,
    pub column: usize,
}

impl Position {
    fn at(text: &str, offset: usize) -> Position {
        let before = &text[..offset.min(text.len())];
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        let column = before[line_start..].chars().count() + 1;
        Position { line, column }
    }
}

/// One thing wrong with a configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct Problem {
    pub file: PathBuf,
    pub position: Option<Position>,
    /// Dotted key path (`executor.rate_hz`), empty for whole-file problems.
    pub key: String,
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(p) = self.position {
            write!(f, ":{}:{}", p.line, p.column)?;
        }
        if !self.key.is_empty() {
            write!(f, ": {}", self.key)?;
        }
        write!(f, ": {}", self.message)
    }
}

/// Every problem found in a configuration, one per line when displayed.
#[derive(Clone, Debug, PartialEq)]
pub struct ConfigError {
    pub problems: Vec<Problem>,
}

impl ConfigError {
    fn single(p: Problem) -> Self {
        ConfigError { problems: vec![p] }
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, p) in self.problems.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{p}")?;
        }
        Ok(())
    }
}

impl std::error::Error for ConfigError {}

struct Source<'a> {
    name: PathBuf,
    text: &'a str,
}

fn read_text(path: &Path) -> Result<String, ConfigError> {
    let whole_file = |message: String| {
        ConfigError::single(Problem {
            file: path.to_path_buf(),
            position: None,
            key: String::new(),
            message,
        })
    };
    let bytes = std::fs::read(path).map_err(|e| {
        whole_file(match e.kind() {
            std::io::ErrorKind::NotFound => "no such file".to_string(),
            _ => format!("cannot read the file: {e}"),
        })
    })?;
    String::from_utf8(bytes).map_err(|e| {
        let pos = Position::at(
            &String::from_utf8_lossy(e.as_bytes()),
            e.utf8_error().valid_up_to(),
        );
        ConfigError::single(Problem {
            file: path.to_path_buf(),
            position: Some(pos),
            key: String::new(),
            message: "not a text file: TOML must be UTF-8".into(),
        })
    })
}

fn parse_table<'a>(src: &Source<'a>) -> Result<DeTable<'a>, ConfigError> {
    DeTable::parse(src.text)
        .map(|t| t.into_inner())
        .map_err(|e| {
            ConfigError::single(Problem {
                file: src.name.clone(),
                position: e.span().map(|s| Position::at(src.text, s.start)),
                key: String::new(),
                message: format!("not valid TOML: {}", e.message().trim()),
            })
        })
}

/// TOML's name for the type of a value, for messages.
fn type_name(v: &DeValue<'_>) -> &'static str {
    match v {
        DeValue::String(_) => "a string",
        DeValue::Integer(_) => "an integer",
        DeValue::Float(_) => "a float",
        DeValue::Boolean(_) => "a boolean",
        DeValue::Datetime(_) => "a date-time",
        DeValue::Array(_) => "an array",
        DeValue::Table(_) => "a table",
    }
}

/// Whether `user` may replace `default`: same TOML type, except that an integer may stand for a
/// float (`rate_hz = 30`); arrays must match element by element type.
fn same_kind(user: &DeValue<'_>, default: &DeValue<'_>) -> bool {
    match (user, default) {
        (DeValue::Integer(_), DeValue::Float(_)) => true,
        (DeValue::Array(u), DeValue::Array(d)) => match d.first() {
            Some(d0) => u.iter().all(|x| same_kind(x.get_ref(), d0.get_ref())),
            None => true,
        },
        _ => core::mem::discriminant(user) == core::mem::discriminant(default),
    }
}

/// Keys that moved, and where to: an old file gets told the new place, not only "unknown".
const MOVED_KEYS: &[(&str, &str)] = &[(
    "control.actuation_delay_s",
    "it moved to [kinematics] actuation_delay_s, as the delay alone; the motors' lag after it \
     is [kinematics] motor_time_constant_s",
)];

/// Check `user` against `defaults`: every key must exist there, with a value of the same kind.
/// Problems are reported at their position in the user's file.
fn check_keys(
    user: &DeTable<'_>,
    defaults: &DeTable<'_>,
    prefix: &str,
    src: &Source<'_>,
    problems: &mut Vec<Problem>,
) {
    for (key, uval) in user {
        let path = if prefix.is_empty() {
            key.get_ref().to_string()
        } else {
            format!("{prefix}.{}", key.get_ref())
        };
        let Some(dval) = defaults.get(key.get_ref().as_ref()) else {
            let allowed: Vec<String> = defaults.keys().map(|k| k.get_ref().to_string()).collect();
            let place = if prefix.is_empty() {
                "at the top level".to_string()
            } else {
                format!("in [{prefix}]")
            };
            let message = match MOVED_KEYS.iter().find(|(from, _)| *from == path) {
                Some((_, to)) => format!("unknown key {place}: {to}"),
                None => format!("unknown key {place}; allowed: {}", allowed.join(", ")),
            };
            problems.push(Problem {
                file: src.name.clone(),
                position: Some(Position::at(src.text, key.span().start)),
                key: path,
                message,
            });
            continue;
        };
        match (uval.get_ref(), dval.get_ref()) {
            (DeValue::Table(ut), DeValue::Table(dt)) => check_keys(ut, dt, &path, src, problems),
            (u, d) if same_kind(u, d) => {}
            (u, d) => problems.push(Problem {
                file: src.name.clone(),
                position: Some(Position::at(src.text, uval.span().start)),
                key: path,
                message: format!(
                    "expected {}, found {} `{}`",
                    type_name(d),
                    type_name(u),
                    snippet(src.text, uval.span())
                ),
            }),
        }
    }
}

/// Lay `user` over `merged` (a copy of the defaults) key by key. An integer given where the
/// default is a float becomes that float. Keys and kinds were checked by [`check_keys`].
fn merge_values(merged: &mut toml::Table, user: &toml::Table) {
    for (key, uval) in user {
        match (merged.get_mut(key), uval) {
            (Some(toml::Value::Table(mt)), toml::Value::Table(ut)) => merge_values(mt, ut),
            (Some(slot @ toml::Value::Float(_)), toml::Value::Integer(i)) => {
                *slot = toml::Value::Float(*i as f64)
            }
            (Some(toml::Value::Array(ma)), toml::Value::Array(ua))
                if matches!(ma.first(), Some(toml::Value::Float(_))) =>
            {
                *ma = ua
                    .iter()
                    .map(|x| match x {
                        toml::Value::Integer(i) => toml::Value::Float(*i as f64),
                        other => other.clone(),
                    })
                    .collect();
            }
            (Some(slot), _) => *slot = uval.clone(),
            (None, _) => {
                merged.insert(key.clone(), uval.clone());
            }
        }
    }
}

/// The source text of a value, shortened for a message.
fn snippet(text: &str, span: std::ops::Range<usize>) -> String {
    let s = text.get(span).unwrap_or("").trim();
    if s.chars().count() > 40 {
        format!("{}…", s.chars().take(40).collect::<String>())
    } else {
        s.to_string()
    }
}

/// The position of the value of dotted `key` (`camera.width`, `vision.yellow_hsv_low[1]`).
fn find_key(table: &DeTable<'_>, key: &str, text: &str) -> Option<Position> {
    let mut parts = key.split('.').peekable();
    let mut table = table;
    while let Some(part) = parts.next() {
        let (name, index) = match part.split_once('[') {
            Some((n, rest)) => (n, rest.trim_end_matches(']').parse::<usize>().ok()),
            None => (part, None),
        };
        let value = table.get(name)?;
        if parts.peek().is_none() {
            let span = match (value.get_ref(), index) {
                (DeValue::Array(items), Some(i)) => items.get(i).map_or(value.span(), |x| x.span()),
                _ => value.span(),
            };
            return Some(Position::at(text, span.start));
        }
        match value.get_ref() {
            DeValue::Table(t) => table = t,
            _ => return Some(Position::at(text, value.span().start)),
        }
    }
    None
}

/// Collects range-check failures as (dotted key, message).
#[derive(Default)]
pub(crate) struct Validator {
    prefix: &'static str,
    /// (keys involved, message); the first key is where the problem is reported unless a later
    /// one is the key the user's file actually sets.
    problems: Vec<(Vec<String>, String)>,
}

impl Validator {
    fn section(&mut self, name: &'static str, f: impl FnOnce(&mut Validator)) {
        self.prefix = name;
        f(self);
    }

    fn key(&self, key: &str) -> String {
        format!("{}.{key}", self.prefix)
    }

    /// `value` must lie in `lo..=hi` (NaN never does).
    pub(crate) fn range<T: PartialOrd + fmt::Display + Copy>(
        &mut self,
        key: &str,
        value: T,
        lo: T,
        hi: T,
    ) {
        if !(value >= lo && value <= hi) {
            self.problems.push((
                vec![self.key(key)],
                format!("{value} is out of range; allowed {lo}..={hi}"),
            ));
        }
    }

    /// A constraint between fields: `ok` must hold. `keys[0]` holds `value`; the problem is
    /// reported at the first of `keys` that the user's file sets (that is the one to change).
    pub(crate) fn require(
        &mut self,
        keys: &[&str],
        ok: bool,
        value: impl fmt::Display,
        allowed: &str,
    ) {
        if !ok {
            self.problems.push((
                keys.iter().map(|k| self.key(k)).collect(),
                format!("{} = {value} is not allowed; {allowed}", self.key(keys[0])),
            ));
        }
    }
}

#[cfg(test)]
mod tests;
