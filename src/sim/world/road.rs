//! The map's road as a [`Scene`] for the shared renderer: dark tiles, solid white edges (4.8 cm),
//! a dashed yellow centre (2.4 cm, 5 cm dashes with 2.5 cm gaps), 21 cm lanes, curves as
//! quarter circles about the tile corner (Duckietown's appearance specification and
//! tile-map assembly guide). Intersections get white
//! edges on their closed sides, white corner arcs and red stop lines across each incoming lane.
//! Built once per map at start-up.

use std::f64::consts::FRAC_PI_2;

use super::map::{
    Dir, LANE_CENTRE_OFFSET_M, LANE_WIDTH_M, Map, TileKind, WHITE_WIDTH_M, YELLOW_WIDTH_M,
};
use crate::sim::world::scene::{Marking, Paint, Scene, Shape};

/// Distance from the road centre to the centre of the white edge tape \[m\].
pub const WHITE_CENTRE_OFFSET_M: f64 = YELLOW_WIDTH_M / 2.0 + LANE_WIDTH_M + WHITE_WIDTH_M / 2.0;
/// Yellow dashes: painted length and gap \[m\].
pub const YELLOW_DASH_M: (f64, f64) = (0.05, 0.025);

/// The scene of a map: every road tile and `asphalt` is dark floor, everything else outside.
pub fn scene(map: &Map) -> Scene {
    let s = map.tile_size_m;
    let h = s / 2.0;
    let mut scene = Scene::default();
    for row in 0..map.rows {
        for col in 0..map.cols {
            let kind = map.tile(col, row);
            if kind == TileKind::Outside {
                continue;
            }
            let (ox, oy) = map.tile_origin(col, row);
            scene.road.push((ox, oy, ox + s, oy + s));
            let c = (ox + h, oy + h);
            let open = kind.open_sides();
            let n_open = open.iter().filter(|&&o| o).count();
            let side_point = |d: Dir, along: f64, lateral: f64| {
                // A point `along` from the tile centre towards side d, `lateral` to its right.
                let (ux, uy) = d.vec();
                let (rx, ry) = d.right().vec();
                (
                    c.0 + ux * along + rx * lateral,
                    c.1 + uy * along + ry * lateral,
                )
            };
            let mut line = |a, b, width_m, paint, dash_m| {
                scene.markings.push(Marking {
                    shape: Shape::Segment { a, b },
                    width_m,
                    paint,
                    dash_m,
                })
            };
            match kind {
                TileKind::Straight(d) => {
                    line(
                        side_point(d, -h, 0.0),
                        side_point(d, h, 0.0),
                        YELLOW_WIDTH_M,
                        Paint::Yellow,
                        Some(YELLOW_DASH_M),
                    );
                    for lat in [-WHITE_CENTRE_OFFSET_M, WHITE_CENTRE_OFFSET_M] {
                        line(
                            side_point(d, -h, lat),
                            side_point(d, h, lat),
                            WHITE_WIDTH_M,
                            Paint::White,
                            None,
                        );
                    }
                }
                TileKind::CurveLeft(_) | TileKind::CurveRight(_) => {
                    let sides: Vec<Dir> =
                        Dir::ALL.into_iter().filter(|&d| open[d as usize]).collect();
                    let corner = (
                        c.0 + (sides[0].vec().0 + sides[1].vec().0) * h,
                        c.1 + (sides[0].vec().1 + sides[1].vec().1) * h,
                    );
                    // The quarter of the circle inside the tile starts at the angle pointing
                    // from the corner along one side and sweeps towards the other.
                    let to_centre = (c.0 - corner.0, c.1 - corner.1);
                    let mid = to_centre.1.atan2(to_centre.0);
                    let start_rad = mid - FRAC_PI_2 / 2.0;
                    for (radius, width_m, paint, dash_m) in [
                        (h, YELLOW_WIDTH_M, Paint::Yellow, Some(YELLOW_DASH_M)),
                        (h + WHITE_CENTRE_OFFSET_M, WHITE_WIDTH_M, Paint::White, None),
                        (h - WHITE_CENTRE_OFFSET_M, WHITE_WIDTH_M, Paint::White, None),
                    ] {
                        scene.markings.push(Marking {
                            shape: Shape::Arc {
                                centre: corner,
                                radius,
                                start_rad,
                                sweep_rad: FRAC_PI_2,
                            },
                            width_m,
                            paint,
                            dash_m,
                        });
                    }
                }
                TileKind::ThreeWayLeft(_) | TileKind::ThreeWayRight(_) | TileKind::FourWay
                    if n_open >= 3 =>
                {
                    for d in Dir::ALL {
                        if open[d as usize] {
                            // Stop line across the lane that enters through side d (the
                            // robot heading d.opposite() has it on its right).
                            let heading = d.opposite();
                            let (ux, uy) = heading.vec();
                            let (rx, ry) = heading.right().vec();
                            let at = h - WHITE_WIDTH_M / 2.0;
                            let from = YELLOW_WIDTH_M / 2.0;
                            let to = from + LANE_WIDTH_M;
                            let p = |lat: f64| (c.0 - ux * at + rx * lat, c.1 - uy * at + ry * lat);
                            line(p(from), p(to), WHITE_WIDTH_M, Paint::Red, None);
                        } else {
                            // A closed side: one white edge along it.
                            let (ux, uy) = d.vec();
                            let (rx, ry) = d.right().vec();
                            let e = WHITE_CENTRE_OFFSET_M;
                            line(
                                (c.0 + ux * e - rx * h, c.1 + uy * e - ry * h),
                                (c.0 + ux * e + rx * h, c.1 + uy * e + ry * h),
                                WHITE_WIDTH_M,
                                Paint::White,
                                None,
                            );
                        }
                    }
                    // White corner arcs between two open neighbouring sides.
                    for d in Dir::ALL {
                        if open[d as usize] && open[d.right() as usize] {
                            let corner = (
                                c.0 + (d.vec().0 + d.right().vec().0) * h,
                                c.1 + (d.vec().1 + d.right().vec().1) * h,
                            );
                            let to_centre = (c.0 - corner.0, c.1 - corner.1);
                            let mid = to_centre.1.atan2(to_centre.0);
                            scene.markings.push(Marking {
                                shape: Shape::Arc {
                                    centre: corner,
                                    radius: h - WHITE_CENTRE_OFFSET_M,
                                    start_rad: mid - FRAC_PI_2 / 2.0,
                                    sweep_rad: FRAC_PI_2,
                                },
                                width_m: WHITE_WIDTH_M,
                                paint: Paint::White,
                                dash_m: None,
                            });
                        }
                    }
                }
                _ => {}
            }
        }
    }
    debug_assert!((WHITE_CENTRE_OFFSET_M - LANE_CENTRE_OFFSET_M - 0.129).abs() < 1e-9);
    scene
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::world::lane_graph::LaneGraph;

    #[test]
    fn the_lane_centre_lies_between_yellow_on_its_left_and_white_on_its_right() {
        let m = Map::parse(
            "tiles:\n- [curve_left/W, straight/W, curve_left/N]\n- [straight/S, asphalt, straight/N]\n- [curve_left/S, straight/E, curve_left/E]\n",
        )
        .unwrap();
        let scene = scene(&m);
        let g = LaneGraph::new(&m);
        for p in &g.pieces {
            for frac in [0.1, 0.5, 0.9] {
                let q = p.point_at(p.length_m * frac);
                let (s, c) = q.yaw_rad.sin_cos();
                let at = |lat: f64| scene.paint_at((q.x_m - s * lat, q.y_m + c * lat));
                assert_eq!(at(0.0), Paint::Floor, "lane centre of {p:?} at {frac}");
                assert_eq!(at(-0.129), Paint::White, "white right of {p:?} at {frac}");
                assert_eq!(at(-0.095), Paint::Floor);
                // Yellow is dashed: somewhere within one dash period it is painted.
                let yellow = (0..15).any(|k| {
                    let d = k as f64 * 0.005;
                    let (ux, uy) = (c, s);
                    scene.paint_at((q.x_m - s * 0.117 + ux * d, q.y_m + c * 0.117 + uy * d))
                        == Paint::Yellow
                });
                assert!(yellow, "yellow left of {p:?} at {frac}");
            }
        }
        // The asphalt tile in the middle is dark floor, but carries no markings.
        assert_eq!(scene.paint_at((0.585 * 1.5, 0.585 * 1.5)), Paint::Floor);
    }
}
