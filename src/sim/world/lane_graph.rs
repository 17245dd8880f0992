//! The lane graph of a map: the right-hand lane through every road tile, piece by piece.
//!
//! Every road tile carries one [`LanePiece`] per (entry side, exit side) pair: the centre line of
//! the right-hand lane for that way through the tile, a straight line 0.117 m right of the road
//! centre or a quarter circle about the tile corner (left turns on the outer radius
//! 0.2925 + 0.117 m, right turns on the inner 0.2925 − 0.117 m). Lane poses (offset, heading,
//! curvature, distance along), start poses and the simulator's metrics all come from these
//! pieces. Nothing here runs per pixel; a lane-pose query is a tile lookup and a few pieces.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use super::map::{Dir, LANE_CENTRE_OFFSET_M, Map};
use crate::sim::world::scene::Pose2;

/// The shape of one lane piece's centre line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PieceShape {
    Line {
        start: (f64, f64),
    },
    /// A quarter circle about `corner`; `left` = counter-clockwise.
    Arc {
        corner: (f64, f64),
        radius_m: f64,
        left: bool,
        /// Angle of the start point seen from the corner \[rad\].
        start_rad: f64,
    },
}

/// One way through one tile on the right-hand lane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LanePiece {
    pub col: usize,
    pub row: usize,
    /// Heading when entering and when leaving.
    pub entry: Dir,
    pub exit: Dir,
    pub shape: PieceShape,
    pub length_m: f64,
}

/// Where a robot is relative to a lane piece. Signs follow `ducklane::lane`: offset positive =
/// left of the lane centre, heading positive = pointing left of the lane direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LanePose {
    pub piece: usize,
    pub offset_m: f64,
    pub heading_rad: f64,
    pub curvature_per_m: f64,
    /// Distance along the piece from its start \[m\] (may be slightly outside 0..=length).
    pub along_m: f64,
}

/// Wrap an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w <= -PI { w + TAU } else { w }
}

impl LanePiece {
    /// Pose (position, lane direction) at distance `s` along the piece.
    pub fn point_at(&self, s: f64) -> Pose2 {
        match self.shape {
            PieceShape::Line { start } => {
                let (ux, uy) = self.entry.vec();
                Pose2 {
                    x_m: start.0 + ux * s,
                    y_m: start.1 + uy * s,
                    yaw_rad: self.entry.yaw_rad(),
                }
            }
            PieceShape::Arc {
                corner,
                radius_m,
                left,
                start_rad,
            } => {
                let sign = if left { 1.0 } else { -1.0 };
                let a = start_rad + sign * s / radius_m;
                Pose2 {
                    x_m: corner.0 + radius_m * a.cos(),
                    y_m: corner.1 + radius_m * a.sin(),
                    yaw_rad: wrap_angle(a + sign * FRAC_PI_2),
                }
            }
        }
    }

    /// Curvature of the lane centre, positive = bends left [1/m].
    pub fn curvature_per_m(&self) -> f64 {
        match self.shape {
            PieceShape::Line { .. } => 0.0,
            PieceShape::Arc { radius_m, left, .. } => {
                if left {
                    1.0 / radius_m
                } else {
                    -1.0 / radius_m
                }
            }
        }
    }

    /// The robot's pose relative to this piece.
    pub fn relative(&self, index: usize, pose: Pose2) -> LanePose {
        let (offset_m, along_m, lane_yaw) = match self.shape {
            PieceShape::Line { start } => {
                let (ux, uy) = self.entry.vec();
                let (px, py) = (pose.x_m - start.0, pose.y_m - start.1);
                (-px * uy + py * ux, px * ux + py * uy, self.entry.yaw_rad())
            }
            PieceShape::Arc {
                corner,
                radius_m,
                left,
                start_rad,
            } => {
                let (px, py) = (pose.x_m - corner.0, pose.y_m - corner.1);
                let rho = (px * px + py * py).sqrt();
                let ang = py.atan2(px);
                let sign = if left { 1.0 } else { -1.0 };
                let swept = wrap_angle(sign * (ang - start_rad));
                // Left turns circle counter-clockwise: the left of the lane is towards the corner.
                (
                    sign * (radius_m - rho),
                    swept * radius_m,
                    ang + sign * FRAC_PI_2,
                )
            }
        };
        LanePose {
            piece: index,
            offset_m,
            heading_rad: wrap_angle(pose.yaw_rad - lane_yaw),
            curvature_per_m: self.curvature_per_m(),
            along_m,
        }
    }
}

/// Every lane piece of a map, and how they follow each other.
#[derive(Clone, Debug)]
pub struct LaneGraph {
    pub pieces: Vec<LanePiece>,
    /// For each piece, the piece that follows it (straight on at intersections, else right,
    /// else left).
    next: Vec<usize>,
    /// For each tile (row-major), the range of its pieces in `pieces`.
    by_tile: Vec<(usize, usize)>,
    cols: usize,
}

impl LaneGraph {
    pub fn new(map: &Map) -> LaneGraph {
        let s = map.tile_size_m;
        let h = s / 2.0;
        let mut pieces = Vec::new();
        let mut by_tile = Vec::with_capacity(map.tiles.len());
        for row in 0..map.rows {
            for col in 0..map.cols {
                let first = pieces.len();
                let open = map.tile(col, row).open_sides();
                let (ox, oy) = map.tile_origin(col, row);
                let centre = (ox + h, oy + h);
                for entry in Dir::ALL {
                    // Entering heading `entry` means coming in through the opposite side.
                    if !open[entry.opposite() as usize] {
                        continue;
                    }
                    for exit in [entry, entry.right(), entry.left()] {
                        if !open[exit as usize] {
                            continue;
                        }
                        let (ux, uy) = entry.vec();
                        let (rx, ry) = entry.right().vec();
                        let entry_point = (
                            centre.0 - ux * h + rx * LANE_CENTRE_OFFSET_M,
                            centre.1 - uy * h + ry * LANE_CENTRE_OFFSET_M,
                        );
                        let (shape, length_m) = if exit == entry {
                            (PieceShape::Line { start: entry_point }, s)
                        } else {
                            let left = exit == entry.left();
                            let (sx, sy) = exit.vec();
                            // The corner shared by the entry side and the exit side.
                            let corner = (centre.0 - ux * h + sx * h, centre.1 - uy * h + sy * h);
                            let radius_m = if left {
                                h + LANE_CENTRE_OFFSET_M
                            } else {
                                h - LANE_CENTRE_OFFSET_M
                            };
                            let start_rad =
                                (entry_point.1 - corner.1).atan2(entry_point.0 - corner.0);
                            (
                                PieceShape::Arc {
                                    corner,
                                    radius_m,
                                    left,
                                    start_rad,
                                },
                                radius_m * FRAC_PI_2,
                            )
                        };
                        pieces.push(LanePiece {
                            col,
                            row,
                            entry,
                            exit,
                            shape,
                            length_m,
                        });
                    }
                }
                by_tile.push((first, pieces.len()));
            }
        }
        let next = pieces
            .iter()
            .map(|p| {
                // The map is checked: the neighbour exists and has road on the facing side.
                let (nc, nr) = map
                    .neighbour(p.col, p.row, p.exit)
                    .expect("checked map: every open side has a neighbour");
                let (a, b) = by_tile[nr * map.cols + nc];
                (a..b)
                    .filter(|&i| pieces[i].entry == p.exit)
                    .min_by_key(|&i| {
                        let e = pieces[i].exit;
                        if e == p.exit {
                            0
                        } else if e == p.exit.right() {
                            1
                        } else {
                            2
                        }
                    })
                    .expect("checked map: a road side always has a way on")
            })
            .collect();
        LaneGraph {
            pieces,
            next,
            by_tile,
            cols: map.cols,
        }
    }

    pub fn next(&self, piece: usize) -> usize {
        self.next[piece]
    }

    /// The pieces of tile (col, row).
    pub fn tile_pieces(&self, col: usize, row: usize) -> std::ops::Range<usize> {
        let (a, b) = self.by_tile[row * self.cols + col];
        a..b
    }

    /// The first piece through tile (col, row) heading `entry`, if there is one.
    pub fn piece_entering(&self, col: usize, row: usize, entry: Dir) -> Option<usize> {
        self.tile_pieces(col, row)
            .find(|&i| self.pieces[i].entry == entry && self.pieces[i].exit == entry)
            .or_else(|| {
                self.tile_pieces(col, row)
                    .find(|&i| self.pieces[i].entry == entry)
            })
    }

    /// The robot's lane pose: among the pieces of the tile it stands on, the one it is driving
    /// along (heading within ±90° preferred, then the smallest offset). `None` off the road.
    pub fn lane_pose(&self, map: &Map, pose: Pose2) -> Option<LanePose> {
        self.lane_pose_along(map, pose, None)
    }

    /// [`LaneGraph::lane_pose`] for a robot that was on piece `previous` a moment ago: that piece
    /// and the one following it are preferred, so that where pieces overlap (the ways through an
    /// intersection all start at the same entry) the robot stays on its route.
    pub fn lane_pose_along(
        &self,
        map: &Map,
        pose: Pose2,
        previous: Option<usize>,
    ) -> Option<LanePose> {
        let (col, row) = map.tile_at(pose.x_m, pose.y_m)?;
        let on_route = |i: usize| previous.is_some_and(|p| i == p || i == self.next[p]);
        self.tile_pieces(col, row)
            .map(|i| self.pieces[i].relative(i, pose))
            .min_by(|a, b| {
                let score = |p: &LanePose| {
                    let wrong_way = if p.heading_rad.abs() > FRAC_PI_2 {
                        10.0
                    } else {
                        0.0
                    };
                    let route = if on_route(p.piece) { -0.05 } else { 0.0 };
                    wrong_way + route + p.offset_m.abs() + 0.01 * p.heading_rad.abs()
                };
                score(a).total_cmp(&score(b))
            })
    }

    /// Walk `ds` metres on from `along_m` on `piece` (following `next`): the piece and the
    /// distance along it where that ends.
    pub fn advance(&self, mut piece: usize, mut along_m: f64, ds: f64) -> (usize, f64) {
        along_m += ds;
        while along_m > self.pieces[piece].length_m {
            along_m -= self.pieces[piece].length_m;
            piece = self.next[piece];
        }
        (piece, along_m.max(0.0))
    }

    /// The pieces visited from `start` until the route comes back to it (a loop), or at most
    /// `max` pieces.
    pub fn route(&self, start: usize, max: usize) -> Vec<usize> {
        let mut out = vec![start];
        let mut p = self.next[start];
        while p != start && out.len() < max {
            out.push(p);
            p = self.next[p];
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::world::map::tests::SMALL;

    #[test]
    fn the_loop_route_visits_every_road_tile_once_per_direction() {
        let m = Map::parse(SMALL).unwrap();
        let g = LaneGraph::new(&m);
        assert_eq!(g.pieces.len(), 16, "8 road tiles, two ways each");
        let start = g.piece_entering(1, 2, Dir::E).unwrap();
        let route = g.route(start, 100);
        assert_eq!(route.len(), 8);
        // Counter-clockwise: E along the south row, N up the east column.
        assert_eq!(g.pieces[route[2]].entry, Dir::N);
        // Consecutive pieces join: the end of one is the start of the next.
        for w in 0..route.len() {
            let a = &g.pieces[route[w]];
            let b = &g.pieces[route[(w + 1) % route.len()]];
            let end = a.point_at(a.length_m);
            let st = b.point_at(0.0);
            assert!(
                (end.x_m - st.x_m).hypot(end.y_m - st.y_m) < 1e-9,
                "{a:?} -> {b:?}"
            );
            assert!(wrap_angle(end.yaw_rad - st.yaw_rad).abs() < 1e-9);
        }
    }

    /// A ring of eight tiles around a 4-way crossing, joined to it by four 3-way tiles.
    pub(crate) const CROSSING: &str = "\
tiles:
- [curve_left/W, 3way_left/W, curve_left/N]
- [3way_left/S,  4way,        3way_left/N]
- [curve_left/S, 3way_left/E, curve_left/E]
";

    #[test]
    fn intersections_go_straight_on_and_the_route_hint_keeps_the_robot_on_it() {
        let m = Map::parse(CROSSING).unwrap();
        let g = LaneGraph::new(&m);
        assert_eq!(g.tile_pieces(1, 1).len(), 12, "4 entries x 3 ways");
        assert_eq!(g.tile_pieces(1, 0).len(), 6, "3 entries x 2 ways");
        // Heading west along the top: straight through the 3-way, never into the crossing.
        let top = g.piece_entering(1, 0, Dir::W).unwrap();
        assert_eq!(g.pieces[top].exit, Dir::W);
        let route = g.route(top, 100);
        assert_eq!(route.len(), 8, "the ring");
        assert!(
            route
                .iter()
                .all(|&p| (g.pieces[p].col, g.pieces[p].row) != (1, 1))
        );
        // At the entry of the 3-way, the straight piece and the left turn into the crossing
        // coincide; the hint (coming from the ring) picks the straight one.
        let before = g.piece_entering(2, 0, Dir::N).unwrap();
        assert_eq!(g.next(before), top);
        let at_entry = g.pieces[top].point_at(0.01);
        let lp = g.lane_pose_along(&m, at_entry, Some(before)).unwrap();
        assert_eq!(lp.piece, top);
    }

    #[test]
    fn lane_pose_signs_follow_the_convention() {
        let m = Map::parse(SMALL).unwrap();
        let g = LaneGraph::new(&m);
        let p = g.piece_entering(1, 2, Dir::E).unwrap();
        let on = g.pieces[p].point_at(0.3);
        let left = Pose2 {
            y_m: on.y_m + 0.05,
            yaw_rad: on.yaw_rad + 0.2,
            ..on
        };
        let lp = g.lane_pose(&m, left).unwrap();
        assert_eq!(lp.piece, p);
        assert!((lp.offset_m - 0.05).abs() < 1e-9 && (lp.heading_rad - 0.2).abs() < 1e-9);
        // In the left curve at the south-east corner (curve_left/E): offset towards the corner
        // is left; curvature positive.
        let c = g.piece_entering(2, 2, Dir::E).unwrap();
        let mid = g.pieces[c].point_at(g.pieces[c].length_m / 2.0);
        let lp = g.lane_pose(&m, mid).unwrap();
        assert!(
            lp.offset_m.abs() < 1e-9 && lp.heading_rad.abs() < 1e-9,
            "{lp:?}"
        );
        assert!((lp.curvature_per_m - 1.0 / 0.4095).abs() < 1e-9);
        // Driving the other way round the same tile matches the other piece: a right turn.
        let back = Pose2 {
            yaw_rad: mid.yaw_rad + PI,
            ..mid
        };
        let lp = g.lane_pose(&m, back).unwrap();
        assert!(lp.curvature_per_m < 0.0 && lp.heading_rad.abs() < FRAC_PI_2);
        assert!(g.lane_pose(&m, Pose2 { x_m: -1.0, ..mid }).is_none());
    }
}
