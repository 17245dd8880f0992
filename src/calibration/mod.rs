//! The robot's Duckietown calibration files, read as Duckietown's tools write them on the robot:
//! `DIR/camera_intrinsic/ROBOT.yaml` (ROS camera_info), `DIR/camera_extrinsic/ROBOT.yaml` (the
//! ground homography) and `DIR/kinematics/ROBOT.yaml` (gain, trim, baseline, radius, k, limit).
//! As Duckietown does, a robot without its own file uses `default.yaml` in the same folder, and
//! the log says so. Every error names the file, the line and the key. Start-up only.

pub mod board;
pub mod pose;
pub mod show;
mod yaml;

use std::fmt;
use std::path::{Path, PathBuf};

use crate::config::KinematicsConfig;
use crate::hal::calibrated_camera::CalibratedCamera;
use yaml::{Node, Value};

/// A calibration error: the file, the 1-based line (when known), the key and what is wrong.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibrationError {
    pub file: PathBuf,
    pub line: Option<usize>,
    pub key: String,
    pub message: String,
}

impl fmt::Display for CalibrationError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(l) = self.line {
            write!(f, ":{l}")?;
        }
        if !self.key.is_empty() {
            write!(f, ": {}", self.key)?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for CalibrationError {}

/// Which file a calibration came from, and whether it was the robot's own.
#[derive(Clone, Debug, PartialEq)]
pub struct Source {
    pub file: PathBuf,
    /// `default.yaml` was used because the robot has no file of its own.
    pub fallback: bool,
}

/// The robot's calibration: its camera and its kinematics, with where each came from.
#[derive(Clone, Debug, PartialEq)]
pub struct Calibration {
    pub camera: CalibratedCamera,
    pub intrinsic: Source,
    pub extrinsic: Source,
    pub kinematics: Kinematics,
    pub kinematics_source: Source,
}

/// Duckietown's kinematics keys, as written (`v_max` and `omega_max` only where present).
#[derive(Clone, Debug, PartialEq)]
pub struct Kinematics {
    pub gain: f64,
    pub trim: f64,
    pub baseline: f64,
    pub radius: f64,
    pub k: f64,
    pub limit: f64,
    pub v_max: Option<f64>,
    pub omega_max: Option<f64>,
}

impl Kinematics {
    /// `base` with these values in place of its own.
    pub fn apply_to(&self, base: &KinematicsConfig) -> KinematicsConfig {
        KinematicsConfig {
            gain: self.gain,
            trim: self.trim,
            k: self.k,
            radius_m: self.radius,
            baseline_m: self.baseline,
            limit: self.limit,
            v_max_mps: self.v_max.unwrap_or(base.v_max_mps),
            omega_max_radps: self.omega_max.unwrap_or(base.omega_max_radps),
            ..base.clone()
        }
    }
}

/// Read the calibration of `robot` under `dir`, for frames of `width`×`height`.
pub fn load(
    dir: &Path,
    robot: &str,
    width: u32,
    height: u32,
) -> Result<Calibration, CalibrationError> {
    let (intrinsic, intrinsic_text) = read(dir, "camera_intrinsic", robot)?;
    let (extrinsic, extrinsic_text) = read(dir, "camera_extrinsic", robot)?;
    let (kinematics_source, kinematics_text) = read(dir, "kinematics", robot)?;
    Ok(Calibration {
        camera: camera(
            (&intrinsic.file, &intrinsic_text),
            (&extrinsic.file, &extrinsic_text),
            width,
            height,
        )?,
        kinematics: kinematics(&kinematics_source.file, &kinematics_text)?,
        intrinsic,
        extrinsic,
        kinematics_source,
    })
}

/// The camera of an intrinsic and an extrinsic file, each (name for messages, text), for
/// frames of `width`×`height`.
pub fn camera(
    (intrinsic_file, intrinsic_text): (&Path, &str),
    (extrinsic_file, extrinsic_text): (&Path, &str),
    width: u32,
    height: u32,
) -> Result<CalibratedCamera, CalibrationError> {
    let doc = Document::parse(intrinsic_file, intrinsic_text)?;
    let image_width = doc.number("image_width")?;
    let image_height = doc.number("image_height")?;
    for (key, value, frame) in [
        ("image_width", image_width, width),
        ("image_height", image_height, height),
    ] {
        if value != frame as f64 {
            return Err(doc.error_at(
                key,
                format!("{value} does not match the camera's frame ({width}x{height} in [camera]); calibrate at the frame size ducklane captures"),
            ));
        }
    }
    let model = doc.text("distortion_model")?;
    if model != "plumb_bob" {
        return Err(doc.error_at(
            "distortion_model",
            format!("{model:?} is not supported; Duckietown's calibration writes \"plumb_bob\""),
        ));
    }
    let k = doc.matrix::<9>("camera_matrix", 3, 3)?;
    if k[0] <= 0.0 || k[4] <= 0.0 {
        return Err(doc.error_at(
            "camera_matrix",
            "focal lengths (data[0], data[4]) must be positive",
        ));
    }
    let d = doc.matrix::<5>("distortion_coefficients", 1, 5)?;
    let r = doc.matrix::<9>("rectification_matrix", 3, 3)?;
    let p = doc.matrix::<12>("projection_matrix", 3, 4)?;

    let doc = Document::parse(extrinsic_file, extrinsic_text)?;
    let h = doc.numbers::<9>("homography")?;
    let camera = CalibratedCamera {
        width,
        height,
        k,
        d,
        r,
        p,
        h,
    };
    if camera.homography_conditioning().abs() < 1e-12 {
        return Err(doc.error_at("homography", "singular: it maps the image onto a line"));
    }
    let ahead = camera.pixel_to_ground(width as f64 / 2.0, height as f64 - 1.0);
    if !ahead.is_some_and(|(x, _)| x > 0.0) {
        return Err(doc.error_at(
            "homography",
            "the bottom centre of the image does not land on the floor ahead of the robot",
        ));
    }
    Ok(camera)
}

/// Duckietown's kinematics constants from a kinematics file's (name for messages, text).
pub fn kinematics(file: &Path, text: &str) -> Result<Kinematics, CalibrationError> {
    let doc = Document::parse(file, text)?;
    let positive = |key: &str, max: f64| -> Result<f64, CalibrationError> {
        let v = doc.number(key)?;
        if v > 0.0 && v <= max {
            Ok(v)
        } else {
            Err(doc.error_at(key, format!("{v} is out of range; allowed (0, {max}]")))
        }
    };
    let optional = |key: &str| doc.root.get(key).map(|_| doc.number(key)).transpose();
    let trim = doc.number("trim")?;
    if !(-1.0..=1.0).contains(&trim) {
        return Err(doc.error_at("trim", format!("{trim} is out of range; allowed -1..=1")));
    }
    let kinematics = Kinematics {
        gain: positive("gain", 5.0)?,
        trim,
        baseline: positive("baseline", 0.3)?,
        radius: positive("radius", 0.1)?,
        k: positive("k", 100.0)?,
        limit: positive("limit", 1.0)?,
        v_max: optional("v_max")?,
        omega_max: optional("omega_max")?,
    };
    Ok(kinematics)
}

/// `DIR/KIND/ROBOT.yaml`, else `DIR/KIND/default.yaml` (Duckietown's fallback).
fn read(dir: &Path, kind: &str, robot: &str) -> Result<(Source, String), CalibrationError> {
    let own = dir.join(kind).join(format!("{robot}.yaml"));
    let fallback = dir.join(kind).join("default.yaml");
    for (file, is_fallback) in [(own.clone(), false), (fallback, true)] {
        match read_bounded(&file) {
            Ok(text) => {
                if is_fallback {
                    tracing::warn!(
                        file = %file.display(),
                        "no {kind} calibration for robot {robot:?} ({} missing): using Duckietown's default",
                        own.display()
                    );
                }
                return Ok((
                    Source {
                        file,
                        fallback: is_fallback,
                    },
                    text,
                ));
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => {
                return Err(CalibrationError {
                    file,
                    line: None,
                    key: String::new(),
                    message: format!("cannot read it: {e}"),
                });
            }
        }
    }
    Err(CalibrationError {
        file: own,
        line: None,
        key: String::new(),
        message: format!("missing, and so is default.yaml beside it (no {kind} calibration)"),
    })
}

/// Calibration files are a few hundred bytes; a larger one is not one (and a device or a pipe
/// named like one must not be read without end).
const MAX_FILE_BYTES: u64 = 64 * 1024;

fn read_bounded(file: &Path) -> std::io::Result<String> {
    use std::io::Read;
    let mut text = String::new();
    std::fs::File::open(file)?
        .take(MAX_FILE_BYTES + 1)
        .read_to_string(&mut text)?;
    if text.len() as u64 > MAX_FILE_BYTES {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("longer than {MAX_FILE_BYTES} bytes: not a calibration file"),
        ));
    }
    Ok(text)
}

/// A parsed calibration file and its name, for messages.
struct Document<'a> {
    file: &'a Path,
    root: Node,
}

impl<'a> Document<'a> {
    fn parse(file: &'a Path, text: &str) -> Result<Document<'a>, CalibrationError> {
        let root = yaml::parse(text).map_err(|e| CalibrationError {
            file: file.to_path_buf(),
            line: Some(e.line),
            key: String::new(),
            message: e.message,
        })?;
        if !matches!(root.value, Value::Mapping(_)) {
            return Err(CalibrationError {
                file: file.to_path_buf(),
                line: Some(root.line),
                key: String::new(),
                message: "expected a mapping of keys".into(),
            });
        }
        Ok(Document { file, root })
    }

    fn error(
        &self,
        line: Option<usize>,
        key: &str,
        message: impl Into<String>,
    ) -> CalibrationError {
        CalibrationError {
            file: self.file.to_path_buf(),
            line,
            key: key.to_owned(),
            message: message.into(),
        }
    }

    fn error_at(&self, key: &str, message: impl Into<String>) -> CalibrationError {
        let line = self.path(key).map(|n| n.line);
        self.error(line, key, message)
    }

    /// The node at a dotted key path (`camera_matrix.data`).
    fn path(&self, key: &str) -> Option<&Node> {
        key.split('.').try_fold(&self.root, |n, k| n.get(k))
    }

    fn node(&self, key: &str) -> Result<&Node, CalibrationError> {
        self.path(key)
            .ok_or_else(|| self.error(None, key, "missing"))
    }

    fn text(&self, key: &str) -> Result<&str, CalibrationError> {
        match &self.node(key)?.value {
            Value::Scalar(s) => Ok(s),
            _ => Err(self.error_at(key, "expected a single value")),
        }
    }

    fn scalar_number(&self, node: &Node, key: &str) -> Result<f64, CalibrationError> {
        let Value::Scalar(s) = &node.value else {
            return Err(self.error(Some(node.line), key, "expected a number"));
        };
        s.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| {
                self.error(
                    Some(node.line),
                    key,
                    format!("{s:?} is not a finite number"),
                )
            })
    }

    fn number(&self, key: &str) -> Result<f64, CalibrationError> {
        self.scalar_number(self.node(key)?, key)
    }

    /// A sequence of exactly N numbers.
    fn numbers<const N: usize>(&self, key: &str) -> Result<[f64; N], CalibrationError> {
        let node = self.node(key)?;
        let Value::Sequence(items) = &node.value else {
            return Err(self.error(
                Some(node.line),
                key,
                format!("expected a list of {N} numbers"),
            ));
        };
        if items.len() != N {
            return Err(self.error(
                Some(node.line),
                key,
                format!("{} numbers; expected {N}", items.len()),
            ));
        }
        let mut out = [0.0; N];
        for (o, item) in out.iter_mut().zip(items) {
            *o = self.scalar_number(item, key)?;
        }
        Ok(out)
    }

    /// A camera_info matrix: `{rows, cols, data}` with the given shape.
    fn matrix<const N: usize>(
        &self,
        key: &str,
        rows: usize,
        cols: usize,
    ) -> Result<[f64; N], CalibrationError> {
        for (k, want) in [("rows", rows), ("cols", cols)] {
            let sub = format!("{key}.{k}");
            let got = self.number(&sub)?;
            if got != want as f64 {
                return Err(self.error_at(&sub, format!("{got}; expected {want}")));
            }
        }
        self.numbers::<N>(&format!("{key}.data"))
    }
}

#[cfg(test)]
mod tests;
