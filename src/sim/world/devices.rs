//! The simulated world behind the hal traits: a [`SimCamera`], a [`SimDrive`] (with its
//! [`EmergencyStop`](crate::hal::EmergencyStop)), a [`SimClock`] and [`SimEncoders`], handed to the loop separately like the
//! robot's devices, all sharing one [`State`] behind an `Arc<Mutex<..>>` (uncontended: one
//! thread drives the loop).
//!
//! ## Time
//! Virtual by default: [`SimClock::sleep_until_ns`](crate::hal::Clock::sleep_until_ns) advances the physics in `dt_s` steps up to
//! the deadline, so a run is deterministic and as fast as the CPU allows. With `realtime` the
//! clock also waits for the wall clock to catch up.
//!
//! ## Camera
//! The camera captures every 1/fps: when the physics passes a capture instant, the robot's pose
//! is recorded (cheap). [`Camera::latest`](crate::hal::Camera::latest) renders only the newest capture, stamped with its
//! capture time; captures that were replaced before the loop asked count as dropped (latest
//! frame wins). Rendering is the renderer's texel fetch per pixel in the colours of the
//! [`Appearance`] (a palette per frame with exposure, colour cast, slow lighting drift and the
//! mat grain folded in), then its uneven [`Light`], optional blur, seeded noise, and the
//! encoding into the configured pixel format. Every buffer is allocated in `new`.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

use super::appearance::{Appearance, Light};
use super::effects::Effects;
use super::lane_graph::{LaneGraph, LanePose};
use super::map::Map;
use super::metrics::{MetricsState, RunMetrics};
use super::physics::{Physics, PhysicsParams};
use super::rng::SplitMix64;
use super::road;
use crate::hal::{
    CameraModel, CaptureStats, EncoderTicks, Frame, HalError, PixelFormat, Projection, WheelDuty,
};
use crate::sim::world::scene::{self, FloorTexture, Pose2, Renderer, Shading};

/// The road, built once per map and shared by every run on it.
#[derive(Debug)]
pub struct Track {
    pub map: Map,
    pub graph: LaneGraph,
    pub texture: FloorTexture,
}

impl Track {
    /// Rasterise the map's road at 5 mm per texel with the grain of its mats, one per tile
    /// (tens of milliseconds per tile).
    pub fn new(map: Map) -> Track {
        let graph = LaneGraph::new(&map);
        let mut texture = FloorTexture::rasterize(&road::scene(&map), 0.005, 1.0);
        texture.add_grain(0x3A7, map.tile_size_m);
        Track {
            map,
            graph,
            texture,
        }
    }

    pub fn lane_pose(&self, pose: Pose2) -> Option<LanePose> {
        self.graph.lane_pose(&self.map, pose)
    }
}

/// The camera as built, from its calibration `model`: with [`Effects::MOUNT`] mounted a little
/// off it (pitch ±2°, yaw ±2°, height ±8 mm, forward offset ±8 mm); with [`Effects::LENS`] a
/// barrel-distorting lens (k1 −0.25..−0.05, k2 0..0.04, replacing the model's). As in
/// [`Appearance::randomized`], every draw is made whatever `effects` holds.
pub fn randomize_camera(
    model: &CameraModel,
    rng: &mut SplitMix64,
    effects: Effects,
) -> CameraModel {
    let pitch = rng.range(-2.0, 2.0f64).to_radians();
    let height = rng.range(-0.008, 0.008);
    let forward = rng.range(-0.008, 0.008);
    let yaw = rng.range(-2.0, 2.0f64).to_radians();
    let (k1, k2) = (rng.range(-0.25, -0.05), rng.range(0.0, 0.04));
    let mut c = *model;
    if effects.contains(Effects::MOUNT) {
        c.pitch_rad += pitch;
        c.mount_height_m += height;
        c.forward_offset_m += forward;
        c.yaw_rad += yaw;
    }
    if effects.contains(Effects::LENS) {
        (c.k1, c.k2) = (k1, k2);
    }
    c
}

/// Everything needed to build a simulated world (the ducklane side maps its config onto this).
#[derive(Clone, Debug, PartialEq)]
pub struct SimParams {
    pub physics: PhysicsParams,
    /// The camera as mounted on the simulated robot: a model, or a Duckietown calibration.
    pub camera: Projection,
    pub fps: f64,
    pub pixel_format: PixelFormat,
    pub appearance: Appearance,
    /// Seed of the image noise.
    pub seed: u64,
    /// Pace virtual time to the wall clock.
    pub realtime: bool,
    /// Trajectory points kept for plotting (one per 0.1 s), reserved at start.
    pub trajectory_capacity: usize,
}

/// A newest capture the loop has not seen yet.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Capture {
    pub sequence: u64,
    pub timestamp_ns: u64,
    /// Ground truth at the capture instant (for the test-only oracle perception and tools).
    pub pose: Pose2,
    /// The robot's lane pose then, following its route through intersections.
    pub lane: Option<LanePose>,
}

/// The shared state of one simulated run.
#[derive(Debug)]
pub struct State {
    track: Arc<Track>,
    physics: Physics,
    dt_ns: u64,
    start_ns: u64,
    capture_period_ns: u64,
    next_capture_ns: u64,
    captured: u64,
    pending: Option<Capture>,
    /// The capture last handed to the loop (what its frame showed).
    delivered: Option<Capture>,
    stats: CaptureStats,
    metrics: MetricsState,
    trajectory: Vec<Pose2>,
    trajectory_every: u64,
    clock_ns: u64,
}

impl State {
    /// Time of the physics (a whole number of steps since start).
    fn physics_ns(&self) -> u64 {
        self.start_ns + self.physics.steps() * self.dt_ns
    }
    /// The clock: at or after the last deadline slept to, never behind the physics.
    fn now_ns(&self) -> u64 {
        self.clock_ns.max(self.physics_ns())
    }

    /// One physics step, the capture instants it passes and the metrics. No allocation
    /// (the trajectory stops growing at its reserved capacity).
    fn step(&mut self, estop: &AtomicBool) {
        if estop.load(Ordering::SeqCst) {
            self.physics.stop_now();
        }
        self.physics.step();
        let dt_s = self.dt_ns as f64 * 1e-9;
        let (v, _) = self.physics.body_velocity();
        let track = &*self.track;
        self.metrics
            .observe(&track.map, &track.graph, self.physics.pose(), v, dt_s);
        let now = self.physics_ns();
        if now >= self.next_capture_ns {
            if self.pending.is_some() {
                self.stats.dropped += 1;
            }
            self.pending = Some(Capture {
                sequence: self.captured,
                timestamp_ns: self.next_capture_ns,
                pose: self.physics.pose(),
                lane: self.metrics.lane(),
            });
            self.captured += 1;
            self.next_capture_ns += self.capture_period_ns;
        }
        if self.physics.steps().is_multiple_of(self.trajectory_every)
            && self.trajectory.len() < self.trajectory.capacity()
        {
            self.trajectory.push(self.physics.pose());
        }
    }
}

/// One simulated run: create it, take its devices, run the loop, read the scores.
#[derive(Clone, Debug)]
pub struct SimWorld {
    state: Arc<Mutex<State>>,
    estop: Arc<SimEmergencyStop>,
    params: SimParams,
}

/// Start of virtual time \[ns\] (not 0, so that "timestamp 0" never looks like a real capture).
pub const START_NS: u64 = 1_000_000_000;

impl SimWorld {
    /// A robot standing still at `start` on `track`.
    pub fn new(params: SimParams, track: Arc<Track>, start: Pose2) -> SimWorld {
        let dt_ns = (params.physics.dt_s * 1e9).round().max(1.0) as u64;
        let capture_period_ns = (1e9 / params.fps).round() as u64;
        let trajectory_every = ((0.1 / params.physics.dt_s).round() as u64).max(1);
        let state = State {
            track,
            physics: Physics::new(params.physics, start),
            dt_ns,
            start_ns: START_NS,
            capture_period_ns,
            next_capture_ns: START_NS + capture_period_ns,
            captured: 0,
            pending: None,
            delivered: None,
            stats: CaptureStats::default(),
            metrics: MetricsState::new(),
            trajectory: {
                let mut t = Vec::with_capacity(params.trajectory_capacity + 1);
                t.push(start);
                t
            },
            trajectory_every,
            clock_ns: START_NS,
        };
        SimWorld {
            state: Arc::new(Mutex::new(state)),
            estop: Arc::new(SimEmergencyStop {
                stopped: AtomicBool::new(false),
            }),
            params,
        }
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        lock(&self.state)
    }

    /// The camera: allocates its render and encode buffers now.
    pub fn camera(&self) -> SimCamera {
        let track = self.lock().track.clone();
        SimCamera::new(self.state.clone(), track, &self.params, true)
    }

    /// A camera that keeps the capture accounting and timestamps but renders nothing: its
    /// frames are blank. For the test-only oracle perception, which reads
    /// [`SimWorld::delivered_capture`] instead of pixels.
    pub fn camera_without_rendering(&self) -> SimCamera {
        let track = self.lock().track.clone();
        SimCamera::new(self.state.clone(), track, &self.params, false)
    }

    /// The capture whose frame the camera handed out last (ground truth of what it showed).
    pub fn delivered_capture(&self) -> Option<Capture> {
        self.lock().delivered
    }
    pub fn drive(&self) -> SimDrive {
        SimDrive {
            state: self.state.clone(),
            estop: self.estop.clone(),
        }
    }
    pub fn clock(&self) -> SimClock {
        SimClock {
            state: self.state.clone(),
            estop: self.estop.clone(),
            wall: self.params.realtime.then(|| (Instant::now(), START_NS)),
        }
    }
    pub fn encoders(&self) -> SimEncoders {
        SimEncoders {
            state: self.state.clone(),
        }
    }

    /// Ground truth, for metrics, plots and the test-only oracle perception.
    pub fn pose(&self) -> Pose2 {
        self.lock().physics.pose()
    }
    /// The lane pose after the last physics step (following the route, see
    /// [`LaneGraph::lane_pose_along`]).
    pub fn lane_pose(&self) -> Option<LanePose> {
        self.lock().metrics.lane()
    }
    pub fn metrics(&self) -> RunMetrics {
        self.lock().metrics.metrics()
    }
    /// Virtual time since the run started \[s\].
    pub fn elapsed_s(&self) -> f64 {
        let s = self.lock();
        (s.now_ns() - s.start_ns) as f64 * 1e-9
    }
    /// The robot's poses every 0.1 s (up to the reserved capacity).
    pub fn trajectory(&self) -> Vec<Pose2> {
        self.lock().trajectory.clone()
    }
    pub fn track(&self) -> Arc<Track> {
        self.lock().track.clone()
    }
    pub fn body_velocity(&self) -> (f64, f64) {
        self.lock().physics.body_velocity()
    }
    /// The camera's counters (as [`Camera::stats`](crate::hal::Camera::stats) of its camera reports them).
    pub fn camera_stats(&self) -> CaptureStats {
        self.lock().stats
    }
}

fn lock(state: &Mutex<State>) -> MutexGuard<'_, State> {
    // A panic while holding the lock ends the process (panic = abort in release); in tests the
    // state is still consistent enough to read.
    state.lock().unwrap_or_else(|e| e.into_inner())
}

/// Virtual time that advances the world.
#[derive(Clone, Debug)]
pub struct SimClock {
    state: Arc<Mutex<State>>,
    estop: Arc<SimEmergencyStop>,
    /// (wall instant, virtual ns) at start, when pacing to the wall clock.
    wall: Option<(Instant, u64)>,
}

impl crate::hal::Clock for SimClock {
    fn now_ns(&self) -> u64 {
        lock(&self.state).now_ns()
    }

    /// Step the physics (dt_s at a time) until the next step would pass the deadline, then
    /// read the deadline (the physics lags it by less than one step). About 0.1 µs per step.
    fn sleep_until_ns(&self, deadline_ns: u64) {
        {
            let mut s = lock(&self.state);
            while s.physics_ns() + s.dt_ns <= deadline_ns {
                s.step(&self.estop.stopped);
            }
            s.clock_ns = s.clock_ns.max(deadline_ns);
        }
        if let Some((wall0, virt0)) = self.wall {
            let target = std::time::Duration::from_nanos(deadline_ns.saturating_sub(virt0));
            let elapsed = wall0.elapsed();
            if target > elapsed {
                std::thread::sleep(target - elapsed);
            }
        }
    }
}

/// The wheels of the simulated robot.
#[derive(Clone, Debug)]
pub struct SimDrive {
    state: Arc<Mutex<State>>,
    estop: Arc<SimEmergencyStop>,
}

impl crate::hal::Drive for SimDrive {
    /// Queue the command behind the actuation delay. After an emergency stop the wheels stay
    /// stopped. No allocation.
    fn set(&mut self, duty: WheelDuty) -> Result<(), HalError> {
        let duty = if self.estop.stopped.load(Ordering::SeqCst) {
            WheelDuty::STOP
        } else {
            duty
        };
        lock(&self.state).physics.command(duty);
        Ok(())
    }

    fn emergency_stop(&self) -> Arc<dyn crate::hal::EmergencyStop> {
        self.estop.clone()
    }
}

/// Latches a flag the physics checks every step: no lock, so it works while the loop is stuck.
#[derive(Debug)]
pub struct SimEmergencyStop {
    stopped: AtomicBool,
}

impl crate::hal::EmergencyStop for SimEmergencyStop {
    fn stop_now(&self) {
        self.stopped.store(true, Ordering::SeqCst);
    }
}

/// The wheel encoders of the simulated robot.
#[derive(Clone, Debug)]
pub struct SimEncoders {
    state: Arc<Mutex<State>>,
}

impl crate::hal::Encoders for SimEncoders {
    fn ticks(&self) -> EncoderTicks {
        lock(&self.state).physics.ticks()
    }
}

/// Noise samples precomputed at start: one frame's worth plus this many, so that each frame
/// reads a contiguous run from a random offset (vectorised add instead of a random per-byte draw).
const NOISE_SLACK: usize = 1 << 14;

/// The simulated camera. Owns its buffers (RGB render target, blur scratch, encoded frame).
#[derive(Debug)]
pub struct SimCamera {
    state: Arc<Mutex<State>>,
    track: Arc<Track>,
    renderer: Renderer,
    appearance: Appearance,
    format: PixelFormat,
    rgb: Vec<u8>,
    scratch: Vec<u8>,
    out: Vec<u8>,
    noise: Vec<i8>,
    /// The appearance's uneven light, when it has any.
    light: Option<Light>,
    rng: SplitMix64,
    /// Render frames (false: blank frames with the right timestamps, see
    /// [`SimWorld::camera_without_rendering`]).
    rendering: bool,
}

impl SimCamera {
    fn new(
        state: Arc<Mutex<State>>,
        track: Arc<Track>,
        params: &SimParams,
        rendering: bool,
    ) -> SimCamera {
        let renderer = Renderer::for_projection(&params.camera);
        let (w, h) = (renderer.width(), renderer.height());
        let mut rng = SplitMix64::stream(params.seed, 0xCA3E4A);
        let noise = (0..(w * h * 3) as usize + NOISE_SLACK)
            .map(|_| {
                (rng.normal() * params.appearance.noise_std)
                    .round()
                    .clamp(-127.0, 127.0) as i8
            })
            .collect();
        SimCamera {
            state,
            track,
            renderer,
            appearance: params.appearance,
            format: params.pixel_format,
            rgb: vec![0; (w * h * 3) as usize],
            scratch: vec![0; (w * h * 3) as usize],
            out: vec![0; scene::frame_len(params.pixel_format, w, h)],
            noise,
            light: params
                .appearance
                .uneven_light()
                .then(|| Light::new(&params.appearance, w, h)),
            rng,
            rendering,
        }
    }

    /// The newest capture not yet handed out, without rendering it (the accounting of
    /// [`Camera::latest`](crate::hal::Camera::latest)). For the test-only oracle perception and for tools that need only
    /// the capture instant.
    pub fn latest_capture(&mut self) -> Option<Capture> {
        let mut s = lock(&self.state);
        let c = s.pending.take()?;
        s.stats.delivered += 1;
        s.delivered = Some(c);
        Some(c)
    }

    /// Render `pose` at time `t_s` into the RGB buffer with the appearance applied.
    /// About 1-2.5 ms of CPU for 640x480 (`cargo bench --bench sim`), most of it the per-pixel
    /// texel fetch; uneven light adds one multiply-add per byte.
    fn render(&mut self, pose: Pose2, t_s: f64) {
        let a = &self.appearance;
        let gain =
            1.0 + a.lighting_amplitude * (std::f64::consts::TAU * t_s / a.lighting_period_s).sin();
        let mut palette = a.palette;
        for colour in palette.iter_mut() {
            for c in colour.iter_mut() {
                *c = (*c as f64 * gain).round().clamp(0.0, 255.0) as u8;
            }
        }
        let shading = Shading::new(&palette, a.grain);
        self.renderer
            .render_shaded(&self.track.texture, pose, &shading, &mut self.rgb);
        if let Some(light) = &self.light {
            light.apply(&mut self.rgb);
        }
        if a.blur {
            let (w, h) = (
                self.renderer.width() as usize,
                self.renderer.height() as usize,
            );
            blur121(&mut self.rgb, &mut self.scratch, w, h);
        }
        if a.noise_std > 0.0 {
            let k = self.rng.next_u64() as usize % NOISE_SLACK;
            for (px, &n) in self.rgb.iter_mut().zip(&self.noise[k..]) {
                *px = (*px as i16 + n as i16).clamp(0, 255) as u8;
            }
        }
    }
}

/// Separable [1 2 1]/4 blur of an RGB image, through `scratch` (same size); edge pixels are
/// repeated. Row-wise over contiguous bytes so the compiler vectorises it (~1 ms at 640x480).
fn blur121(rgb: &mut [u8], scratch: &mut [u8], w: usize, h: usize) {
    let row = w * 3;
    for (src, dst) in rgb.chunks_exact(row).zip(scratch.chunks_exact_mut(row)) {
        if w < 2 {
            dst.copy_from_slice(src);
            continue;
        }
        for i in 0..3 {
            dst[i] = ((3 * src[i] as u16 + src[i + 3] as u16 + 2) / 4) as u8;
            let j = row - 3 + i;
            dst[j] = ((3 * src[j] as u16 + src[j - 3] as u16 + 2) / 4) as u8;
        }
        for ((d, (&a, &b)), &c) in dst[3..row - 3]
            .iter_mut()
            .zip(src[..row - 6].iter().zip(&src[3..row - 3]))
            .zip(&src[6..])
        {
            *d = ((a as u16 + 2 * b as u16 + c as u16 + 2) / 4) as u8;
        }
    }
    for y in 0..h {
        let up = y.saturating_sub(1) * row;
        let down = (y + 1).min(h - 1) * row;
        let (a, b, c) = (
            &scratch[up..up + row],
            &scratch[y * row..(y + 1) * row],
            &scratch[down..down + row],
        );
        for (((d, &a), &b), &c) in rgb[y * row..(y + 1) * row].iter_mut().zip(a).zip(b).zip(c) {
            *d = ((a as u16 + 2 * b as u16 + c as u16 + 2) / 4) as u8;
        }
    }
}

impl crate::hal::Camera for SimCamera {
    /// Render the newest capture (if there is one the loop has not seen) and encode it.
    fn latest(&mut self) -> Result<Option<Frame<'_>>, HalError> {
        let Some(c) = self.latest_capture() else {
            return Ok(None);
        };
        let (w, h) = (self.renderer.width(), self.renderer.height());
        if self.rendering {
            self.render(c.pose, (c.timestamp_ns - START_NS) as f64 * 1e-9);
            scene::encode(&self.rgb, w, h, self.format, &mut self.out);
        }
        let frame = Frame::new(
            &self.out,
            w,
            h,
            self.format.min_stride(w),
            self.format,
            c.sequence,
            c.timestamp_ns,
        )
        .map_err(|_| HalError::new(crate::hal::FaultKind::BadData, "sim camera", "frame size"))?;
        Ok(Some(frame))
    }

    fn stats(&self) -> CaptureStats {
        lock(&self.state).stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hal::{Camera, Clock, Drive, Encoders};

    fn world(fps: f64) -> SimWorld {
        let map = Map::parse(
            "tiles:\n- [curve_left/W, straight/W, curve_left/N]\n- [curve_left/S, straight/E, curve_left/E]\n",
        )
        .unwrap();
        let track = Arc::new(Track::new(map));
        let p = track
            .graph
            .piece_entering(1, 1, super::super::map::Dir::E)
            .unwrap();
        let start = track.graph.pieces[p].point_at(0.0);
        let params = SimParams {
            physics: PhysicsParams::DB21M,
            camera: Projection::Model(CameraModel::from_fov(
                64,
                48,
                75f64.to_radians(),
                0.0,
                0.0,
                0.1,
                0.066,
                19f64.to_radians(),
            )),
            fps,
            pixel_format: PixelFormat::BayerRggb8,
            appearance: Appearance::nominal(2.0),
            seed: 1,
            realtime: false,
            trajectory_capacity: 100,
        };
        SimWorld::new(params, track, start)
    }

    #[test]
    fn latest_frame_wins_and_skipped_captures_count_as_dropped() {
        let w = world(30.0);
        let mut cam = w.camera();
        let clock = w.clock();
        assert!(cam.latest().unwrap().is_none(), "nothing captured at t=0");
        // 0.1 s: captures at 1/30, 2/30 and 3/30 s; only the newest is delivered.
        clock.sleep_until_ns(START_NS + 100_000_000);
        let f = cam.latest().unwrap().expect("a frame");
        assert_eq!(f.sequence, 2);
        assert_eq!(f.timestamp_ns, START_NS + 3 * 33_333_333);
        assert_eq!(f.format(), PixelFormat::BayerRggb8);
        assert!(
            cam.latest().unwrap().is_none(),
            "never the same frame twice"
        );
        let st = cam.stats();
        assert_eq!((st.dropped, st.delivered), (2, 1));
    }

    #[test]
    fn drive_clock_encoders_and_emergency_stop_act_on_the_same_robot() {
        let w = world(30.0);
        let mut drive = w.drive();
        let clock = w.clock();
        let enc = w.encoders();
        drive.set(WheelDuty::new(0.4, 0.4)).unwrap();
        clock.sleep_until_ns(START_NS + 1_000_000_000);
        assert!(enc.ticks().left > 100 && enc.ticks().left == enc.ticks().right);
        assert!(w.pose().x_m > w.trajectory()[0].x_m + 0.2, "drove east");
        assert_eq!(w.metrics().ended, None);
        drive.emergency_stop().stop_now();
        clock.sleep_until_ns(START_NS + 1_010_000_000);
        assert_eq!(w.body_velocity().0, 0.0);
        drive.set(WheelDuty::new(1.0, 1.0)).unwrap();
        clock.sleep_until_ns(START_NS + 2_000_000_000);
        assert_eq!(
            w.body_velocity().0,
            0.0,
            "stays stopped after an emergency stop"
        );
        assert!((w.elapsed_s() - 2.0).abs() < 1e-9);
        // A deadline between physics steps: the clock still reads at least the deadline.
        clock.sleep_until_ns(START_NS + 2_000_000_999);
        assert_eq!(clock.now_ns(), START_NS + 2_000_000_999);
    }

    #[test]
    fn blur_is_the_separable_121_kernel_with_repeated_edges() {
        // 3x3 RGB image, a single bright pixel in the middle of the red channel.
        let mut rgb = vec![0u8; 27];
        rgb[(3 + 1) * 3] = 160;
        let mut scratch = vec![0u8; 27];
        blur121(&mut rgb, &mut scratch, 3, 3);
        let red = |x: usize, y: usize| rgb[(y * 3 + x) * 3];
        assert_eq!(red(1, 1), 40, "centre: 160 * (2/4) * (2/4)");
        assert_eq!(red(0, 1), 20, "side: 160 * (1/4) * (2/4)");
        assert_eq!(red(0, 0), 10, "corner: 160 / 16");
        assert_eq!(rgb[(3 + 1) * 3 + 1], 0, "other channels untouched");
        // A flat image stays flat, edges included.
        let mut flat = vec![77u8; 27];
        blur121(&mut flat, &mut scratch, 3, 3);
        assert!(flat.iter().all(|&v| v == 77));
    }

    #[test]
    fn realtime_paces_virtual_time_to_the_wall_clock() {
        let mut w = world(30.0);
        w.params.realtime = true;
        let clock = w.clock();
        let t = Instant::now();
        clock.sleep_until_ns(START_NS + 50_000_000);
        // A lower bound only: sleeping never returns early, however loaded the machine.
        assert!(t.elapsed() >= std::time::Duration::from_millis(50));
        assert_eq!(clock.now_ns(), START_NS + 50_000_000);
    }

    #[test]
    fn same_seed_renders_the_same_noisy_frame() {
        let render = || {
            let w = world(30.0);
            let mut cam = w.camera();
            w.clock().sleep_until_ns(START_NS + 40_000_000);
            cam.latest().unwrap().unwrap().data().to_vec()
        };
        let (a, b) = (render(), render());
        assert_eq!(a, b);
        assert!(a.iter().any(|&v| v != a[0]));
    }
}
