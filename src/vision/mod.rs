//! Lane detection: the image-processing half of Gupta & Easwaran's Algorithm 1, as kernels that
//! never allocate.
//!
//! ## Stages (one file each)
//! 1. [`roi`]: crop the top of the frame, decimate by an integer factor and convert the pixel
//!    format to RGB, all in the one pass that reads the frame (a Bayer 2×2 cell becomes one RGB
//!    pixel; YUYV is decoded as BT.601 limited range).
//! 2. [`colour`]: the marking masks: the paper's greyscale + threshold, or OpenCV-exact HSV bands
//!    for yellow and white (dt-core's presets). Each mask only covers the columns where its
//!    marking can be ([`crate::config::VisionConfig::yellow_region`]).
//! 3. [`blur`]: 5×5 Gaussian, bit-exact with OpenCV `GaussianBlur(ksize=5, sigma=0)`.
//! 4. [`canny`]: bit-exact with OpenCV `Canny(aperture 3, L1)`.
//! 5. [`hough`]: OpenCV `HoughLinesP`, same RNG and therefore the same segments.
//! 6. [`lines`]: segments → floor points (camera model) → a least-squares lane model per
//!    marking → heading, offset, curvature, the paper's angle and a confidence.
//!
//! [`pipeline::Pipeline`] owns every buffer, sized once from the config, and runs the stages
//! per frame. Stages 3-5 run once per marking on that marking's columns only, so restricting the
//! masks also halves the work. [`inspect`] shows each stage of one frame; `ducklane bench`
//! ([`crate::dev::bench`]) times them.
//!
//! ## Why not a crate
//! `imageproc` allocates its outputs every call and differs from OpenCV (L2 Canny with its own
//! blur, no probabilistic Hough); `fast_image_resize` allocates per call for everything but
//! nearest-neighbour (see [`roi`]). Each kernel here is a few dozen lines over preallocated
//! slices, checked bit for bit against OpenCV fixtures (`tests/vision_opencv_parity.rs`).

pub mod across_path;
pub mod blur;
pub mod canny;
pub mod colour;
pub mod floor_table;
pub mod hough;
pub mod inspect;
pub mod lane_model;
pub mod least_squares;
pub mod lines;
pub mod nearest_white;
pub mod pipeline;
pub mod pitch;
pub mod road_end;
pub mod roi;
pub mod spans;
pub mod white_contrast;

pub use hough::Segment;
pub use pipeline::{NoTimer, Pipeline, Stage, StageTimer};

use crate::hal::PixelFormat;

/// Why the pipeline refused a configuration or a frame. Small and `Copy`: the loop carries it
/// by value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum VisionError {
    #[error(
        "the frame is {got_width}x{got_height} {got_format} but the pipeline was built for \
         {width}x{height} {format}: build it with Pipeline::for_frame for this camera"
    )]
    FrameMismatch {
        width: u32,
        height: u32,
        format: PixelFormat,
        got_width: u32,
        got_height: u32,
        got_format: PixelFormat,
    },
    #[error(
        "the region of interest is only {width}x{height} px (need at least {min}x{min}): lower \
         vision.roi_top_fraction or vision.decimation"
    )]
    RoiTooSmall { width: u32, height: u32, min: u32 },
    #[error(
        "the {marking} region is only {width} px wide (need at least {min}): widen \
         vision.{marking}_region or lower vision.decimation"
    )]
    RegionTooNarrow {
        marking: &'static str,
        width: u32,
        min: u32,
    },
}

/// A greyscale (or mask) image borrowed as rows of `width` bytes, `stride` bytes apart. Kernels
/// take these so that a marking's column range of a larger buffer is processed in place.
#[derive(Clone, Copy, Debug)]
pub struct GreyView<'a> {
    pub data: &'a [u8],
    pub width: usize,
    pub height: usize,
    pub stride: usize,
}

impl<'a> GreyView<'a> {
    /// Row `y` (its `width` pixels).
    #[inline]
    pub fn row(&self, y: usize) -> &'a [u8] {
        &self.data[y * self.stride..y * self.stride + self.width]
    }
}

/// The mutable counterpart of [`GreyView`].
#[derive(Debug)]
pub struct GreyViewMut<'a> {
    pub data: &'a mut [u8],
    pub width: usize,
    pub height: usize,
    pub stride: usize,
}

impl GreyViewMut<'_> {
    #[inline]
    pub fn row_mut(&mut self, y: usize) -> &mut [u8] {
        &mut self.data[y * self.stride..y * self.stride + self.width]
    }
}

/// The two road markings perception looks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum LineKind {
    /// The dashed yellow centre line, on the robot's left.
    Yellow,
    /// The solid white edge line, on the robot's right.
    White,
}

impl LineKind {
    pub const BOTH: [LineKind; 2] = [LineKind::Yellow, LineKind::White];

    /// Index into per-marking arrays.
    pub const fn index(self) -> usize {
        self as usize
    }

    pub const fn name(self) -> &'static str {
        match self {
            LineKind::Yellow => "yellow",
            LineKind::White => "white",
        }
    }
}
