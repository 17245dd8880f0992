//! Stage 2d: where the road ends ahead, past a stop line: a white line across the robot's path.
//!
//! A three-way junction met from its stem has no road straight on: past the stop line lies the
//! crossing road, and past that its far white edge, across the path. The controller then turns
//! along its lane ([`crate::control::crossing`]) instead of crossing straight on. That edge lies
//! about a tile (0.585 m) past the stop line, beyond the region of interest, so this stage reads
//! its own band of frame rows: those that see the floor [`NEAR_M`]..[`FAR_M`] ahead on the
//! robot's axis, converted as the ROI is and tested with the masks' own white rule (on the
//! frame's balanced colours) across the same floor strip as the stop line ([`PathStrip`]), its
//! near edge traced as the stop line's is and required to run parallel to it. It runs only on
//! frames that see a stop line with a heading; elsewhere white across the path is a curve's
//! edge.

use std::sync::Arc;

use super::LineKind;
use super::across_path::PathStrip;
use super::colour::ColourMasks;
use super::floor_table::FloorTable;
use super::roi::RoiGeometry;
use crate::hal::{Frame, Projection};

/// The nearest floor ahead that the band sees \[m\]: past a stop line seen at its nearest.
pub const NEAR_M: f64 = 0.35;
/// The farthest \[m\]: the far edge of a crossing road seen from a stop line 0.3 m ahead. Farther
/// away a tape is a row or two high, and the floor beyond a four-way junction (the next
/// tile's edges converging) passes for a line across the path.
pub const FAR_M: f64 = 0.85;

/// The largest angle between the road end's near edge and the stop line's \[rad\]: both run
/// across the lane.
pub const MAX_ANGLE_TO_STOP_LINE_RAD: f32 = 0.15;

/// The band of frame rows ahead and what it holds.
#[derive(Clone, Debug)]
pub struct RoadEnd {
    band: RoiGeometry,
    strip: PathStrip,
    rgb: Vec<u8>,
}

impl RoadEnd {
    /// The band of `roi`'s frame (its format, at full resolution) that sees
    /// [`NEAR_M`]..[`FAR_M`] ahead through `camera`; `None` if the camera does not see that
    /// floor. Start-up only.
    pub fn new(camera: &Projection, roi: &RoiGeometry) -> Option<RoadEnd> {
        let row = |x_m: f64| camera.ground_to_pixel(x_m, 0.0).map(|(_, v)| v);
        let (top, bottom) = (row(FAR_M)?, row(NEAR_M)?);
        let frame_rows = (roi.top_row + roi.height * roi.decimation) as f64;
        if !(0.0..bottom).contains(&top) || top >= frame_rows {
            return None;
        }
        // Full resolution: a far tape is two or three rows high.
        let band = roi.band(top.floor() as u32..(bottom.ceil() as u32).min(frame_rows as u32));
        if band.height < 2 {
            return None;
        }
        let floor = Arc::new(FloorTable::new(camera, &band));
        Some(RoadEnd {
            strip: PathStrip::new(camera, floor, &band),
            rgb: vec![0; (band.width * band.height * 3) as usize],
            band,
        })
    }

    /// The floor distance ahead of the nearest white line across the robot's path in `frame`,
    /// by the white rule of `colour` (balanced for this frame), if its near edge runs within
    /// [`MAX_ANGLE_TO_STOP_LINE_RAD`] of the stop line's, whose heading is `stop_line_heading`:
    /// a lane's edge line seen from a robot pointing at it crosses the strip too, at the angle
    /// the robot points off the lane. `None` if there is no such line in the band. Budget: the
    /// band's conversion (~1 ns per pixel, 640×~70 at the default config), its strip's pixels
    /// and the edge's trace, ≤ 80 µs, on frames with a stop line only; no allocation.
    pub fn find(
        &mut self,
        frame: &Frame<'_>,
        colour: &ColourMasks,
        stop_line_heading: f32,
    ) -> Option<f32> {
        self.band.convert(frame, &mut self.rgb);
        let (rgb, width) = (&self.rgb, self.band.width as usize);
        let white = 1 << LineKind::White.index();
        let (distance_m, heading) = self.strip.line_across(|x, y| {
            let p = &rgb[(y * width + x) * 3..][..3];
            colour.classify(p[0], p[1], p[2]) & white != 0
        })?;
        ((heading? - stop_line_heading).abs() <= MAX_ANGLE_TO_STOP_LINE_RAD).then_some(distance_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::hal::PixelFormat;

    /// A 640×480 RGB frame of grey road with the floor points (x ahead, y left) for which
    /// `white` holds painted white, seen through `camera`.
    fn frame_painted(camera: &Projection, white: impl Fn(f64, f64) -> bool) -> Vec<u8> {
        let mut rgb = [50u8, 50, 55].repeat(640 * 480);
        for v in 0..480 {
            for u in 0..640 {
                if let Some((x, y)) = camera.pixel_to_ground(u as f64 + 0.5, v as f64 + 0.5)
                    && white(x, y)
                {
                    rgb[(v * 640 + u) * 3..][..3].copy_from_slice(&[235, 235, 230]);
                }
            }
        }
        rgb
    }

    /// What [`RoadEnd::find`] makes of the floor `white` paints, past a stop line that gives
    /// the heading `stop_line_heading`.
    fn find(white: impl Fn(f64, f64) -> bool, stop_line_heading: f32) -> Option<f32> {
        let cfg = Config::default();
        let camera = cfg.camera_projection(640, 480);
        let roi = RoiGeometry::new(640, 480, PixelFormat::Rgb24, 0.5, 2);
        let mut road_end = RoadEnd::new(&camera, &roi).expect("the default camera sees 1 m");
        let rgb = frame_painted(&camera, white);
        let frame = Frame::new(&rgb, 640, 480, 640 * 3, PixelFormat::Rgb24, 0, 0).unwrap();
        // The HSV bands as they are: the balance is the masks' business, tested there.
        let mut vision = cfg.vision.clone();
        vision.mask = crate::config::MaskMode::Hsv;
        road_end.find(&frame, &ColourMasks::new(&vision), stop_line_heading)
    }

    /// A white tape `[near, near + 0.05)` m ahead across the road, seen by a robot pointing
    /// `heading` rad left of the lane.
    fn line_across(near: f64, heading: f64) -> impl Fn(f64, f64) -> bool {
        let (sin, cos) = heading.sin_cos();
        move |x, y| (near..near + 0.05).contains(&(x * cos - y * sin)) && y.abs() < 0.3
    }

    #[test]
    fn a_white_line_across_the_path_is_found_at_its_near_edge() {
        for near in [0.45, 0.6, 0.8] {
            let found =
                find(line_across(near, 0.0), 0.0).unwrap_or_else(|| panic!("{near}: no line"));
            assert!((found as f64 - near).abs() < 0.03, "{near}: {found}");
        }
        let found = find(line_across(0.6, -0.1), -0.1).expect("seen at an angle");
        assert!((found as f64 - 0.6).abs() < 0.03, "{found}");
    }

    #[test]
    fn nothing_across_the_path_or_beyond_the_band_is_no_road_end() {
        assert_eq!(find(line_across(2.0, 0.0), 0.0), None);
        assert_eq!(find(line_across(0.95, 0.0), 0.0), None, "beyond the band");
        assert_eq!(find(line_across(0.1, 0.0), 0.0), None, "nearer");
    }

    #[test]
    fn the_lane_edge_ahead_of_a_robot_pointing_at_it_is_no_road_end() {
        // Pointing 0.17 rad right of the lane, the robot's axis meets the right edge line
        // (its inner border 12 cm right of the lane centre) 0.7 m ahead.
        let (sin, cos) = 0.17f64.sin_cos();
        let edge = |x: f64, y: f64| (-0.17..-0.12).contains(&(y * cos - x * sin));
        assert_eq!(find(edge, -0.17), None);
        // A line across, but not parallel to the stop line: not the crossing road's edge.
        assert_eq!(find(line_across(0.6, 0.0), -0.3), None);
        assert!(find(line_across(0.6, 0.0), -0.1).is_some());
    }
}
