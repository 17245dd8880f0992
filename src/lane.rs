//! What perception tells control: [`LaneEstimate`], and the one sign convention of the project.
//!
//! ## Sign convention (the only place it is defined)
//! The robot frame follows ROS REP-103: x forward, y to the **left**, angles counter-clockwise
//! positive (a left turn is a positive yaw rate ω).
//! * `offset_m`: where the robot's axle centre is relative to the centre of its (right-hand)
//!   lane, measured along y: **positive = the robot is left of the lane centre** (towards the
//!   yellow line), negative = towards the white edge.
//! * `heading_rad`: the robot's heading minus the lane's direction at the robot:
//!   **positive = the robot points to the left of the lane direction**.
//! * `paper_angle_rad`: the paper's deviation angle, the direction of the centre (yellow) line
//!   relative to straight ahead: **positive = the line heads off to the left**, so the robot
//!   should turn left (positive ω).
//! * `curvature_per_m`: of the lane ahead, **positive = the lane bends left**.
//!
//! A controller that drives the robot back to the lane centre therefore commands
//! ω ≈ −k_y·offset − k_θ·heading (plus a curvature feed-forward v·κ).

/// A red stop line across the robot's path.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StopLine {
    /// Floor distance ahead of the robot to its near edge \[m\].
    pub distance_m: f32,
    /// The robot's heading relative to the lane, from the near edge's angle (the line is
    /// square to the lane) \[rad\], positive = pointing left; `None` if the edge was not traced
    /// out to both sides or its points scatter.
    pub heading_rad: Option<f32>,
    /// A white line across the path this far ahead \[m\], past the stop line: the road does
    /// not go straight on (a three-way junction met from its stem); `None` if none is seen.
    pub road_end_m: Option<f32>,
}

/// Which markings perception found in this frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinesFound {
    /// The dashed yellow centre line.
    pub yellow: bool,
    /// The solid white right edge line.
    pub white: bool,
}

impl LinesFound {
    pub fn any(&self) -> bool {
        self.yellow || self.white
    }
}

/// One standard deviation of each lane quantity of a [`LaneEstimate`], from its fit: what the
/// lane filter takes as the measurement's noise. 0 = not estimated.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LaneStd {
    pub offset_m: f32,
    pub heading_rad: f32,
    pub curvature_per_m: f32,
}

/// What perception has learned of the camera and the road while running, from the lane itself:
/// shown in the run's report and the live view, so that a user sees how far the robot's
/// calibration and the mat are from the configuration.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Adaptation {
    /// The camera's pitch correction \[rad\], positive = it looks further down than configured;
    /// `None` with a Duckietown calibration (a homography, which is not corrected).
    pub pitch_correction_rad: Option<f64>,
    /// Frames of straight lane that measured it.
    pub pitch_frames: u64,
    /// The lane's width as the markings' separation measures it, and as configured \[m\].
    pub lane_width_m: f64,
    pub configured_lane_width_m: f64,
}

impl std::fmt::Display for Adaptation {
    /// One line: the pitch correction and how many frames measured it, and the lane's width.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.pitch_correction_rad {
            None => write!(f, "camera pitch not followed (a Duckietown calibration)")?,
            Some(p) => write!(
                f,
                "camera pitch {:+.2}° against the configuration ({} straight-lane frames \
                 measured it)",
                p.to_degrees(),
                self.pitch_frames
            )?,
        }
        write!(
            f,
            ", lane width {:.1} cm (configured {:.1})",
            self.lane_width_m * 100.0,
            self.configured_lane_width_m * 100.0
        )
    }
}

/// The lane as seen in one frame. `Copy`, fixed-size: handed from perception to control (and to
/// the recorder) without allocation.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LaneEstimate {
    /// Robot heading relative to the lane \[rad\]; see the module doc for the sign.
    pub heading_rad: f32,
    /// Lateral offset of the robot from its lane centre \[m\]; positive = left of centre.
    pub offset_m: f32,
    /// Curvature of the lane ahead [1/m], positive = bends left; `None` if not estimated.
    pub curvature_per_m: Option<f32>,
    /// The paper's deviation angle of the centre line \[rad\], positive = line heads left;
    /// `None` when the yellow line was not found.
    pub paper_angle_rad: Option<f32>,
    /// How much to trust this estimate, 0 (nothing found) ..= 1.
    pub confidence: f32,
    /// Standard deviations of offset, heading and curvature (0 = not estimated).
    pub std: LaneStd,
    pub found: LinesFound,
    /// A red stop line across the robot's path, where an intersection begins; `None` when
    /// there is none in view.
    pub stop_line: Option<StopLine>,
    /// Sequence number of the frame this came from.
    pub frame_seq: u64,
    /// Capture timestamp of that frame [ns, loop clock].
    pub frame_timestamp_ns: u64,
    /// now − capture timestamp when perception finished \[ns\].
    pub frame_age_ns: u64,
}

impl LaneEstimate {
    /// The estimate of a frame in which nothing was found: only which frame, and its age at
    /// `now_ns`.
    pub fn nothing_found(frame_seq: u64, frame_timestamp_ns: u64, now_ns: u64) -> LaneEstimate {
        LaneEstimate {
            frame_seq,
            frame_timestamp_ns,
            frame_age_ns: now_ns.saturating_sub(frame_timestamp_ns),
            ..LaneEstimate::default()
        }
    }
}
