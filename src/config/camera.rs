//! `[camera]`: what the camera delivers and where it sits on the robot.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::Validator;
use crate::hal::v4l2::CaptureMode;
use crate::hal::{CameraModel, PixelFormat};

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    pub width: u32,
    pub height: u32,
    pub fps: u32,
    #[serde(
        deserialize_with = "pixel_format",
        serialize_with = "pixel_format_name"
    )]
    pub pixel_format: PixelFormat,
    /// How the V4L2 camera hands frames to the loop: drain at the tick or a capture thread.
    #[serde(
        deserialize_with = "capture_mode",
        serialize_with = "capture_mode_name"
    )]
    pub capture: CaptureMode,
    pub mount_height_m: f64,
    pub pitch_deg: f64,
    pub yaw_deg: f64,
    pub forward_offset_m: f64,
    pub vertical_fov_deg: f64,
    pub distortion_k1: f64,
    pub distortion_k2: f64,
}

fn pixel_format_name<S: Serializer>(f: &PixelFormat, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(f.config_name())
}

fn pixel_format<'de, D: Deserializer<'de>>(d: D) -> Result<PixelFormat, D::Error> {
    let name = String::deserialize(d)?;
    PixelFormat::from_config_name(&name).ok_or_else(|| {
        let allowed: Vec<&str> = PixelFormat::ALL.iter().map(|f| f.config_name()).collect();
        serde::de::Error::custom(format!(
            "unknown pixel format {name:?}; allowed: {}",
            allowed.join(", ")
        ))
    })
}

fn capture_mode_name<S: Serializer>(m: &CaptureMode, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(m.config_name())
}

fn capture_mode<'de, D: Deserializer<'de>>(d: D) -> Result<CaptureMode, D::Error> {
    let name = String::deserialize(d)?;
    CaptureMode::from_config_name(&name).ok_or_else(|| {
        let allowed: Vec<&str> = CaptureMode::ALL.iter().map(|m| m.config_name()).collect();
        serde::de::Error::custom(format!(
            "unknown capture mode {name:?}; allowed: {}",
            allowed.join(", ")
        ))
    })
}

impl CameraConfig {
    pub(super) fn validate(&self, v: &mut Validator) {
        v.range("width", self.width, 16, 4096);
        v.range("height", self.height, 16, 4096);
        v.range("fps", self.fps, 1, 120);
        let (even_w, even_h) = self.pixel_format.needs_even();
        v.require(
            &["width", "pixel_format"],
            !even_w || self.width.is_multiple_of(2),
            self.width,
            "this pixel format needs an even width",
        );
        v.require(
            &["height", "pixel_format"],
            !even_h || self.height.is_multiple_of(2),
            self.height,
            "this pixel format needs an even height",
        );
        v.range("mount_height_m", self.mount_height_m, 0.02, 0.5);
        v.range("pitch_deg", self.pitch_deg, 0.0, 60.0);
        v.range("yaw_deg", self.yaw_deg, -30.0, 30.0);
        v.range("forward_offset_m", self.forward_offset_m, -0.2, 0.3);
        v.range("vertical_fov_deg", self.vertical_fov_deg, 20.0, 170.0);
        v.range("distortion_k1", self.distortion_k1, -1.0, 1.0);
        v.range("distortion_k2", self.distortion_k2, -1.0, 1.0);
    }

    /// The camera's geometry at the configured frame size (see `CameraModel`).
    pub fn model(&self) -> CameraModel {
        self.model_for_size(self.width, self.height)
    }

    /// The same camera delivering `width`×`height` frames (e.g. a pipe bridge with another size):
    /// the field of view is kept, so the focal length scales with the height.
    pub fn model_for_size(&self, width: u32, height: u32) -> CameraModel {
        CameraModel {
            yaw_rad: self.yaw_deg.to_radians(),
            ..CameraModel::from_fov(
                width,
                height,
                self.vertical_fov_deg.to_radians(),
                self.distortion_k1,
                self.distortion_k2,
                self.mount_height_m,
                self.forward_offset_m,
                self.pitch_deg.to_radians(),
            )
        }
    }
}
