//! A floor with road markings, and a camera that sees it.
//!
//! Three pieces, shared by the simulator and by perception's golden tests so that both see the
//! same roads:
//! * [`Scene`]: markings as vector shapes on the floor plane (segments and arcs with a width, a
//!   paint and an optional dash pattern), in world metres (x east, y north).
//! * [`FloorTexture`]: the scene rasterised once into a palette-indexed texture (default 5 mm per
//!   texel: the 2.4 cm yellow tape is ~5 texels wide). Rasterising costs milliseconds at start-up
//!   and makes a frame cost one texel fetch per pixel.
//!   A texture may also carry a grain ([`FloorTexture::add_grain`]): a shade per texel, fixed to
//!   the floor, that a [`Shading`] turns into the look of a worn foam mat.
//! * [`Renderer`]: for every pixel, the floor point it sees in the robot frame is computed once
//!   from the [`CameraModel`]; a frame is then "rotate + translate by the robot pose, fetch the
//!   texel and its shade, look up the colour". About 3-5 ns per pixel; no allocation per frame.
//!
//! [`encode`] turns the rendered RGB image into any [`PixelFormat`] the camera could deliver.

use crate::hal::{CameraModel, PixelFormat, Projection};

/// What a texel is painted with. Indices into a [`Palette`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Paint {
    /// Road surface (black tiles).
    Floor = 0,
    White = 1,
    Yellow = 2,
    Red = 3,
    /// Outside the road: the area around the tiles.
    Outside = 4,
    /// Above the horizon.
    Sky = 5,
}

/// RGB colour of each [`Paint`], indexed by `Paint as usize`. Varying it per run is how lighting,
/// exposure and colour casts are simulated.
pub type Palette = [[u8; 3]; 6];

/// Colours of a well-lit Duckietown: matte black road, white and yellow tape.
pub const DEFAULT_PALETTE: Palette = [
    [28, 28, 30],    // floor
    [235, 235, 235], // white
    [230, 190, 20],  // yellow
    [200, 30, 30],   // red
    [70, 90, 70],    // outside (a greenish-grey mat)
    [120, 120, 125], // sky / walls
];

/// The shade of a texel without grain.
pub const NEUTRAL_SHADE: u8 = 128;

/// How much of the grain each paint shows: matte floor and mats all of it, tape a little, the
/// sky none.
const GRAIN_SHARE: [f64; 6] = [1.0, 0.25, 0.25, 0.25, 1.0, 0.0];

/// The colour of every (paint, shade) pair: a [`Palette`] with the grain folded in, so that a
/// pixel costs one table fetch whatever the texture. 4.6 KB; built per frame in microseconds.
#[derive(Clone, Debug)]
pub struct Shading {
    rgb: [[u8; 3]; 6 * 256],
}

impl Shading {
    /// `palette` modulated by the texels' shade: colour × (1 + `grain` · share · (shade − 128)/127),
    /// share per paint 1 for floor and mats, 0.25 for tape, 0 for the sky. `grain` 0 is the flat
    /// palette.
    pub fn new(palette: &Palette, grain: f64) -> Shading {
        let mut rgb = [[0u8; 3]; 6 * 256];
        for (p, colour) in palette.iter().enumerate() {
            for shade in 0..256 {
                let gain =
                    1.0 + grain * GRAIN_SHARE[p] * (shade as f64 - NEUTRAL_SHADE as f64) / 127.0;
                for (out, &c) in rgb[p * 256 + shade].iter_mut().zip(colour) {
                    *out = (c as f64 * gain).round().clamp(0.0, 255.0) as u8;
                }
            }
        }
        Shading { rgb }
    }

    #[inline]
    fn colour(&self, paint: u8, shade: u8) -> &[u8; 3] {
        &self.rgb[(paint as usize) << 8 | shade as usize]
    }
}

/// A hash of lattice point (i, j) to [-1, 1] (SplitMix64's finaliser).
fn lattice(i: i64, j: i64, seed: u64) -> f64 {
    let mut z = seed
        ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// Smoothly interpolated lattice noise at (x, y) in lattice units, in [-1, 1].
fn value_noise(x: f64, y: f64, seed: u64) -> f64 {
    let (fx, fy) = (x.floor(), y.floor());
    let (i, j) = (fx as i64, fy as i64);
    let smooth = |t: f64| t * t * (3.0 - 2.0 * t);
    let (tx, ty) = (smooth(x - fx), smooth(y - fy));
    let row = |j| lattice(i, j, seed) * (1.0 - tx) + lattice(i + 1, j, seed) * tx;
    row(j) * (1.0 - ty) + row(j + 1) * ty
}

/// A shape on the floor plane, in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// From `a` to `b`.
    Segment { a: (f64, f64), b: (f64, f64) },
    /// Centre, radius, start angle and signed sweep (counter-clockwise positive) \[rad\].
    Arc {
        centre: (f64, f64),
        radius: f64,
        start_rad: f64,
        sweep_rad: f64,
    },
}

impl Shape {
    /// (distance along the shape from its start, signed lateral distance from it) of point `p`,
    /// or `None` if `p` projects outside the shape's length.
    fn local(&self, p: (f64, f64)) -> Option<(f64, f64)> {
        match *self {
            Shape::Segment { a, b } => {
                let (dx, dy) = (b.0 - a.0, b.1 - a.1);
                let len = (dx * dx + dy * dy).sqrt();
                if len == 0.0 {
                    return None;
                }
                let (ux, uy) = (dx / len, dy / len);
                let (px, py) = (p.0 - a.0, p.1 - a.1);
                let s = px * ux + py * uy;
                (0.0..=len).contains(&s).then_some((s, -px * uy + py * ux))
            }
            Shape::Arc {
                centre,
                radius,
                start_rad,
                sweep_rad,
            } => {
                let (px, py) = (p.0 - centre.0, p.1 - centre.1);
                let r = (px * px + py * py).sqrt();
                let ang = py.atan2(px);
                let tau = std::f64::consts::TAU;
                let rel = if sweep_rad >= 0.0 {
                    (ang - start_rad).rem_euclid(tau)
                } else {
                    (start_rad - ang).rem_euclid(tau)
                };
                (rel <= sweep_rad.abs()).then_some((rel * radius, r - radius))
            }
        }
    }

    /// Axis-aligned bounds, grown by `margin`.
    fn bounds(&self, margin: f64) -> (f64, f64, f64, f64) {
        match *self {
            Shape::Segment { a, b } => (
                a.0.min(b.0) - margin,
                a.1.min(b.1) - margin,
                a.0.max(b.0) + margin,
                a.1.max(b.1) + margin,
            ),
            Shape::Arc { centre, radius, .. } => {
                let r = radius + margin;
                (centre.0 - r, centre.1 - r, centre.0 + r, centre.1 + r)
            }
        }
    }
}

/// A painted stripe along a shape.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Marking {
    pub shape: Shape,
    pub width_m: f64,
    pub paint: Paint,
    /// (painted length, gap length) \[m\], or `None` for a solid line.
    pub dash_m: Option<(f64, f64)>,
}

/// Where a right-hand lane's markings run, left of its centre line \[m\] (Duckietown's appearance
/// specification):
/// the middle of the yellow centre line, and of the white edge line (on the right). 21 cm of lane
/// lie between their inner edges.
pub const YELLOW_CENTRE_Y_M: f64 = 0.117;
pub const WHITE_EDGE_Y_M: f64 = -0.129;

impl Marking {
    /// The dashed yellow centre line along `shape`: 2.4 cm wide, 5 cm dashes, 2.5 cm gaps.
    pub fn yellow_centre(shape: Shape) -> Marking {
        Marking {
            shape,
            width_m: 0.024,
            paint: Paint::Yellow,
            dash_m: Some((0.05, 0.025)),
        }
    }

    /// The solid white edge line along `shape`: 4.8 cm wide.
    pub fn white_edge(shape: Shape) -> Marking {
        Marking {
            shape,
            width_m: 0.048,
            paint: Paint::White,
            dash_m: None,
        }
    }

    fn covers(&self, p: (f64, f64)) -> bool {
        let Some((s, d)) = self.shape.local(p) else {
            return false;
        };
        if d.abs() > self.width_m / 2.0 {
            return false;
        }
        match self.dash_m {
            Some((on, off)) => s.rem_euclid(on + off) < on,
            None => true,
        }
    }
}

/// Road surface areas and markings; later markings are painted over earlier ones.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Scene {
    /// Axis-aligned rectangles (x0, y0, x1, y1) of road surface; everything else is `Outside`.
    pub road: Vec<(f64, f64, f64, f64)>,
    pub markings: Vec<Marking>,
}

impl Scene {
    /// A straight right-hand lane along +x from `x0_m` to `x1_m`, its centre on y = 0 (a robot at
    /// the origin heading +x drives on it), on a tile-wide road (0.585 m).
    pub fn straight_lane(x0_m: f64, x1_m: f64) -> Scene {
        let along = |y| Shape::Segment {
            a: (x0_m, y),
            b: (x1_m, y),
        };
        Scene {
            road: vec![(x0_m, -0.2925, x1_m, 0.2925)],
            markings: vec![
                Marking::yellow_centre(along(YELLOW_CENTRE_Y_M)),
                Marking::white_edge(along(WHITE_EDGE_Y_M)),
            ],
        }
    }

    /// A right-hand lane whose centre line is the circle of `radius_m` through the origin,
    /// tangent to +x there, bending left (`left`) or right: from `behind_rad` before the origin
    /// to `ahead_rad` after it, in angle around the circle's centre. The road is the markings'
    /// bounding box and 2 m more, so that the camera sees no edge of it (the wide-angle lens sees
    /// a mat edge 1 m away, and its colour fringes throw the curve tests off).
    pub fn curved_lane(radius_m: f64, left: bool, behind_rad: f64, ahead_rad: f64) -> Scene {
        let s = if left { 1.0 } else { -1.0 };
        let along = |y: f64| Shape::Arc {
            centre: (0.0, s * radius_m),
            radius: radius_m - s * y,
            start_rad: -s * (std::f64::consts::FRAC_PI_2 + behind_rad),
            sweep_rad: s * (behind_rad + ahead_rad),
        };
        let mut scene = Scene {
            road: Vec::new(),
            markings: vec![
                Marking::yellow_centre(along(YELLOW_CENTRE_Y_M)),
                Marking::white_edge(along(WHITE_EDGE_Y_M)),
            ],
        };
        scene.pave(2.0);
        scene
    }

    /// Replace the road surface by the markings' bounding box widened by `margin_m`.
    pub fn pave(&mut self, margin_m: f64) {
        self.road.clear();
        let (x0, y0, x1, y1) = self.bounds();
        self.road
            .push((x0 - margin_m, y0 - margin_m, x1 + margin_m, y1 + margin_m));
    }

    /// The paint at world point `p`. For rasterising; too slow per pixel per frame.
    pub fn paint_at(&self, p: (f64, f64)) -> Paint {
        self.markings
            .iter()
            .rev()
            .find(|m| m.covers(p))
            .map(|m| m.paint)
            .unwrap_or_else(|| {
                if self
                    .road
                    .iter()
                    .any(|r| p.0 >= r.0 && p.0 <= r.2 && p.1 >= r.1 && p.1 <= r.3)
                {
                    Paint::Floor
                } else {
                    Paint::Outside
                }
            })
    }

    /// Bounds of everything in the scene.
    pub fn bounds(&self) -> (f64, f64, f64, f64) {
        let mut b = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        let boxes = self
            .road
            .iter()
            .copied()
            .chain(self.markings.iter().map(|m| m.shape.bounds(m.width_m)));
        for r in boxes {
            b = (b.0.min(r.0), b.1.min(r.1), b.2.max(r.2), b.3.max(r.3));
        }
        b
    }
}

/// The scene as a grid of [`Paint`] bytes. Texel (i, j) covers world
/// `[x0 + i·res, x0 + (i+1)·res) × [y0 + j·res, …)`; points outside the grid are `Outside`.
/// Beside each paint, a shade byte ([`NEUTRAL_SHADE`] unless [`FloorTexture::add_grain`] ran).
#[derive(Clone, Debug)]
pub struct FloorTexture {
    texels: Vec<u8>,
    shades: Vec<u8>,
    cols: usize,
    rows: usize,
    x0: f64,
    y0: f64,
    inv_res: f64,
}

impl FloorTexture {
    /// Rasterise `scene` at `resolution_m` per texel, sampling each texel's centre, with a
    /// `margin_m` of `Outside` around the scene's bounds.
    pub fn rasterize(scene: &Scene, resolution_m: f64, margin_m: f64) -> FloorTexture {
        let (bx0, by0, bx1, by1) = scene.bounds();
        let (x0, y0) = (bx0 - margin_m, by0 - margin_m);
        let cols = (((bx1 + margin_m) - x0) / resolution_m).ceil().max(1.0) as usize;
        let rows = (((by1 + margin_m) - y0) / resolution_m).ceil().max(1.0) as usize;
        let mut texels = vec![Paint::Outside as u8; cols * rows];
        // Paint road rectangles, then each marking within its own bounds only: far cheaper than
        // asking every texel about every marking.
        let to_range = |lo: f64, hi: f64, origin: f64, n: usize| {
            let a = (((lo - origin) / resolution_m).floor().max(0.0) as usize).min(n);
            let b = (((hi - origin) / resolution_m).ceil().max(0.0) as usize).min(n);
            a..b
        };
        let centre = |i: usize, j: usize| {
            (
                x0 + (i as f64 + 0.5) * resolution_m,
                y0 + (j as f64 + 0.5) * resolution_m,
            )
        };
        for r in &scene.road {
            for j in to_range(r.1, r.3, y0, rows) {
                for i in to_range(r.0, r.2, x0, cols) {
                    let p = centre(i, j);
                    if p.0 >= r.0 && p.0 <= r.2 && p.1 >= r.1 && p.1 <= r.3 {
                        texels[j * cols + i] = Paint::Floor as u8;
                    }
                }
            }
        }
        for m in &scene.markings {
            let b = m.shape.bounds(m.width_m);
            for j in to_range(b.1, b.3, y0, rows) {
                for i in to_range(b.0, b.2, x0, cols) {
                    if m.covers(centre(i, j)) {
                        texels[j * cols + i] = m.paint as u8;
                    }
                }
            }
        }
        FloorTexture {
            shades: vec![NEUTRAL_SHADE; texels.len()],
            texels,
            cols,
            rows,
            x0,
            y0,
            inv_res: 1.0 / resolution_m,
        }
    }

    /// Give every texel a shade fixed to the floor, from `seed`: grain at the texel (5 mm), mottling
    /// at ~4 cm, worn and stained patches at ~40 cm, and a dark seam along the edges of the
    /// `mat_m`-square foam mats the road is laid on. How strongly it shows is the [`Shading`]'s
    /// `grain`. Milliseconds per square metre, at start-up.
    pub fn add_grain(&mut self, seed: u64, mat_m: f64) {
        let res = 1.0 / self.inv_res;
        let seam_half_m = 0.003;
        for j in 0..self.rows {
            let y = self.y0 + (j as f64 + 0.5) * res;
            for i in 0..self.cols {
                let x = self.x0 + (i as f64 + 0.5) * res;
                let on_seam = [x, y].iter().any(|&c| {
                    let d = c.rem_euclid(mat_m);
                    d.min(mat_m - d) < seam_half_m
                });
                let v = if on_seam {
                    -0.9
                } else {
                    0.35 * lattice(i as i64, j as i64, seed)
                        + 0.35 * value_noise(x / 0.04, y / 0.04, seed ^ 0x4D07)
                        + 0.30 * value_noise(x / 0.4, y / 0.4, seed ^ 0x57A1)
                };
                self.shades[j * self.cols + i] =
                    (NEUTRAL_SHADE as f64 + 127.0 * v).round().clamp(0.0, 255.0) as u8;
            }
        }
    }

    /// The paint at world point (x, y): one multiply-add per axis and a byte fetch.
    #[inline]
    pub fn paint_index(&self, x: f64, y: f64) -> u8 {
        let i = ((x - self.x0) * self.inv_res).floor();
        let j = ((y - self.y0) * self.inv_res).floor();
        if i < 0.0 || j < 0.0 || i >= self.cols as f64 || j >= self.rows as f64 {
            return Paint::Outside as u8;
        }
        self.texels[j as usize * self.cols + i as usize]
    }
}

/// A robot pose on the floor: position \[m\] and heading \[rad\] (counter-clockwise from +x).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose2 {
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
}

/// Renders what the camera of a robot at a pose sees, as RGB24.
#[derive(Clone, Debug)]
pub struct Renderer {
    width: u32,
    height: u32,
    /// Per pixel, the floor point it sees in the robot frame, or NaN for sky.
    ground: Vec<(f32, f32)>,
}

impl Renderer {
    /// Precompute each pixel's floor point (pixel centres). Costs one undistortion per pixel,
    /// once.
    pub fn new(camera: &CameraModel) -> Renderer {
        Renderer::for_projection(&Projection::Model(*camera))
    }

    /// The same through any projection: a Duckietown calibration renders what the calibrated
    /// camera sees, pixel for pixel where its own undistortion and homography put the floor.
    pub fn for_projection(camera: &Projection) -> Renderer {
        let (width, height) = camera.image_size();
        let mut ground = Vec::with_capacity((width * height) as usize);
        for v in 0..height {
            for u in 0..width {
                ground.push(
                    match camera.pixel_to_ground(u as f64 + 0.5, v as f64 + 0.5) {
                        // Rays that reach the floor only beyond 20 m look like the horizon.
                        Some((x, y)) if x < 20.0 => (x as f32, y as f32),
                        _ => (f32::NAN, f32::NAN),
                    },
                );
            }
        }
        Renderer {
            width,
            height,
            ground,
        }
    }

    pub fn width(&self) -> u32 {
        self.width
    }
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Render in the flat colours of `palette`, ignoring any grain (see [`Renderer::render_shaded`]).
    pub fn render_rgb(
        &self,
        texture: &FloorTexture,
        pose: Pose2,
        palette: &Palette,
        rgb: &mut [u8],
    ) {
        self.render_shaded(texture, pose, &Shading::new(palette, 0.0), rgb);
    }

    /// Render into `rgb` (width·height·3 bytes, rows top first). ~1-3 ns per pixel, no
    /// allocation. Panics if `rgb` has the wrong length. Agrees with [`FloorTexture::paint_index`]
    /// at every pixel's floor point (up to f32 rounding exactly on a texel edge).
    pub fn render_shaded(
        &self,
        texture: &FloorTexture,
        pose: Pose2,
        shading: &Shading,
        rgb: &mut [u8],
    ) {
        assert_eq!(rgb.len(), self.ground.len() * 3, "RGB buffer size");
        let (s, c) = pose.yaw_rad.sin_cos();
        // The texel coordinates are affine in the robot-frame floor point: fold the pose and the
        // texture's origin and resolution into six f32 coefficients once per frame, so a pixel
        // costs four multiply-adds, two compares and a fetch. (f32 keeps 0.4 µm at 6 m, far
        // below a 5 mm texel.)
        let t = texture;
        let k = t.inv_res;
        let (u0, ux, uy) = (
            ((pose.x_m - t.x0) * k) as f32,
            (c * k) as f32,
            (-s * k) as f32,
        );
        let (v0, vx, vy) = (
            ((pose.y_m - t.y0) * k) as f32,
            (s * k) as f32,
            (c * k) as f32,
        );
        let (cols, rows) = (t.cols as f32, t.rows as f32);
        for (px, &(gx, gy)) in rgb.chunks_exact_mut(3).zip(&self.ground) {
            let (paint, shade) = if gx.is_nan() {
                (Paint::Sky as u8, NEUTRAL_SHADE)
            } else {
                let u = u0 + ux * gx + uy * gy;
                let v = v0 + vx * gx + vy * gy;
                if u >= 0.0 && v >= 0.0 && u < cols && v < rows {
                    let k = v as usize * t.cols + u as usize;
                    (t.texels[k], t.shades[k])
                } else {
                    (Paint::Outside as u8, NEUTRAL_SHADE)
                }
            };
            px.copy_from_slice(shading.colour(paint, shade));
        }
    }
}

/// Bytes one `width`×`height` frame of `format` needs (tightly packed).
pub fn frame_len(format: PixelFormat, width: u32, height: u32) -> usize {
    format.min_stride(width) * height as usize
}

/// BT.601 luma of an RGB pixel, full range, rounded: what GREY frames carry.
#[inline]
pub fn luma(r: u8, g: u8, b: u8) -> u8 {
    ((77 * r as u32 + 150 * g as u32 + 29 * b as u32 + 128) >> 8) as u8
}

/// Convert a tightly packed RGB24 image into `format` in `out` (tightly packed; see
/// [`frame_len`]). YUYV is BT.601 *limited* range (Y 16..=235, Cb/Cr 16..=240: V4L2's default
/// quantisation for YUV), chroma of each pixel pair averaged; GREY is full-range BT.601 luma
/// ([`luma`]); Bayer is RGGB (even rows R G, odd rows G B) and RG10 carries 10-bit samples
/// (`v·4 + v/64`, so 255 → 1023) in little-endian u16. No allocation.
pub fn encode(rgb: &[u8], width: u32, height: u32, format: PixelFormat, out: &mut [u8]) {
    let (w, h) = (width as usize, height as usize);
    assert_eq!(rgb.len(), w * h * 3, "RGB buffer size");
    assert_eq!(
        out.len(),
        frame_len(format, width, height),
        "output buffer size"
    );
    match format {
        PixelFormat::Rgb24 => out.copy_from_slice(rgb),
        PixelFormat::Grey => {
            for (o, p) in out.iter_mut().zip(rgb.chunks_exact(3)) {
                *o = luma(p[0], p[1], p[2]);
            }
        }
        PixelFormat::Yuyv => {
            for (o, p) in out.chunks_exact_mut(4).zip(rgb.chunks_exact(6)) {
                let (y0, u0, v0) = rgb_to_ycbcr_limited(p[0], p[1], p[2]);
                let (y1, u1, v1) = rgb_to_ycbcr_limited(p[3], p[4], p[5]);
                o[0] = y0;
                o[1] = (u0 as u16 + u1 as u16).div_ceil(2) as u8;
                o[2] = y1;
                o[3] = (v0 as u16 + v1 as u16).div_ceil(2) as u8;
            }
        }
        PixelFormat::BayerRggb8 | PixelFormat::BayerRggb10 => {
            for y in 0..h {
                for x in 0..w {
                    // RGGB: channel 0 (R) at even/even, 2 (B) at odd/odd, G elsewhere.
                    let ch = match (y % 2, x % 2) {
                        (0, 0) => 0,
                        (1, 1) => 2,
                        _ => 1,
                    };
                    let v = rgb[(y * w + x) * 3 + ch];
                    if format == PixelFormat::BayerRggb8 {
                        out[y * w + x] = v;
                    } else {
                        let v10 = (v as u16) * 4 + (v as u16) / 64;
                        out[(y * w + x) * 2..(y * w + x) * 2 + 2]
                            .copy_from_slice(&v10.to_le_bytes());
                    }
                }
            }
        }
    }
}

/// BT.601 limited-range Y, Cb, Cr of an RGB pixel (integer, rounded).
#[inline]
pub fn rgb_to_ycbcr_limited(r: u8, g: u8, b: u8) -> (u8, u8, u8) {
    let (r, g, b) = (r as i32, g as i32, b as i32);
    let y = (66 * r + 129 * g + 25 * b + 128) >> 8;
    let cb = (-38 * r - 74 * g + 112 * b + 128) >> 8;
    let cr = (112 * r - 94 * g - 18 * b + 128) >> 8;
    ((y + 16) as u8, (cb + 128) as u8, (cr + 128) as u8)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight_road() -> Scene {
        Scene::straight_lane(-1.0, 3.0)
    }

    #[test]
    fn paint_follows_the_markings_and_dashes() {
        let s = straight_road();
        assert_eq!(s.paint_at((0.5, -0.129)), Paint::White);
        assert_eq!(s.paint_at((0.5, 0.0)), Paint::Floor);
        // Dashes start at the segment's start, x = -1: painted for 5 cm, then a 2.5 cm gap.
        assert_eq!(s.paint_at((-0.99, 0.117)), Paint::Yellow);
        assert_eq!(s.paint_at((-0.94, 0.117)), Paint::Floor, "in a dash gap");
        assert_eq!(s.paint_at((0.5, 0.5)), Paint::Outside);
    }

    #[test]
    fn arcs_cover_their_sweep_only() {
        let m = Marking {
            shape: Shape::Arc {
                centre: (0.0, 0.0),
                radius: 1.0,
                start_rad: 0.0,
                sweep_rad: std::f64::consts::FRAC_PI_2,
            },
            width_m: 0.05,
            paint: Paint::White,
            dash_m: None,
        };
        assert!(m.covers((0.0, 1.0)));
        let d = std::f64::consts::FRAC_1_SQRT_2;
        assert!(m.covers((d, d)));
        assert!(!m.covers((-d, d)));
        assert!(!m.covers((0.5, 0.5)));
        let cw = Marking {
            shape: Shape::Arc {
                centre: (0.0, 0.0),
                radius: 1.0,
                start_rad: 0.0,
                sweep_rad: -std::f64::consts::FRAC_PI_2,
            },
            ..m
        };
        assert!(cw.covers((d, -d)));
        assert!(!cw.covers((d, d)));
    }

    #[test]
    fn texture_matches_the_vector_scene_at_texel_centres() {
        let s = straight_road();
        let t = FloorTexture::rasterize(&s, 0.005, 0.1);
        for &p in &[
            (0.5, -0.129),
            (0.5, 0.0),
            (0.0125, 0.117),
            (0.5, 0.5),
            (9.0, 9.0),
        ] {
            assert_eq!(t.paint_index(p.0, p.1), s.paint_at(p) as u8, "at {p:?}");
        }
    }

    /// A 64x48 camera, 75° of vertical field, 10 cm up, 6.6 cm ahead of the axle, pitched down
    /// 19°, with radial distortion `k1`.
    fn small_camera(k1: f64) -> CameraModel {
        CameraModel::from_fov(
            64,
            48,
            75f64.to_radians(),
            k1,
            0.0,
            0.10,
            0.066,
            19f64.to_radians(),
        )
    }

    #[test]
    fn the_robot_on_the_lane_centre_sees_yellow_left_and_white_right() {
        let r = Renderer::new(&small_camera(0.0));
        let t = FloorTexture::rasterize(&straight_road(), 0.005, 0.1);
        let mut rgb = vec![0; 64 * 48 * 3];
        r.render_rgb(&t, Pose2::default(), &DEFAULT_PALETTE, &mut rgb);
        let count = |paint: Paint, columns: std::ops::Range<usize>| {
            (20..48)
                .flat_map(|row| columns.clone().map(move |x| (row * 64 + x) * 3))
                .filter(|&i| rgb[i..i + 3] == DEFAULT_PALETTE[paint as usize])
                .count()
        };
        assert!(count(Paint::White, 32..64) > 20, "white edge on the right");
        assert_eq!(count(Paint::White, 0..32), 0, "no white on the left");
        assert!(
            count(Paint::Yellow, 0..32) > 5,
            "yellow centre line on the left"
        );
        assert_eq!(count(Paint::Yellow, 32..64), 0, "no yellow on the right");
        // Top row is above the horizon.
        assert_eq!(rgb[0..3], DEFAULT_PALETTE[Paint::Sky as usize]);
    }

    #[test]
    fn rendered_pixels_show_the_paint_of_their_floor_point_at_any_pose() {
        let r = Renderer::new(&small_camera(-0.05));
        let t = FloorTexture::rasterize(&straight_road(), 0.005, 0.1);
        let mut rgb = vec![0; 64 * 48 * 3];
        let mut palette = DEFAULT_PALETTE;
        palette[Paint::Outside as usize] = [1, 2, 3]; // distinct from every other paint
        for pose in [
            Pose2::default(),
            Pose2 {
                x_m: 0.7,
                y_m: 0.05,
                yaw_rad: 0.4,
            },
            Pose2 {
                x_m: 2.0,
                y_m: -0.1,
                yaw_rad: -2.8,
            },
        ] {
            r.render_rgb(&t, pose, &palette, &mut rgb);
            let (s, c) = pose.yaw_rad.sin_cos();
            let mut mismatches = 0;
            for (i, &(gx, gy)) in r.ground.iter().enumerate() {
                let expect = if gx.is_nan() {
                    Paint::Sky as u8
                } else {
                    let (gx, gy) = (gx as f64, gy as f64);
                    t.paint_index(pose.x_m + c * gx - s * gy, pose.y_m + s * gx + c * gy)
                };
                if rgb[i * 3..i * 3 + 3] != palette[expect as usize] {
                    mismatches += 1;
                }
            }
            assert!(mismatches <= 2, "{mismatches} pixels differ at {pose:?}");
        }
    }

    #[test]
    fn grain_shades_floor_and_mats_fully_tape_a_little_and_seams_dark() {
        let mut t = FloorTexture::rasterize(&straight_road(), 0.005, 0.1);
        let flat = t.clone();
        t.add_grain(7, 0.5);
        let (cols, rows) = (t.cols, t.rows);
        let spread = |paint: Paint| {
            let s: Vec<f64> = (0..cols * rows)
                .filter(|&k| t.texels[k] == paint as u8)
                .map(|k| t.shades[k] as f64)
                .collect();
            let mean = s.iter().sum::<f64>() / s.len() as f64;
            (s.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / s.len() as f64).sqrt()
        };
        assert!(spread(Paint::Floor) > 15.0, "grain on the floor");
        assert_eq!(t.texels, flat.texels, "paint unchanged");
        // A texel on a seam (x a multiple of the mat size) is dark in any shading with grain.
        let i = ((0.5 - t.x0) * t.inv_res) as usize;
        let seam = t.shades[rows / 2 * cols + i];
        assert!(seam < 30, "seam shade {seam}");
        let shaded = Shading::new(&DEFAULT_PALETTE, 0.5);
        let floor = DEFAULT_PALETTE[Paint::Floor as usize][0] as f64;
        let white = DEFAULT_PALETTE[Paint::White as usize][0] as f64;
        let (f, w) = (Paint::Floor as u8, Paint::White as u8);
        assert!(shaded.colour(f, 0)[0] as f64 <= (floor * 0.5).round());
        assert!(shaded.colour(w, 0)[0] as f64 >= (white * 0.87).round());
        assert_eq!(
            Shading::new(&DEFAULT_PALETTE, 0.0).colour(f, 0),
            &DEFAULT_PALETTE[0]
        );
        // Rendering with grain is deterministic and differs from the flat render.
        let cam = CameraModel::from_fov(64, 48, 1.3, 0.0, 0.0, 0.1, 0.066, 0.33);
        let r = Renderer::new(&cam);
        let (mut a, mut b) = (vec![0; 64 * 48 * 3], vec![0; 64 * 48 * 3]);
        r.render_shaded(&t, Pose2::default(), &shaded, &mut a);
        r.render_rgb(&t, Pose2::default(), &DEFAULT_PALETTE, &mut b);
        assert_ne!(a, b);
        let mut again = FloorTexture::rasterize(&straight_road(), 0.005, 0.1);
        again.add_grain(7, 0.5);
        assert_eq!(again.shades, t.shades, "seeded");
    }

    #[test]
    fn encodings_have_the_documented_values() {
        let rgb = [255, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 255]; // 2x2: R G / B W
        let mut grey = [0; 4];
        encode(&rgb, 2, 2, PixelFormat::Grey, &mut grey);
        assert_eq!(grey, [77, 149, 29, 255]);
        let mut bayer = [0; 4];
        encode(&rgb, 2, 2, PixelFormat::BayerRggb8, &mut bayer);
        assert_eq!(
            bayer,
            [255, 255, 0, 255],
            "R of red, G of green, G of blue, B of white"
        );
        let mut rg10 = [0; 8];
        encode(&rgb, 2, 2, PixelFormat::BayerRggb10, &mut rg10);
        assert_eq!(u16::from_le_bytes([rg10[0], rg10[1]]), 1023);
        assert_eq!(u16::from_le_bytes([rg10[4], rg10[5]]), 0);
        let mut yuyv = [0; 8];
        encode(&rgb, 2, 2, PixelFormat::Yuyv, &mut yuyv);
        assert_eq!(rgb_to_ycbcr_limited(255, 255, 255), (235, 128, 128));
        assert_eq!(rgb_to_ycbcr_limited(0, 0, 0), (16, 128, 128));
        assert_eq!(yuyv[4], rgb_to_ycbcr_limited(0, 0, 255).0);
    }
}
