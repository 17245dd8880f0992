//! Pixel ↔ floor for perception: the configured camera model, or a Duckietown calibration when
//! the robot has one ([`CalibratedCamera`], used at any frame size of the calibration's aspect
//! by scaling pixel coordinates). Start-up and per-segment use; not per pixel.
//!
//! Coordinates are continuous, as the camera model's: pixel (i, j) spans [i, i + 1) × [j, j + 1)
//! and its centre is (i + 0.5, j + 0.5). OpenCV and Duckietown put pixel (i, j)'s centre at
//! (i, j), so a calibration sees coordinates half a pixel less.

use crate::calibrated_camera::CalibratedCamera;
use crate::camera_model::CameraModel;

#[derive(Clone, Debug, PartialEq)]
pub enum Projection {
    Model(CameraModel),
    /// `scale` turns the frame's pixel coordinates into the calibration's.
    Calibrated {
        camera: Box<CalibratedCamera>,
        scale: f64,
    },
}

impl Projection {
    /// A calibrated camera seen in frames `width` px wide.
    pub fn calibrated(camera: CalibratedCamera, width: u32) -> Projection {
        let scale = camera.width as f64 / width as f64;
        Projection::Calibrated {
            camera: Box::new(camera),
            scale,
        }
    }

    /// The image size the projection's pixel coordinates are in.
    pub fn image_size(&self) -> (u32, u32) {
        match self {
            Projection::Model(m) => (m.width, m.height),
            Projection::Calibrated { camera, scale } => (
                (camera.width as f64 / scale).round() as u32,
                (camera.height as f64 / scale).round() as u32,
            ),
        }
    }

    /// The camera model, unless the projection is a calibration's.
    pub fn model(&self) -> Option<&CameraModel> {
        match self {
            Projection::Model(m) => Some(m),
            Projection::Calibrated { .. } => None,
        }
    }

    /// Where the ray through pixel (u, v) meets the floor, robot frame \[m\].
    pub fn pixel_to_ground(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        match self {
            Projection::Model(m) => m.pixel_to_ground(u, v),
            Projection::Calibrated { camera, scale } => {
                camera.pixel_to_ground(u * scale - 0.5, v * scale - 0.5)
            }
        }
    }

    /// The pixel that sees floor point (x, y), if it is in front of the camera.
    pub fn ground_to_pixel(&self, x_m: f64, y_m: f64) -> Option<(f64, f64)> {
        match self {
            Projection::Model(m) => m.ground_to_pixel(x_m, y_m),
            Projection::Calibrated { camera, scale } => camera
                .ground_to_pixel(x_m, y_m)
                .map(|(u, v)| ((u + 0.5) / scale, (v + 0.5) / scale)),
        }
    }
}
