//! A [`Shot`] turned into what the page draws: the frame downscaled to PNG, each mask as PNG, and
//! the overlays (regions, segments, fitted lines, the estimated lane centre) as JSON in the
//! downscaled frame's pixels. On the view's thread, once per new shot, whoever asks first.

use serde_json::{Value, json};

use super::tap::Shot;
use crate::hal::{Frame, Projection};
use crate::vision::LineKind;
use crate::vision::inspect::encode_png;
use crate::vision::roi::RoiGeometry;

/// Widest frame the page is sent \[px\]: a larger one is decimated to at most this.
const MAX_VIEW_WIDTH: u32 = 320;

/// One shot, encoded.
#[derive(Clone, Debug, Default)]
pub struct Encoded {
    pub number: u64,
    pub frame_png: Vec<u8>,
    /// By [`LineKind::index`]; empty without a pipeline.
    pub mask_png: [Vec<u8>; 2],
    pub overlay: Value,
}

/// Encode `shot`; `camera` projects the lane centre into the frame.
pub fn encode(shot: &Shot, camera: &Projection) -> anyhow::Result<Encoded> {
    let shape = shot.shape.ok_or_else(|| anyhow::anyhow!("no frame yet"))?;
    let scale = shape.width.div_ceil(MAX_VIEW_WIDTH).max(1);
    let whole = RoiGeometry::new(shape.width, shape.height, shape.format, 0.0, scale);
    let (w, h) = (whole.width as usize, whole.height as usize);
    let mut rgb = vec![0u8; w * h * 3];
    let frame = Frame::new(
        &shot.pixels,
        shape.width,
        shape.height,
        shape.format.min_stride(shape.width),
        shape.format,
        0,
        0,
    )?;
    whole.convert(&frame, &mut rgb);
    let mut frame_png = Vec::new();
    encode_png(
        &mut frame_png,
        w,
        h,
        png::ColorType::Rgb,
        &rgb,
        png::Compression::Fast,
    )?;
    let mut mask_png = [Vec::new(), Vec::new()];
    if let Some(roi) = &shot.roi {
        for kind in LineKind::BOTH {
            let mask = &shot.masks[kind.index()];
            let mut out = Vec::new();
            encode_png(
                &mut out,
                roi.width as usize,
                roi.height as usize,
                png::ColorType::Grayscale,
                mask,
                png::Compression::Fast,
            )?;
            mask_png[kind.index()] = out;
        }
    }
    Ok(Encoded {
        number: shot.number,
        frame_png,
        mask_png,
        overlay: overlay(shot, camera, scale as f64, (w, h)),
    })
}

/// The overlays in the downscaled frame's pixels (the frame divided by `scale`).
fn overlay(shot: &Shot, camera: &Projection, scale: f64, (w, h): (usize, usize)) -> Value {
    let to_view = |(x, y): (f64, f64)| [round1(x / scale), round1(y / scale)];
    let e = &shot.estimate;
    // The lane centre ahead, in the robot frame: y(x) = −offset − x·tan(heading) + κx²/2.
    let kappa = e.curvature_per_m.unwrap_or(0.0) as f64;
    let (offset, heading) = (e.offset_m as f64, e.heading_rad as f64);
    let centre: Vec<_> = if e.found.any() {
        (0..=24)
            .map(|i| 0.08 + 0.02 * i as f64)
            .filter_map(|x| {
                let y = -offset - x * heading.tan() + 0.5 * kappa * x * x;
                // Where the configured camera sees the floor point the fit placed there.
                let (x, y) = shot.pitch.map_or(Some((x, y)), |p| p.unapply((x, y)))?;
                camera.ground_to_pixel(x, y)
            })
            .map(to_view)
            .filter(|p| (0.0..=h as f64).contains(&p[1]) && (-1.0..=w as f64 + 1.0).contains(&p[0]))
            .collect()
    } else {
        Vec::new()
    };
    let mut markings = serde_json::Map::new();
    if let Some(roi) = &shot.roi {
        let frame = |x: f64, y: f64| to_view(roi.frame_point(x, y));
        for kind in LineKind::BOTH {
            let i = kind.index();
            let r = &shot.regions[i];
            let (top, bottom) = (0.0, roi.height as f64);
            let fit = &shot.fits[i];
            markings.insert(
                kind.name().into(),
                json!({
                    "region": [frame(r.start as f64, top), frame(r.end as f64, bottom)],
                    "segments": shot.segments[i].iter().map(|s| {
                        [frame(s.x1 as f64 + 0.5, s.y1 as f64 + 0.5),
                         frame(s.x2 as f64 + 0.5, s.y2 as f64 + 0.5)]
                    }).collect::<Vec<_>>(),
                    "fit": fit.found.then(|| {
                        let at = |y: f64| frame(fit.image_p + fit.image_q * y, y);
                        [at(fit.image_y_top), at(fit.image_y_bottom + 1.0)]
                    }),
                    "mask_rect": [frame(0.0, 0.0), frame(roi.width as f64, roi.height as f64)],
                }),
            );
        }
    }
    json!({
        "number": shot.number,
        "width": w,
        "height": h,
        "centre": centre,
        "markings": markings,
        "learned": shot.adaptation.map(|a| json!({
            "pitch_correction_deg": a.pitch_correction_rad.map(f64::to_degrees),
            "pitch_frames": a.pitch_frames,
            "lane_width_m": a.lane_width_m,
            "configured_lane_width_m": a.configured_lane_width_m,
        })),
    })
}

fn round1(v: f64) -> f64 {
    (v * 10.0).round() / 10.0
}
