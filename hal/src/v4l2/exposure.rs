//! Auto-exposure for raw Bayer capture.
//!
//! On the Jetson's raw V4L2 path there is no ISP, so nothing adjusts exposure to the light. This
//! is the simplest controller that is safe in a control loop: it measures the mean of green
//! samples in the region the vision pipeline looks at ([`roi_brightness`], a sparse sample so it
//! costs microseconds), and at most every `interval_ns` multiplies the exposure by
//! `target / brightness`, limited to a factor `max_step` per change and to `[min_us, max_us]`,
//! with a dead band so it settles instead of hunting. A long exposure blurs the lane markings of
//! a moving robot, so `max_us` is set well below the frame period.

use crate::{Frame, PixelFormat};

/// Auto-exposure settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AeParams {
    /// Wanted mean brightness of the region, as a fraction of full scale; (0, 1).
    pub target: f32,
    /// No change while |brightness − target| is at most this; [0, 0.5).
    pub deadband: f32,
    /// Largest factor of one change; > 1.
    pub max_step: f32,
    /// Smallest time between two changes \[ns\].
    pub interval_ns: u64,
    /// Exposure bounds \[µs\].
    pub min_us: u32,
    pub max_us: u32,
}

/// The controller's state.
#[derive(Clone, Debug)]
pub struct AutoExposure {
    params: AeParams,
    exposure_us: u32,
    last_change_ns: Option<u64>,
}

impl AutoExposure {
    /// Start from `exposure_us` (clamped into the bounds).
    pub fn new(params: AeParams, exposure_us: u32) -> Self {
        AutoExposure {
            params,
            exposure_us: exposure_us.clamp(params.min_us, params.max_us.max(params.min_us)),
            last_change_ns: None,
        }
    }

    pub fn exposure_us(&self) -> u32 {
        self.exposure_us
    }

    /// Feed one measurement (`brightness` in [0, 1]) at `now_ns`; the new exposure if it should
    /// change. Pure arithmetic, no allocation.
    pub fn update(&mut self, brightness: f32, now_ns: u64) -> Option<u32> {
        let p = self.params;
        if let Some(t) = self.last_change_ns
            && now_ns.saturating_sub(t) < p.interval_ns
        {
            return None;
        }
        if !brightness.is_finite() || (brightness - p.target).abs() <= p.deadband {
            return None;
        }
        // A black frame would ask for an infinite step; the step limit bounds it anyway.
        let ratio = (p.target / brightness.max(1e-3)).clamp(1.0 / p.max_step, p.max_step);
        let wanted = (self.exposure_us as f32 * ratio).round();
        let new = (wanted.max(0.0) as u32).clamp(p.min_us, p.max_us.max(p.min_us));
        if new == self.exposure_us {
            return None;
        }
        self.exposure_us = new;
        self.last_change_ns = Some(now_ns);
        Some(new)
    }
}

/// Mean brightness in [0, 1] of the green Bayer samples below `top_fraction` of the frame's
/// height, sampling every 8th 2×2 cell in both directions; `None` for non-Bayer formats (their
/// cameras have their own exposure control). Budget: 640×240 px region → 600 samples, ~2 µs.
pub fn roi_brightness(frame: &Frame<'_>, top_fraction: f32) -> Option<f32> {
    let (full, bytes) = match frame.format() {
        PixelFormat::BayerRggb8 => (255.0, 1),
        PixelFormat::BayerRggb10 => (1023.0, 2),
        _ => return None,
    };
    let h = frame.height();
    let y0 = ((h as f32 * top_fraction.clamp(0.0, 1.0)) as u32) & !1;
    let (mut sum, mut n) = (0u64, 0u64);
    let mut y = y0;
    while y + 1 < h {
        let row = frame.row(y);
        // RGGB: the green sample of an even row is at odd x.
        let mut x = 1usize;
        while x < frame.width() as usize {
            let v = if bytes == 1 {
                u64::from(row[x])
            } else {
                u64::from(u16::from_le_bytes([row[2 * x], row[2 * x + 1]]) & 0x3FF)
            };
            sum += v;
            n += 1;
            x += 16;
        }
        y += 16;
    }
    if n == 0 {
        return None;
    }
    Some((sum as f64 / n as f64 / full) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn params() -> AeParams {
        AeParams {
            target: 0.4,
            deadband: 0.05,
            max_step: 1.5,
            interval_ns: 200 * MS,
            min_us: 100,
            max_us: 20_000,
        }
    }

    #[test]
    fn dark_scene_raises_exposure_by_at_most_the_step_and_only_every_interval() {
        let mut ae = AutoExposure::new(params(), 1000);
        assert_eq!(ae.update(0.1, 0), Some(1500), "×4 wanted, ×1.5 allowed");
        assert_eq!(ae.update(0.1, 100 * MS), None, "rate limited");
        assert_eq!(ae.update(0.1, 200 * MS), Some(2250));
        // Towards the target, a proportional step: 0.4 / 0.32 = 1.25.
        assert_eq!(ae.update(0.32, 400 * MS), Some(2813));
    }

    #[test]
    fn bright_scene_lowers_exposure_and_bounds_hold() {
        let mut ae = AutoExposure::new(params(), 150);
        assert_eq!(ae.update(1.0, 0), Some(100), "clamped at min_us");
        assert_eq!(ae.update(1.0, 10_000 * MS), None, "already at the bound");
        let mut ae = AutoExposure::new(params(), 19_000);
        assert_eq!(
            ae.update(0.0, 0),
            Some(20_000),
            "clamped at max_us; black frame is finite"
        );
        assert_eq!(ae.exposure_us(), 20_000);
        // Start values outside the bounds are clamped.
        assert_eq!(AutoExposure::new(params(), 1_000_000).exposure_us(), 20_000);
    }

    #[test]
    fn inside_the_dead_band_or_nan_nothing_changes() {
        let mut ae = AutoExposure::new(params(), 1000);
        assert_eq!(ae.update(0.44, 0), None);
        assert_eq!(ae.update(0.36, 0), None);
        assert_eq!(ae.update(f32::NAN, 0), None);
        assert_eq!(ae.exposure_us(), 1000);
    }

    #[test]
    fn converges_on_a_linear_sensor() {
        // brightness = exposure · k: the controller must settle inside the dead band.
        let mut ae = AutoExposure::new(params(), 200);
        let k = 0.4 / 5000.0;
        let mut t = 0;
        for _ in 0..40 {
            ae.update(ae.exposure_us() as f32 * k, t);
            t += 250 * MS;
        }
        let b = ae.exposure_us() as f32 * k;
        assert!((b - 0.4).abs() <= 0.05, "settled at {b}");
    }

    #[test]
    fn brightness_reads_green_samples_of_the_roi() {
        // RG10 4×… frame: green samples (odd x of even rows) = 512, everything else 1023.
        let (w, h) = (64u32, 32u32);
        let mut data = vec![0u8; (w * h * 2) as usize];
        for y in 0..h {
            for x in 0..w {
                let v: u16 = if y % 2 == 0 && x % 2 == 1 { 512 } else { 1023 };
                let i = ((y * w + x) * 2) as usize;
                data[i..i + 2].copy_from_slice(&v.to_le_bytes());
            }
        }
        let f = Frame::new(
            &data,
            w,
            h,
            (w * 2) as usize,
            PixelFormat::BayerRggb10,
            0,
            0,
        )
        .unwrap();
        let b = roi_brightness(&f, 0.5).unwrap();
        assert!((b - 512.0 / 1023.0).abs() < 1e-6, "{b}");
        // Only the ROI counts: brighten the top half's greens, nothing changes.
        let g8: Vec<u8> = (0..w * h)
            .map(|i| if i / w < h / 2 { 255 } else { 51 })
            .collect();
        let f = Frame::new(&g8, w, h, w as usize, PixelFormat::BayerRggb8, 0, 0).unwrap();
        assert!((roi_brightness(&f, 0.5).unwrap() - 0.2).abs() < 1e-6);
        let f = Frame::new(&g8, w, h, w as usize, PixelFormat::Grey, 0, 0).unwrap();
        assert_eq!(roi_brightness(&f, 0.5), None);
    }
}
