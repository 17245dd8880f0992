//! `--plot OUT.png`: the runs' trajectories drawn over the map, as one bitmap a user can look
//! at. Drawn with `plotters`' bitmap backend and no text, so no system fonts are needed: the
//! road is painted from the simulator's own floor texture, each run is a coloured path with a
//! filled dot at its start and a ring where it ended.

use std::path::Path;

use anyhow::{Context, Result};
use plotters::prelude::*;

use super::episode::RunResult;
use super::world::Track;
use super::world::scene::{DEFAULT_PALETTE, Paint};

const COLOURS: [RGBColor; 8] = [
    RGBColor(230, 25, 75),
    RGBColor(60, 180, 75),
    RGBColor(0, 130, 200),
    RGBColor(245, 130, 48),
    RGBColor(145, 30, 180),
    RGBColor(70, 240, 240),
    RGBColor(240, 50, 230),
    RGBColor(210, 245, 60),
];

/// Write the map with every run's trajectory to `path` (PNG, or any format plotters' bitmap
/// encoder knows by the extension).
pub fn plot(path: &Path, track: &Track, runs: &[RunResult]) -> Result<()> {
    let (w_m, h_m) = track.map.extent_m();
    let scale = (1200.0 / w_m.max(h_m)).min(160.0);
    let (w, h) = ((w_m * scale).ceil() as u32, (h_m * scale).ceil() as u32);
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    let to_px = |x: f64, y: f64| ((x * scale) as i32, ((h_m - y) * scale) as i32);
    let colour = |p: u8| {
        let c = if p == Paint::Outside as u8 {
            [40, 90, 40]
        } else {
            DEFAULT_PALETTE[p as usize]
        };
        RGBColor(c[0], c[1], c[2])
    };
    let draw = || -> Result<()> {
        for py in 0..h {
            for px in 0..w {
                let x = (px as f64 + 0.5) / scale;
                let y = h_m - (py as f64 + 0.5) / scale;
                root.draw_pixel(
                    (px as i32, py as i32),
                    &colour(track.texture.paint_index(x, y)),
                )?;
            }
        }
        for (i, r) in runs.iter().enumerate() {
            let c = COLOURS[i % COLOURS.len()];
            let points: Vec<(i32, i32)> =
                r.trajectory.iter().map(|p| to_px(p.x_m, p.y_m)).collect();
            root.draw(&PathElement::new(points.clone(), c.stroke_width(2)))?;
            if let Some(&first) = points.first() {
                root.draw(&Circle::new(first, 6, c.filled()))?;
            }
            if let Some(&last) = points.last() {
                root.draw(&Circle::new(last, 7, c.stroke_width(2)))?;
            }
        }
        root.present()?;
        Ok(())
    };
    draw().with_context(|| format!("drawing the plot {}", path.display()))
}
