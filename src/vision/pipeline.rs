//! The pipeline: owns every buffer, sized once, and runs the stages per frame.
//!
//! Buffers (default config, 640×480 → ROI 320×120): the RGB ROI (115 KB), per marking a mask,
//! a blurred mask and an edge map (38 KB each, only the marking's columns used), the blur's
//! 16-bit row buffer, Canny's gradients, padded magnitude and state map, Hough's accumulator,
//! mask copy and point list, and the segment lists. `process` touches nothing else and never
//! allocates (`tests/no_alloc/vision.rs`).
//!
//! ## Timing hooks
//! [`Pipeline::process_timed`] takes a [`StageTimer`] and calls it after each stage; it is
//! generic, so [`Pipeline::process`] (which passes the zero-sized [`NoTimer`]) compiles to the
//! stages alone. `ducklane bench` passes a timer that reads the clock.

use std::ops::Range;
use std::sync::Arc;

use super::across_path::PathStrip;
use super::blur::Blur5;
use super::canny::Canny;
use super::colour::{ColourMasks, MaskRow};
use super::floor_table::FloorTable;
use super::hough::{Hough, HoughParams, Segments};
use super::lines::{LaneFitter, LineFit};
use super::nearest_white::NearestWhite;
use super::pitch::PitchCorrection;
use super::road_end::RoadEnd;
use super::roi::RoiGeometry;
use super::spans::Span;
use super::white_contrast::WhiteContrast;
use super::{GreyView, GreyViewMut, LineKind, VisionError};
use crate::config::Config;
use crate::executor::Perceive;
use crate::hal::{Frame, PixelFormat};
use crate::lane::{Adaptation, LaneEstimate};

/// Smallest ROI side and marking region width the kernels accept \[px\].
pub const MIN_SIDE_PX: u32 = 8;

/// The pipeline's stages, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stage {
    /// Crop, decimate, convert to RGB.
    Roi,
    /// Colour masks.
    Mask,
    Blur,
    Canny,
    Hough,
    /// Line fits and the lane estimate.
    Lines,
}

impl Stage {
    pub const ALL: [Stage; 6] = [
        Stage::Roi,
        Stage::Mask,
        Stage::Blur,
        Stage::Canny,
        Stage::Hough,
        Stage::Lines,
    ];

    pub const fn name(self) -> &'static str {
        match self {
            Stage::Roi => "roi",
            Stage::Mask => "mask",
            Stage::Blur => "blur",
            Stage::Canny => "canny",
            Stage::Hough => "hough",
            Stage::Lines => "lines",
        }
    }
}

/// Called by [`Pipeline::process_timed`]: `start` before the first stage, `done` after each.
/// Blur, Canny and Hough run once per marking, so `done` comes twice for each of them.
pub trait StageTimer {
    fn start(&mut self);
    fn done(&mut self, stage: Stage);
}

/// The timer of the control loop: does nothing, costs nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoTimer;

impl StageTimer for NoTimer {
    #[inline(always)]
    fn start(&mut self) {}
    #[inline(always)]
    fn done(&mut self, _: Stage) {}
}

pub struct Pipeline {
    frame_width: u32,
    frame_height: u32,
    format: PixelFormat,
    roi: RoiGeometry,
    /// ROI columns of each marking, by [`LineKind::index`].
    regions: [Range<usize>; 2],
    colour: ColourMasks,
    /// Drops white pixels that do not stand out from the road (`vision.white_contrast`).
    white_contrast: Option<WhiteContrast>,
    /// Drops the white mask past each row's first run (`vision.nearest_white_only`).
    nearest_white: Option<NearestWhite>,
    /// The stop line across the path.
    path: PathStrip,
    /// Where the road ends past a stop line (`None`: the camera does not see that far).
    road_end: Option<RoadEnd>,
    /// The floor point of every ROI pixel corner (shared with `fitter` and `path`).
    floor: Arc<FloorTable>,
    /// Whether the lane fit stops at a stop line (what the controller's crossing needs; the
    /// paper's algorithm has none).
    fit_to_stop_line: bool,
    canny_low: i32,
    canny_high: i32,
    rgb: Vec<u8>,
    mask_row: MaskRow,
    masks: [Vec<u8>; 2],
    /// Per marking and ROI row, where its mask is non-zero (region columns).
    mask_spans: [Vec<Span>; 2],
    blurred: [Vec<u8>; 2],
    /// The same for the blurred masks.
    blurred_spans: [Vec<Span>; 2],
    edges: [Vec<u8>; 2],
    blur: Blur5,
    canny: Canny,
    hough: Hough,
    /// Segments of each marking, in ROI pixel coordinates.
    segments: [Segments; 2],
    fitter: LaneFitter,
    fits: [LineFit; 2],
    /// Frames refused because their size or format was not the one the pipeline was built for
    /// (see [`Perceive`] below).
    mismatched_frames: u64,
}

impl Pipeline {
    /// A pipeline for the configured camera (`config.camera` size and pixel format).
    pub fn new(config: &Config) -> Result<Pipeline, VisionError> {
        let c = &config.camera;
        Pipeline::for_frame(config, c.width, c.height, c.pixel_format)
    }

    /// A pipeline for frames of another size or format than the config's camera (a pipe bridge,
    /// a PNG given to `inspect`): the camera model keeps its field of view and mounting.
    pub fn for_frame(
        config: &Config,
        width: u32,
        height: u32,
        format: PixelFormat,
    ) -> Result<Pipeline, VisionError> {
        let v = &config.vision;
        let roi = RoiGeometry::new(width, height, format, v.roi_top_fraction, v.decimation);
        if roi.width < MIN_SIDE_PX || roi.height < MIN_SIDE_PX {
            return Err(VisionError::RoiTooSmall {
                width: roi.width,
                height: roi.height,
                min: MIN_SIDE_PX,
            });
        }
        let (w, h) = (roi.width as usize, roi.height as usize);
        let regions = regions(v, w)?;
        let params = HoughParams {
            rho_px: v.hough_rho_px,
            theta_rad: v.hough_theta_deg.to_radians(),
            threshold: v.hough_threshold as i32,
            min_line_length: v.hough_min_line_length_px as i32,
            max_line_gap: v.hough_max_line_gap_px as i32,
            max_lines: v.max_segments,
        };
        let camera = config.camera_projection(width, height);
        let floor = Arc::new(FloorTable::new(&camera, &roi));
        Ok(Pipeline {
            frame_width: width,
            frame_height: height,
            format,
            roi,
            regions,
            colour: ColourMasks::new(v),
            white_contrast: v.white_contrast.then_some(WhiteContrast),
            nearest_white: v
                .nearest_white_only
                .then(|| NearestWhite::new(&camera, &roi, v.white_width_m)),
            path: PathStrip::new(&camera, Arc::clone(&floor), &roi),
            road_end: RoadEnd::new(&camera, &roi),
            floor: Arc::clone(&floor),
            fit_to_stop_line: config.control.crossing_m > 0.0,
            canny_low: v.canny_low as i32,
            canny_high: v.canny_high as i32,
            rgb: vec![0; w * h * 3],
            mask_row: MaskRow::new(w),
            masks: [vec![0; w * h], vec![0; w * h]],
            mask_spans: [vec![Span::EMPTY; h], vec![Span::EMPTY; h]],
            blurred: [vec![0; w * h], vec![0; w * h]],
            blurred_spans: [vec![Span::EMPTY; h], vec![Span::EMPTY; h]],
            edges: [vec![0; w * h], vec![0; w * h]],
            // Sized for the whole ROI width, so that live tuning may move the regions.
            blur: Blur5::new(w * h),
            canny: Canny::new(w, h),
            hough: Hough::new(params, w, h),
            segments: [Segments::new(), Segments::new()],
            fitter: LaneFitter::new(v, camera, floor, roi),
            fits: [LineFit::default(); 2],
            mismatched_frames: 0,
        })
    }

    /// Process one frame. `now_ns` is the loop clock's time (for the frame's age).
    ///
    /// Budget at the default config (640×480 → 320×120): ≤ 2 ms on a Cortex-A57 core; see
    /// `ducklane bench` for the measured split. Never allocates.
    pub fn process(&mut self, frame: &Frame<'_>, now_ns: u64) -> Result<LaneEstimate, VisionError> {
        self.process_timed(frame, now_ns, &mut NoTimer)
    }

    /// [`Pipeline::process`] with a [`StageTimer`] called after each stage.
    pub fn process_timed<T: StageTimer>(
        &mut self,
        frame: &Frame<'_>,
        now_ns: u64,
        timer: &mut T,
    ) -> Result<LaneEstimate, VisionError> {
        if (frame.width(), frame.height(), frame.format())
            != (self.frame_width, self.frame_height, self.format)
        {
            return Err(VisionError::FrameMismatch {
                width: self.frame_width,
                height: self.frame_height,
                format: self.format,
                got_width: frame.width(),
                got_height: frame.height(),
                got_format: frame.format(),
            });
        }
        timer.start();
        self.roi.convert(frame, &mut self.rgb);
        timer.done(Stage::Roi);
        let (w, h) = (self.roi.width as usize, self.roi.height as usize);
        let [yellow, white] = &mut self.masks;
        let [yellow_spans, white_spans] = &mut self.mask_spans;
        self.colour.apply(
            &self.rgb,
            w,
            self.regions.clone(),
            [yellow, white],
            &mut self.mask_row,
            [yellow_spans, white_spans],
        );
        if let Some(contrast) = &self.white_contrast {
            let white_cols = &self.regions[LineKind::White.index()];
            contrast.apply(white, &self.rgb, w, white_cols, white_spans);
        }
        if let Some(nearest) = &self.nearest_white {
            nearest.apply(white, w, &self.regions, white_spans, yellow_spans);
        }
        let mut stop_line = self.path.stop_line(&self.rgb, w, self.colour.balance());
        if let (Some(line), Some(road_end)) = (&mut stop_line, &mut self.road_end)
            && let Some(heading) = line.heading_rad
        {
            line.road_end_m = road_end.find(frame, &self.colour, heading);
        }
        timer.done(Stage::Mask);
        for kind in LineKind::BOTH {
            let i = kind.index();
            let cols = self.regions[i].clone();
            self.blur.run(
                region(&self.masks[i], &cols, w, h),
                &self.mask_spans[i],
                &mut region_mut(&mut self.blurred[i], &cols, w, h),
                &mut self.blurred_spans[i],
            );
            timer.done(Stage::Blur);
            self.canny.run(
                region(&self.blurred[i], &cols, w, h),
                &self.blurred_spans[i],
                self.canny_low,
                self.canny_high,
                &mut region_mut(&mut self.edges[i], &cols, w, h),
            );
            timer.done(Stage::Canny);
            self.hough.run_points(
                self.canny.edge_points(),
                cols.len(),
                h,
                &mut self.segments[i],
            );
            for s in self.segments[i].iter_mut() {
                s.x1 += cols.start as i32;
                s.x2 += cols.start as i32;
            }
            timer.done(Stage::Hough);
        }
        let (fits, mut est) = self.fitter.run(
            [&self.segments[0], &self.segments[1]],
            [&self.masks[0], &self.masks[1]],
            w,
            stop_line
                .filter(|_| self.fit_to_stop_line)
                .map(|l| l.distance_m),
        );
        self.fits = fits;
        est.stop_line = stop_line;
        est.frame_seq = frame.sequence;
        est.frame_timestamp_ns = frame.timestamp_ns;
        est.frame_age_ns = now_ns.saturating_sub(frame.timestamp_ns);
        timer.done(Stage::Lines);
        Ok(est)
    }

    /// The frames this pipeline is built for.
    pub fn frame_shape(&self) -> crate::compose::FrameShape {
        crate::compose::FrameShape {
            width: self.frame_width,
            height: self.frame_height,
            format: self.format,
        }
    }

    /// Where the ROI is in the frame.
    pub fn roi(&self) -> &RoiGeometry {
        &self.roi
    }
    /// The camera's pitch correction, which the lane fit passes through.
    pub fn pitch(&self) -> &PitchCorrection {
        self.fitter.pitch()
    }
    /// The floor table the lane fit and the stop line's trace project through.
    pub fn floor_table(&self) -> &FloorTable {
        &self.floor
    }
    /// The ROI columns of a marking.
    pub fn region(&self, kind: LineKind) -> Range<usize> {
        self.regions[kind.index()].clone()
    }
    /// The converted ROI of the last frame, RGB, `roi().width` px per row.
    pub fn roi_rgb(&self) -> &[u8] {
        &self.rgb
    }
    /// The last frame's colour balance (`adaptive` masks; the identity in the other modes).
    pub fn balance(&self) -> &super::colour::Balance {
        self.colour.balance()
    }
    /// The last frame's mask of `kind` (ROI size; 0 outside the marking's region).
    pub fn mask(&self, kind: LineKind) -> &[u8] {
        &self.masks[kind.index()]
    }
    pub fn blurred(&self, kind: LineKind) -> &[u8] {
        &self.blurred[kind.index()]
    }
    pub fn edges(&self, kind: LineKind) -> &[u8] {
        &self.edges[kind.index()]
    }
    /// The last frame's Hough segments of `kind`, ROI pixel coordinates.
    pub fn segments(&self, kind: LineKind) -> &[super::Segment] {
        &self.segments[kind.index()]
    }
    /// The last frame's fit of `kind`.
    pub fn fit(&self, kind: LineKind) -> &LineFit {
        &self.fits[kind.index()]
    }
    pub fn fitter(&self) -> &LaneFitter {
        &self.fitter
    }

    /// Take a live-tuning change ([`crate::tuning`]): swaps in its colour classifier (the old
    /// one goes back in `change`, to be freed off the loop) and stores its thresholds and
    /// regions. Budget: field stores; no allocation. `change` was validated for this ROI width
    /// by [`Retune::prepare`](crate::tuning::Retune::prepare), its regions for this ROI.
    pub fn retune(&mut self, change: &mut crate::tuning::Retune) {
        let v = &change.config.vision;
        // A change prepared for another ROI width (a bug upstream) must not move the regions
        // past this ROI's columns.
        if change
            .regions
            .iter()
            .all(|r| r.end <= self.roi.width as usize)
        {
            self.regions.clone_from(&change.regions);
        }
        std::mem::swap(&mut self.colour, &mut change.colour);
        self.canny_low = v.canny_low as i32;
        self.canny_high = v.canny_high as i32;
        self.hough.set_thresholds(
            v.hough_threshold as i32,
            v.hough_min_line_length_px as i32,
            v.hough_max_line_gap_px as i32,
        );
    }
}

/// The ROI columns of each marking (by [`LineKind::index`]) for a ROI `w` pixels wide; an error
/// when one is narrower than [`MIN_SIDE_PX`].
pub fn regions(
    v: &crate::config::VisionConfig,
    w: usize,
) -> Result<[Range<usize>; 2], VisionError> {
    let columns = |f: [f64; 2]| {
        let x0 = (f[0] * w as f64).round() as usize;
        let x1 = ((f[1] * w as f64).round() as usize).min(w);
        x0..x1.max(x0)
    };
    let regions = [columns(v.yellow_region), columns(v.white_region)];
    for kind in LineKind::BOTH {
        let width = regions[kind.index()].len() as u32;
        if width < MIN_SIDE_PX {
            return Err(VisionError::RegionTooNarrow {
                marking: kind.name(),
                width,
                min: MIN_SIDE_PX,
            });
        }
    }
    Ok(regions)
}

/// The `cols` of a `w`×`h` buffer as an image.
fn region<'a>(buf: &'a [u8], cols: &Range<usize>, w: usize, h: usize) -> GreyView<'a> {
    GreyView {
        data: &buf[cols.start..],
        width: cols.len(),
        height: h,
        stride: w,
    }
}

fn region_mut<'a>(buf: &'a mut [u8], cols: &Range<usize>, w: usize, h: usize) -> GreyViewMut<'a> {
    GreyViewMut {
        data: &mut buf[cols.start..],
        width: cols.len(),
        height: h,
        stride: w,
    }
}

/// The pipeline as the executor's perception stage. Every world builds the pipeline for the
/// frames it delivers (the robot checks the granted format at bring-up, the pipe bridge and
/// replay size it from the first frame), so a mismatch is a bug upstream: the frame then counts
/// as one in which nothing was found, and [`Pipeline::mismatched_frames`] says how often.
impl Perceive for Pipeline {
    fn perceive(&mut self, frame: &Frame<'_>, now_ns: u64) -> LaneEstimate {
        self.process(frame, now_ns).unwrap_or_else(|_| {
            self.mismatched_frames += 1;
            LaneEstimate::nothing_found(frame.sequence, frame.timestamp_ns, now_ns)
        })
    }

    fn adaptation(&self) -> Option<Adaptation> {
        Some(self.fitter.adaptation())
    }
}

impl Pipeline {
    /// Frames refused for a size or format other than the pipeline's.
    pub fn mismatched_frames(&self) -> u64 {
        self.mismatched_frames
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::world::scene::{DEFAULT_PALETTE, FloorTexture, Pose2, Renderer, Scene};
    use crate::vision::blur::Blur5;
    use crate::vision::canny::Canny;

    #[test]
    fn the_pitch_is_followed_for_a_camera_model_and_not_for_a_calibration() {
        let model = Pipeline::new(&Config::default())
            .unwrap()
            .adaptation()
            .unwrap();
        assert_eq!(
            (model.pitch_correction_rad, model.pitch_frames),
            (Some(0.0), 0)
        );
        assert_eq!(model.lane_width_m, model.configured_lane_width_m);
        let dir =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/calibration");
        let calibrated = Config::from_str_named(
            std::path::Path::new("c.toml"),
            &format!(
                "[calibration]\ndirectory = \"{}\"\nrobot = \"anas\"\n",
                dir.display()
            ),
        )
        .unwrap();
        let a = Pipeline::new(&calibrated).unwrap().adaptation().unwrap();
        assert_eq!(a.pitch_correction_rad, None);
    }

    /// The spans handed from the mask stage to the blur and on to Canny, and Canny's edge
    /// points handed to Hough, only skip work: on rendered frames (straight, curves, yawed, so
    /// that the markings cross the regions' edges), the pipeline's blurred masks, edges and
    /// segments equal the blur and Canny of its own masks computed over every pixel and Hough
    /// run on those edges.
    #[test]
    fn handovers_skip_work_not_pixels() {
        let config = Config::default();
        let cam = config.camera.model();
        let renderer = Renderer::new(&cam);
        let mut pipeline = Pipeline::new(&config).unwrap();
        let (w, h) = (pipeline.roi.width as usize, pipeline.roi.height as usize);
        let mut rgb = vec![0; (cam.width * cam.height * 3) as usize];
        let quarter = std::f64::consts::FRAC_PI_2;
        let scenes = [
            (Scene::straight_lane(-1.0, 3.0), 0.0),
            (Scene::straight_lane(-1.0, 3.0), 25.0),
            (Scene::curved_lane(0.6, true, 0.3, quarter), -10.0),
            (Scene::curved_lane(0.4, false, 0.3, quarter), 10.0),
        ];
        let (mut edge_pixels, mut segment_count) = (0, 0);
        for (scene, yaw_deg) in scenes {
            let texture = FloorTexture::rasterize(&scene, 0.005, 0.2);
            let pose = Pose2 {
                x_m: 0.0,
                y_m: 0.02,
                yaw_rad: f64::to_radians(yaw_deg),
            };
            renderer.render_rgb(&texture, pose, &DEFAULT_PALETTE, &mut rgb);
            let stride = cam.width as usize * 3;
            let frame = Frame::new(
                &rgb,
                cam.width,
                cam.height,
                stride,
                PixelFormat::Rgb24,
                0,
                0,
            )
            .unwrap();
            pipeline.process(&frame, 0).unwrap();
            for kind in LineKind::BOTH {
                let cols = pipeline.region(kind);
                let full = vec![
                    Span {
                        start: 0,
                        end: cols.len() as u16
                    };
                    h
                ];
                let mut blurred = vec![0; w * h];
                Blur5::new(w * h).run(
                    region(pipeline.mask(kind), &cols, w, h),
                    &full,
                    &mut region_mut(&mut blurred, &cols, w, h),
                    &mut vec![Span::EMPTY; h],
                );
                assert_eq!(
                    blurred,
                    pipeline.blurred(kind),
                    "{kind:?} blur, yaw {yaw_deg}"
                );
                let mut edges = vec![0; w * h];
                Canny::new(cols.len(), h).run(
                    region(&blurred, &cols, w, h),
                    &full,
                    config.vision.canny_low as i32,
                    config.vision.canny_high as i32,
                    &mut region_mut(&mut edges, &cols, w, h),
                );
                assert_eq!(edges, pipeline.edges(kind), "{kind:?} edges, yaw {yaw_deg}");
                edge_pixels += edges.iter().filter(|&&e| e != 0).count();
                // Canny's point list in place of Hough's own scan of the edge image.
                let mut segments = Segments::new();
                pipeline
                    .hough
                    .run(region(&edges, &cols, w, h), &mut segments);
                for s in segments.iter_mut() {
                    s.x1 += cols.start as i32;
                    s.x2 += cols.start as i32;
                }
                assert_eq!(&segments[..], pipeline.segments(kind), "{kind:?} segments");
                segment_count += segments.len();
            }
        }
        assert!(
            edge_pixels > 1000,
            "the frames have edges to compare ({edge_pixels})"
        );
        assert!(segment_count > 20, "and segments ({segment_count})");
    }
}
