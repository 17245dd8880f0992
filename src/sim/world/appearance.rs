//! How the simulated camera image looks: everything a domain randomisation varies about the
//! picture (the geometry of the camera is in [`super::devices::randomize_camera`]).
//!
//! A frame is rendered in the [`Appearance`]'s palette and mat grain, then lit ([`Light`]: a
//! per-pixel gain for vignetting and a brightness gradient, plus a glare spot that washes colour
//! out towards white), then blurred and given sensor noise by the camera.

use super::effects::Effects;
use super::rng::SplitMix64;
use crate::sim::world::scene::{DEFAULT_PALETTE, Paint, Palette};

/// A bright glare spot (a lamp's reflection on the mat), in image fractions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Glare {
    /// Centre, as fractions of the image width and height.
    pub centre: (f64, f64),
    /// Standard deviation of its Gaussian profile, as a fraction of the image width.
    pub radius: f64,
    /// Fraction of the way to white at its centre, 0..=1.
    pub strength: f64,
}

/// How the camera image looks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Appearance {
    /// Colours after exposure and colour cast.
    pub palette: Palette,
    /// How strongly the mat grain shows (0: flat colours; see `scene::Shading`).
    pub grain: f64,
    /// Darkening at the image corners, 0..1 (gain 1 − vignette · r², r = 1 at a corner).
    pub vignette: f64,
    /// Brightness gradient across the image: direction \[rad\] in the image (0 = to the right,
    /// π/2 = downwards) and gain change from the centre to the edge along it.
    pub gradient: (f64, f64),
    pub glare: Option<Glare>,
    /// Standard deviation of the per-pixel noise \[8-bit units\].
    pub noise_std: f64,
    /// A [1 2 1]/4 blur in both directions (defocus, motion).
    pub blur: bool,
    /// Slow lighting change: brightness × (1 + amplitude · sin(2π t / period)).
    pub lighting_amplitude: f64,
    pub lighting_period_s: f64,
}

/// Floors beyond the road edge under [`Effects::FLOOR`]: light wood, concrete, white tiles,
/// blue-grey carpet (before exposure and cast).
const BRIGHT_FLOORS: [[u8; 3]; 4] = [
    [185, 150, 110],
    [170, 170, 165],
    [215, 212, 205],
    [95, 105, 140],
];

impl Appearance {
    /// A well-lit Duckietown with sensor noise only.
    pub fn nominal(noise_std: f64) -> Appearance {
        Appearance {
            palette: DEFAULT_PALETTE,
            grain: 0.0,
            vignette: 0.0,
            gradient: (0.0, 0.0),
            glare: None,
            noise_std,
            blur: false,
            lighting_amplitude: 0.0,
            lighting_period_s: 10.0,
        }
    }

    /// A random appearance with the `effects` asked for:
    /// * colour: exposure 0.6-1.4, per-channel colour cast ±15 %, each paint's colour jittered by
    ///   ±15, noise ×0.5-2, blur half of the time, lighting drifting by up to ±20 % over 5-20 s;
    /// * texture: mat grain 0.2-0.6;
    /// * light: vignetting 0.1-0.45, a gradient of up to ±35 %, a glare spot 6 times in 10
    ///   (radius 8-25 % of the width, 30-80 % of the way to white, in the lower 45 % of the image);
    /// * floor: light wood, concrete, white tiles or blue-grey carpet beyond the road.
    ///
    /// Every draw is made whatever `effects` holds, so one seed gives the same value of an effect
    /// whichever others are on.
    pub fn randomized(rng: &mut SplitMix64, noise_std: f64, effects: Effects) -> Appearance {
        let exposure = rng.range(0.6, 1.4);
        let cast = [
            rng.range(0.85, 1.15),
            rng.range(0.85, 1.15),
            rng.range(0.85, 1.15),
        ];
        let mut jitter = [[0.0; 3]; 6];
        for colour in jitter.iter_mut() {
            for c in colour.iter_mut() {
                *c = rng.range(-15.0, 15.0);
            }
        }
        let noise_scale = rng.range(0.5, 2.0);
        let blur = rng.unit() < 0.5;
        let lighting_amplitude = rng.range(0.0, 0.2);
        let lighting_period_s = rng.range(5.0, 20.0);
        let grain = rng.range(0.2, 0.6);
        let floor = BRIGHT_FLOORS[(rng.next_u64() % BRIGHT_FLOORS.len() as u64) as usize];
        let vignette = rng.range(0.1, 0.45);
        let gradient = (rng.range(0.0, std::f64::consts::TAU), rng.range(0.0, 0.35));
        let glare_on = rng.unit() < 0.6;
        let glare = Glare {
            centre: (rng.range(0.2, 0.8), rng.range(0.55, 0.95)),
            radius: rng.range(0.08, 0.25),
            strength: rng.range(0.3, 0.8),
        };

        let mut a = Appearance::nominal(noise_std);
        if effects.contains(Effects::FLOOR) {
            a.palette[Paint::Outside as usize] = floor;
        }
        if effects.contains(Effects::COLOUR) {
            for (colour, jitter) in a.palette.iter_mut().zip(&jitter) {
                for ((c, j), k) in colour.iter_mut().zip(jitter).zip(cast) {
                    *c = ((*c as f64 + j) * exposure * k).round().clamp(0.0, 255.0) as u8;
                }
            }
            a.noise_std = noise_std * noise_scale;
            a.blur = blur;
            a.lighting_amplitude = lighting_amplitude;
            a.lighting_period_s = lighting_period_s;
        }
        if effects.contains(Effects::TEXTURE) {
            a.grain = grain;
        }
        if effects.contains(Effects::LIGHT) {
            a.vignette = vignette;
            a.gradient = gradient;
            a.glare = glare_on.then_some(glare);
        }
        a
    }

    /// Whether the light is anything but even (a [`Light`] is needed).
    pub fn uneven_light(&self) -> bool {
        self.vignette != 0.0 || self.gradient.1 != 0.0 || self.glare.is_some()
    }
}

/// Uneven light as per-pixel tables for one image size: a gain in 1/256 and an amount added to
/// every channel (the glare). Built once per camera.
#[derive(Clone, Debug)]
pub struct Light {
    gain: Vec<u16>,
    glare: Vec<u8>,
}

impl Light {
    pub fn new(a: &Appearance, width: u32, height: u32) -> Light {
        let (w, h) = (width as f64, height as f64);
        let (cx, cy) = (w / 2.0, h / 2.0);
        let half_diagonal = cx.hypot(cy);
        let (gs, gc) = a.gradient.0.sin_cos();
        let mut gain = Vec::with_capacity((width * height) as usize);
        let mut glare = Vec::with_capacity((width * height) as usize);
        for v in 0..height {
            for u in 0..width {
                let (x, y) = (u as f64 + 0.5 - cx, v as f64 + 0.5 - cy);
                let r2 = (x * x + y * y) / (half_diagonal * half_diagonal);
                let along = (x * gc + y * gs) / half_diagonal;
                let g = (1.0 - a.vignette * r2) * (1.0 + a.gradient.1 * along);
                gain.push((g.max(0.0) * 256.0).round().min(u16::MAX as f64) as u16);
                let add = a.glare.map_or(0.0, |gl| {
                    let (dx, dy) = (
                        u as f64 + 0.5 - gl.centre.0 * w,
                        v as f64 + 0.5 - gl.centre.1 * h,
                    );
                    let s = gl.radius * w;
                    255.0 * gl.strength * (-(dx * dx + dy * dy) / (2.0 * s * s)).exp()
                });
                glare.push(add.round().clamp(0.0, 255.0) as u8);
            }
        }
        Light { gain, glare }
    }

    /// Light an RGB image of the size this was built for: c ← min(255, c · gain + glare).
    /// One multiply-add per byte, no allocation.
    pub fn apply(&self, rgb: &mut [u8]) {
        for ((px, &g), &add) in rgb.chunks_exact_mut(3).zip(&self.gain).zip(&self.glare) {
            for c in px {
                let lit = ((*c as u32 * g as u32 + 128) >> 8) + add as u32;
                *c = lit.min(255) as u8;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_effects_asked_for_change_and_each_keeps_its_draw() {
        let draw = |e| Appearance::randomized(&mut SplitMix64::new(3), 2.0, e);
        assert_eq!(draw(Effects::NONE), Appearance::nominal(2.0));
        let floor = draw(Effects::FLOOR);
        assert_ne!(floor.palette[Paint::Outside as usize], DEFAULT_PALETTE[4]);
        assert_eq!(floor.palette[Paint::Floor as usize], DEFAULT_PALETTE[0]);
        let light = draw(Effects::LIGHT);
        assert!(light.vignette > 0.0 && light.grain == 0.0 && light.palette == DEFAULT_PALETTE);
        let all = draw(Effects::ALL);
        assert_eq!(
            (all.vignette, all.gradient, all.glare),
            (light.vignette, light.gradient, light.glare),
            "the light of a seed does not depend on the other effects"
        );
        assert_eq!(all.grain, draw(Effects::TEXTURE).grain);
    }

    #[test]
    fn light_darkens_the_corners_brightens_along_its_gradient_and_glares_white() {
        let mut a = Appearance::nominal(0.0);
        a.vignette = 0.4;
        let (w, h) = (40, 30);
        let at = |rgb: &[u8], u: usize, v: usize| rgb[(v * w + u) * 3];
        let mut rgb = vec![100u8; w * h * 3];
        Light::new(&a, w as u32, h as u32).apply(&mut rgb);
        assert_eq!(at(&rgb, 20, 15), 100, "centre untouched");
        assert!(at(&rgb, 0, 0) <= 62, "corner ~0.6x: {}", at(&rgb, 0, 0));
        a.vignette = 0.0;
        a.gradient = (0.0, 0.3); // brighter to the right
        let mut rgb = vec![100u8; w * h * 3];
        Light::new(&a, w as u32, h as u32).apply(&mut rgb);
        assert!(at(&rgb, 39, 15) > 120 && at(&rgb, 0, 15) < 80);
        a.gradient = (0.0, 0.0);
        a.glare = Some(Glare {
            centre: (0.5, 0.5),
            radius: 0.1,
            strength: 0.8,
        });
        let mut rgb = vec![100u8; w * h * 3];
        Light::new(&a, w as u32, h as u32).apply(&mut rgb);
        let centre = &rgb[(15 * w + 20) * 3..][..3];
        assert!(centre.iter().all(|&c| c == 255), "washed out: {centre:?}");
        assert_eq!(at(&rgb, 0, 0), 100, "far from the spot");
    }
}
