//! `[vision]`: the image-processing half of the paper.

use serde::{Deserialize, Serialize};

use super::Validator;

/// Which colour masks find the markings.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum MaskMode {
    /// The paper: greyscale, then a threshold, restricted to where the line can be.
    Grey,
    /// HSV bands for yellow and white (dt-core's presets).
    Hsv,
    /// The HSV bands on colours balanced against the frame's own road, yellow before white.
    Adaptive,
}

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct VisionConfig {
    pub roi_top_fraction: f64,
    pub decimation: u32,
    pub mask: MaskMode,
    pub grey_threshold: u8,
    pub yellow_hsv_low: [u8; 3],
    pub yellow_hsv_high: [u8; 3],
    pub white_hsv_low: [u8; 3],
    pub white_hsv_high: [u8; 3],
    pub canny_low: u16,
    pub canny_high: u16,
    pub hough_rho_px: f64,
    pub hough_theta_deg: f64,
    pub hough_threshold: u32,
    pub hough_min_line_length_px: u32,
    pub hough_max_line_gap_px: u32,
    /// [left, right] fractions of the ROI width where the yellow centre line may be.
    pub yellow_region: [f64; 2],
    /// [left, right] fractions of the ROI width where the white edge line may be.
    pub white_region: [f64; 2],
    /// Keep, in each row, only the first white run right of the yellow line
    /// ([`NearestWhite`](crate::vision::nearest_white::NearestWhite)): a light floor beyond the
    /// road's edge is not the lane's. The paper's mode has no such step.
    pub nearest_white_only: bool,
    /// Keep a row's run of white only if one of its ends is a sharp step
    /// ([`WhiteContrast`](crate::vision::white_contrast::WhiteContrast)): a glare spot is bright
    /// and colourless but fades out as a ramp. The paper's mode has no such step.
    pub white_contrast: bool,
    pub max_segments: usize,
    pub lane_width_m: f64,
    pub yellow_width_m: f64,
    pub white_width_m: f64,
    pub min_curve_span_m: f64,
    pub max_range_m: f64,
    /// Radii of the lane centre in a left and in a right bend \[m\].
    pub curve_radii_m: [f64; 2],
}

/// The most Hough segments a marking can keep per frame (capacity of the fixed-size list).
pub const MAX_SEGMENTS: usize = 256;

impl VisionConfig {
    pub(super) fn validate(&self, v: &mut Validator) {
        v.range("roi_top_fraction", self.roi_top_fraction, 0.0, 0.9);
        v.range("curve_radii_m[0]", self.curve_radii_m[0], 0.1, 5.0);
        v.range("curve_radii_m[1]", self.curve_radii_m[1], 0.1, 5.0);
        v.range("decimation", self.decimation, 1, 8);
        for (name, low, high) in [
            ("yellow_hsv", self.yellow_hsv_low, self.yellow_hsv_high),
            ("white_hsv", self.white_hsv_low, self.white_hsv_high),
        ] {
            v.range(&format!("{name}_low[0]"), low[0], 0, 180);
            v.range(&format!("{name}_high[0]"), high[0], 0, 180);
            for i in 0..3 {
                v.require(
                    &[&format!("{name}_high[{i}]"), &format!("{name}_low[{i}]")],
                    low[i] <= high[i],
                    high[i],
                    &format!("each high bound must be >= its low bound ({})", low[i]),
                );
            }
        }
        v.range("canny_low", self.canny_low, 0, 2040);
        v.range("canny_high", self.canny_high, 0, 2040);
        v.require(
            &["canny_high", "canny_low"],
            self.canny_low <= self.canny_high,
            self.canny_high,
            &format!("canny_high must be >= canny_low ({})", self.canny_low),
        );
        v.range("hough_rho_px", self.hough_rho_px, 0.1, 10.0);
        v.range("hough_theta_deg", self.hough_theta_deg, 0.1, 10.0);
        v.range("hough_threshold", self.hough_threshold, 1, 1000);
        v.range(
            "hough_min_line_length_px",
            self.hough_min_line_length_px,
            0,
            1000,
        );
        v.range("hough_max_line_gap_px", self.hough_max_line_gap_px, 0, 1000);
        for (name, region) in [
            ("yellow_region", self.yellow_region),
            ("white_region", self.white_region),
        ] {
            v.range(&format!("{name}[0]"), region[0], 0.0, 1.0);
            v.range(&format!("{name}[1]"), region[1], 0.0, 1.0);
            v.require(
                &[name],
                region[0] < region[1],
                format!("[{}, {}]", region[0], region[1]),
                "the left bound must be below the right bound",
            );
        }
        v.range("max_segments", self.max_segments, 1, MAX_SEGMENTS);
        v.range("lane_width_m", self.lane_width_m, 0.1, 0.5);
        v.range("yellow_width_m", self.yellow_width_m, 0.005, 0.1);
        v.range("white_width_m", self.white_width_m, 0.005, 0.1);
        v.range("min_curve_span_m", self.min_curve_span_m, 0.02, 1.0);
        v.range("max_range_m", self.max_range_m, 0.1, 3.0);
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use crate::config::Config;

    fn error(text: &str) -> String {
        Config::from_str_named(Path::new("v.toml"), text)
            .expect_err("must be rejected")
            .to_string()
    }

    #[test]
    fn regions_and_segment_capacity_are_checked() {
        let e = error("[vision]\nyellow_region = [0.6, 0.2]\n");
        assert!(
            e.contains("vision.yellow_region") && e.contains("left bound must be below"),
            "{e}"
        );
        let e = error("[vision]\nwhite_region = [0.4, 1.5]\n");
        assert!(e.contains("white_region[1]: 1.5 is out of range"), "{e}");
        let e = error("[vision]\nmax_segments = 300\n");
        assert!(e.contains("allowed 1..=256"), "{e}");
    }
}
