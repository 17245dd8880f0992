//! Stage 2c: the red stop line across the robot's path, where an intersection begins.
//!
//! Duckietown paints a red line across each lane where it enters an intersection tile. Inside
//! the tile the lane has no markings of its own, and the white edges that are there turn into
//! the side roads: the controller crosses it on its lane filter's prediction instead
//! ([`crate::control::crossing`]), and the stop line tells it where the tile begins and, by its
//! angle, how the robot heads against the lane.
//!
//! Per ROI row, the pixels of a strip of floor straight ahead of the robot
//! ([`PATH_HALF_WIDTH_M`] either side of its axis, columns computed at start-up) are tested for
//! red on the frame's balanced colours ([`Balance`]: a red light tints the road as much as the
//! tape, and balancing takes the tint out of both). A row is on the line when at least half its
//! strip is; the line is the nearest run of [`MIN_ROWS`] such rows, and its distance the floor
//! distance of that run's nearest row. A red object beside the path, or another lane's stop
//! line, covers no strip.

use std::ops::Range;
use std::sync::Arc;

use super::colour::Balance;
use super::floor_table::FloorTable;
use super::least_squares::XOnY;
use super::roi::RoiGeometry;
use crate::hal::Projection;
use crate::lane::StopLine;

/// Half the width of the floor strip ahead that a stop line must cover \[m\]: well inside a
/// Duckietown lane's red line (the lane's width, ~20 cm) for a robot up to 5 cm off the centre.
pub const PATH_HALF_WIDTH_M: f64 = 0.04;

/// Half the width of floor across which the stop line's near edge is traced for its angle
/// \[m\]: inside a lane's red line (~0.2 m across the lane) for a robot up to 2 cm off centre.
pub const TRACE_HALF_WIDTH_M: f64 = 0.08;

/// Rows either side of the strip's near row searched, per column, for the near edge.
const TRACE_ROWS: usize = 12;

/// The fewest columns that the near edge's angle is fitted to, and how far out either side of
/// the axis they must reach \[m\]: an edge seen on one side only (the rest lost in glare) gives,
/// through a lens the calibration knows only roughly, the angle of a bent line's one end.
const MIN_TRACE_POINTS: usize = 6;
const MIN_TRACE_REACH_M: f64 = 0.05;
/// The largest standard deviation of a traced heading that is given \[rad\] (what the
/// controller takes it for).
const MAX_TRACE_HEADING_STD_RAD: f64 = 0.03;

/// The fewest consecutive rows that make a line: one row can be a glint or a compression
/// block.
pub const MIN_ROWS: usize = 2;

/// Per ROI row, the strip's columns and the floor distance ahead of the row.
#[derive(Clone, Debug)]
pub struct PathStrip {
    /// Per row: (first column, end column, floor distance ahead \[m\]); an empty range for rows
    /// that do not see the floor.
    rows: Vec<(u16, u16, f32)>,
    /// Per row, the columns of [`TRACE_HALF_WIDTH_M`] either side of the axis.
    trace_columns: Vec<(u16, u16)>,
    floor: Arc<FloorTable>,
}

impl PathStrip {
    /// The strip's columns per row of `roi`, from the camera's projection; `floor` is its table
    /// for `roi`. Start-up only.
    pub fn new(camera: &Projection, floor: Arc<FloorTable>, roi: &RoiGeometry) -> PathStrip {
        let d = roi.decimation as f64;
        let (u0, _) = roi.frame_point(0.0, 0.0);
        let centre = roi.width as f64 / 2.0;
        let (mut rows, mut trace_columns) = (Vec::new(), Vec::new());
        for y in 0..roi.height {
            let (u, v) = roi.frame_point(centre, y as f64 + 0.5);
            let Some((x_m, _)) = camera.pixel_to_ground(u, v) else {
                rows.push((0, 0, 0.0));
                trace_columns.push((0, 0));
                continue;
            };
            // Left of the axis is smaller columns.
            let columns = |half_width_m: f64| {
                [half_width_m, -half_width_m].map(|y_m| {
                    camera.ground_to_pixel(x_m, y_m).map_or(0, |(u, _)| {
                        ((u - u0) / d).clamp(0.0, roi.width as f64).round() as u16
                    })
                })
            };
            let [first, end] = columns(PATH_HALF_WIDTH_M);
            rows.push((first, end, x_m as f32));
            let [first, end] = columns(TRACE_HALF_WIDTH_M);
            trace_columns.push((first, end));
        }
        PathStrip {
            rows,
            trace_columns,
            floor,
        }
    }

    /// The nearest red stop line across the robot's path in `rgb` (the ROI, `width` px per
    /// row), seen through `balance`; `None` if there is none. Budget: the strip's pixels (~a
    /// quarter of the ROI's at the default config), three table loads and a few compares each,
    /// and the trace of the edge (a few hundred pixels, ≤ 40 floor projections), ≤ 25 µs per
    /// frame. No allocation.
    pub fn stop_line(&self, rgb: &[u8], width: usize, balance: &Balance) -> Option<StopLine> {
        let red = |x: usize, y: usize| {
            let p = &rgb[(y * width + x) * 3..][..3];
            is_red(balance.apply(p[0], p[1], p[2]))
        };
        let (distance_m, heading_rad) = self.line_across(red)?;
        Some(StopLine {
            distance_m,
            heading_rad,
            road_end_m: None,
        })
    }

    /// The heading from the angle of the near edge of the red line whose nearest strip row is
    /// `near_row`: per column of the trace's width, the lowest red pixel (with red above it)
    /// within [`TRACE_ROWS`] of that row, projected to the floor; the slope of floor distance
    /// against lateral position is the tangent of the heading. `None` when the points scatter
    /// too much about their line for the heading to be within [`MAX_TRACE_HEADING_STD_RAD`].
    fn trace_heading(&self, near_row: usize, red: &impl Fn(usize, usize) -> bool) -> Option<f32> {
        let (first, end) = self.trace_columns[near_row];
        let low = near_row.saturating_sub(TRACE_ROWS).max(1);
        let high = (near_row + TRACE_ROWS).min(self.rows.len() - 1);
        let mut fit = XOnY::default(); // floor distance on lateral position
        let (mut y_min, mut y_max) = (f64::MAX, f64::MIN);
        for x in (first as usize..end as usize).step_by(2) {
            let Some(edge) = (low..=high).rev().find(|&y| red(x, y) && red(x, y - 1)) else {
                continue;
            };
            // The edge is the lower border of that pixel.
            let Some((gx, gy)) = self.floor.ground(x as f64 + 0.5, edge as f64 + 1.0) else {
                continue;
            };
            fit.add(gx, gy);
            (y_min, y_max) = (y_min.min(gy), y_max.max(gy));
        }
        let reaches = y_min <= -MIN_TRACE_REACH_M && y_max >= MIN_TRACE_REACH_M;
        if fit.count() < MIN_TRACE_POINTS || !reaches {
            return None;
        }
        let (_, slope) = fit.line()?;
        // The slope's standard deviation from the residuals: an edge broken by glare or a
        // lens the calibration does not know scatters, and says nothing of the heading.
        (fit.slope_std(slope) / (1.0 + slope * slope) <= MAX_TRACE_HEADING_STD_RAD)
            .then_some(slope.atan() as f32)
    }

    /// The floor distance ahead of the nearest line across the strip whose pixels `on(x, y)`
    /// holds for, and the heading its near edge gives (see [`PathStrip::stop_line`], which
    /// finds red ones).
    pub fn line_across(&self, on: impl Fn(usize, usize) -> bool) -> Option<(f32, Option<f32>)> {
        let row = self.nearest_line(|y, columns| columns.filter(|&x| on(x, y)).count())?;
        Some((self.rows[row].2, self.trace_heading(row, &on)))
    }

    /// The nearest row of the nearest run of [`MIN_ROWS`] rows, from the bottom of the ROI up,
    /// of which `count(row, strip columns)` finds at least half the strip's pixels on the line.
    fn nearest_line(&self, mut count: impl FnMut(usize, Range<usize>) -> usize) -> Option<usize> {
        let mut run = 0;
        for (y, &(first, end, _)) in self.rows.iter().enumerate().rev() {
            let columns = first as usize..end as usize;
            let n = columns.len();
            if n >= 2 && 2 * count(y, columns) >= n {
                run += 1;
                if run == MIN_ROWS {
                    // The run's nearest row is below this one.
                    return Some(y + MIN_ROWS - 1);
                }
            } else {
                run = 0;
            }
        }
        None
    }
}

/// Whether a balanced colour is the stop line's red: red the largest channel and bright
/// (balanced road sits at 40, tape at 230), hue within ±20° of red (|G − B| at most a third of
/// the chroma: an orange duck or yellow tape has G far above B), HSV saturation at least 0.4
/// (pale pink glare on white tape is not red).
#[inline]
pub fn is_red([r, g, b]: [u8; 3]) -> bool {
    let (r, g, b) = (r as i32, g as i32, b as i32);
    let min = g.min(b);
    let chroma = r - min;
    r >= 100 && r > g && r > b && 3 * (g - b).abs() <= chroma && 5 * chroma >= 2 * r
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hal::PixelFormat;

    fn setup() -> (Projection, RoiGeometry) {
        let cfg = crate::config::Config::default();
        let camera = cfg.camera_projection(640, 480);
        let roi = RoiGeometry::new(640, 480, PixelFormat::Rgb24, 0.5, 2);
        (camera, roi)
    }

    /// A grey road ROI with the floor points (x ahead, y left) for which `inside` holds
    /// painted `colour`.
    fn road_painted(inside: impl Fn(f64, f64) -> bool, colour: [u8; 3]) -> Vec<u8> {
        let (camera, roi) = setup();
        let (w, h) = (roi.width as usize, roi.height as usize);
        let mut rgb = [60u8, 60, 60].repeat(w * h);
        for y in 0..h {
            for x in 0..w {
                let (u, v) = roi.frame_point(x as f64 + 0.5, y as f64 + 0.5);
                if let Some((gx, gy)) = camera.pixel_to_ground(u, v)
                    && inside(gx, gy)
                {
                    rgb[(y * w + x) * 3..][..3].copy_from_slice(&colour);
                }
            }
        }
        rgb
    }

    /// [`road_painted`] with the floor band `[near, far)` m ahead, across `half_width` m either
    /// side of the axis.
    fn road_with_band(near: f64, far: f64, half_width: f64, colour: [u8; 3]) -> Vec<u8> {
        road_painted(
            |x, y| (near..far).contains(&x) && y.abs() <= half_width,
            colour,
        )
    }

    fn find(rgb: &[u8]) -> Option<StopLine> {
        let (camera, roi) = setup();
        let strip = PathStrip::new(&camera, Arc::new(FloorTable::new(&camera, &roi)), &roi);
        let mut balance = Balance::identity([20, 40]);
        balance.estimate(rgb, roi.width as usize);
        strip.stop_line(rgb, roi.width as usize, &balance)
    }

    #[test]
    fn a_red_line_across_the_lane_is_found_at_its_near_edge_square_to_the_lane() {
        let rgb = road_with_band(0.25, 0.30, 0.10, [200, 40, 50]);
        let line = find(&rgb).expect("a stop line");
        assert!((line.distance_m - 0.25).abs() < 0.01, "{line:?}");
        assert!(line.heading_rad.unwrap().abs() < 0.02, "{line:?}");
    }

    #[test]
    fn a_line_seen_at_an_angle_gives_the_heading() {
        // Heading 0.2 rad left of the lane: the line's points are x = 0.25 + y·tan(0.2).
        let rgb = road_painted(
            |x, y| (0.0..0.05).contains(&(x - 0.25 - y * 0.2f64.tan())) && y.abs() <= 0.12,
            [200, 40, 50],
        );
        let line = find(&rgb).expect("a stop line");
        let heading = line.heading_rad.expect("traced");
        assert!((heading - 0.2).abs() < 0.02, "{line:?}");
    }

    #[test]
    fn red_beside_the_path_or_a_single_row_is_not_a_stop_line() {
        // Another lane's line: 10-30 cm to the left.
        let rgb = road_painted(|_, y| (0.1..0.3).contains(&y), [200, 40, 50]);
        assert_eq!(find(&rgb), None);
        // One ROI row of red.
        let (_, roi) = setup();
        let (w, h) = (roi.width as usize, roi.height as usize);
        let mut rgb = [60u8, 60, 60].repeat(w * h);
        rgb[(h / 2) * w * 3..][..w * 3].copy_from_slice(&[200u8, 40, 50].repeat(w));
        assert_eq!(find(&rgb), None);
    }

    #[test]
    fn yellow_orange_and_pale_pink_are_not_red() {
        for colour in [[220, 200, 40], [255, 150, 20], [240, 200, 205]] {
            let rgb = road_with_band(0.2, 0.3, 0.1, colour);
            assert_eq!(find(&rgb), None, "{colour:?}");
        }
    }

    #[test]
    fn a_red_light_on_a_grey_road_is_balanced_away() {
        // The whole road reddish, as under a red lamp; a white tape at the side.
        let mut rgb = road_with_band(0.0, 1.0, 1.0, [110, 45, 45]);
        let w = 320;
        for row in rgb.chunks_exact_mut(w * 3) {
            row[(w - 20) * 3..].copy_from_slice(&[255u8, 200, 200].repeat(20));
        }
        assert_eq!(find(&rgb), None);
    }
}
