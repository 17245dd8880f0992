//! Duckietown maps: the `tiles:` grid of duckietown-world's map YAML.
//!
//! ## The file
//! A tiny parser for the subset of YAML the map files use (no dependency): a top-level
//! `tiles:` key holding rows either as flow lists (`- [curve_left/W, straight/W, curve_left/N]`)
//! or as block lists (`- - floor` / `  - straight/E`), and an optional `tile_size:` (default
//! 0.585 m). Every other top-level key (`objects:`, `meta:`, ...) and its indented content is
//! skipped. Row 0 is the northernmost row, column 0 the westernmost.
//!
//! ## Tile names (duckietown-world's convention)
//! The orientation letter of a road tile is the direction of travel of the robot that enters it
//! on its right lane: `curve_left/N` is entered heading north (through its south side) and turns
//! left to leave heading west, so it is the same tile as `curve_right/E`. `3way_left/N` lacks the
//! side to the right of north (east); `3way_right/N` lacks the west side. `asphalt`, `grass` and
//! `floor` are not road.
//!
//! The lane graph over the tiles is [`super::lane_graph`].

use std::f64::consts::{FRAC_PI_2, PI};
use std::fmt;
use std::path::Path;

/// duckietown-world's tile size \[m\].
pub const TILE_SIZE_M: f64 = 0.585;
/// Distance from the road centre (yellow line centre) to the right lane centre \[m\]:
/// half the yellow tape (0.012) plus half the 0.21 m lane.
pub const LANE_CENTRE_OFFSET_M: f64 = 0.117;
/// Lane width between the inner edges of the yellow and white tapes \[m\].
pub const LANE_WIDTH_M: f64 = 0.21;
/// Width of the white edge tape \[m\].
pub const WHITE_WIDTH_M: f64 = 0.048;
/// Width of the yellow centre tape \[m\].
pub const YELLOW_WIDTH_M: f64 = 0.024;

/// A compass direction: of travel, or naming a tile side.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Dir {
    N = 0,
    E = 1,
    S = 2,
    W = 3,
}

impl Dir {
    pub const ALL: [Dir; 4] = [Dir::N, Dir::E, Dir::S, Dir::W];

    fn from_index(i: usize) -> Dir {
        Dir::ALL[i % 4]
    }
    pub fn left(self) -> Dir {
        Dir::from_index(self as usize + 3)
    }
    pub fn right(self) -> Dir {
        Dir::from_index(self as usize + 1)
    }
    pub fn opposite(self) -> Dir {
        Dir::from_index(self as usize + 2)
    }
    /// Unit vector (x east, y north).
    pub fn vec(self) -> (f64, f64) {
        match self {
            Dir::N => (0.0, 1.0),
            Dir::E => (1.0, 0.0),
            Dir::S => (0.0, -1.0),
            Dir::W => (-1.0, 0.0),
        }
    }
    /// Yaw, counter-clockwise from east \[rad\].
    pub fn yaw_rad(self) -> f64 {
        match self {
            Dir::E => 0.0,
            Dir::N => FRAC_PI_2,
            Dir::W => PI,
            Dir::S => -FRAC_PI_2,
        }
    }
    fn parse(s: &str) -> Option<Dir> {
        match s {
            "N" => Some(Dir::N),
            "E" => Some(Dir::E),
            "S" => Some(Dir::S),
            "W" => Some(Dir::W),
            _ => None,
        }
    }
}

/// What a tile is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TileKind {
    /// Dark tile without markings; not road.
    Asphalt,
    /// Grass, floor: outside the road.
    Outside,
    Straight(Dir),
    CurveLeft(Dir),
    CurveRight(Dir),
    ThreeWayLeft(Dir),
    ThreeWayRight(Dir),
    FourWay,
}

impl TileKind {
    fn parse(name: &str) -> Option<TileKind> {
        let (kind, orient) = match name.split_once('/') {
            Some((k, o)) => (k.trim(), Some(Dir::parse(o.trim())?)),
            None => (name.trim(), None),
        };
        Some(match (kind, orient) {
            ("asphalt", None) => TileKind::Asphalt,
            ("grass" | "floor", None) => TileKind::Outside,
            ("4way", _) => TileKind::FourWay,
            ("straight", Some(d)) => TileKind::Straight(d),
            ("curve_left", Some(d)) => TileKind::CurveLeft(d),
            ("curve_right", Some(d)) => TileKind::CurveRight(d),
            ("3way_left", Some(d)) => TileKind::ThreeWayLeft(d),
            ("3way_right", Some(d)) => TileKind::ThreeWayRight(d),
            _ => return None,
        })
    }

    /// Which sides (indexed by `Dir as usize`) the road leaves the tile through.
    pub fn open_sides(self) -> [bool; 4] {
        let mut open = [false; 4];
        let mut set = |d: Dir| open[d as usize] = true;
        match self {
            TileKind::Asphalt | TileKind::Outside => {}
            TileKind::Straight(d) => {
                set(d);
                set(d.opposite());
            }
            TileKind::CurveLeft(d) => {
                set(d.opposite());
                set(d.left());
            }
            TileKind::CurveRight(d) => {
                set(d.opposite());
                set(d.right());
            }
            TileKind::ThreeWayLeft(d) => Dir::ALL
                .into_iter()
                .filter(|&s| s != d.right())
                .for_each(set),
            TileKind::ThreeWayRight(d) => Dir::ALL
                .into_iter()
                .filter(|&s| s != d.left())
                .for_each(set),
            TileKind::FourWay => Dir::ALL.into_iter().for_each(set),
        }
        open
    }

    pub fn is_road(self) -> bool {
        self.open_sides().iter().any(|&o| o)
    }
}

/// Why a map file cannot be used. Positions are 0-based rows (north first) and columns
/// (west first) of the `tiles:` grid, as in duckietown-world.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    #[error("cannot read map {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("line {line}: {message}")]
    Syntax { line: usize, message: String },
    #[error("the map has no `tiles:` grid, or it is empty: add rows like `- [straight/E, ...]`")]
    Empty,
    #[error("row {row} has {len} tiles but row 0 has {expected}: every row needs the same length")]
    Ragged {
        row: usize,
        len: usize,
        expected: usize,
    },
    #[error(
        "row {row}, column {col}: unknown tile {name:?}; known: asphalt, grass, floor, 4way, and \
         straight, curve_left, curve_right, 3way_left, 3way_right with /N, /E, /S or /W"
    )]
    UnknownTile {
        row: usize,
        col: usize,
        name: String,
    },
    #[error(
        "row {row}, column {col}: the road leaves {tile:?} towards {side:?} but {what}; \
         fix the tile or its neighbour so the road connects"
    )]
    Disconnected {
        row: usize,
        col: usize,
        tile: TileKind,
        side: Dir,
        what: &'static str,
    },
    #[error("the map has no road tiles")]
    NoRoad,
    #[error("tile_size {0} m is not usable: use 0.1..=2 (duckietown-world: 0.585)")]
    TileSize(f64),
}

/// A parsed, checked map: every road side connects to a road neighbour.
#[derive(Clone, Debug, PartialEq)]
pub struct Map {
    pub cols: usize,
    pub rows: usize,
    pub tile_size_m: f64,
    /// Row-major, row 0 north.
    pub tiles: Vec<TileKind>,
}

/// Split a YAML flow or scalar value into items, dropping quotes.
fn scalar(s: &str) -> String {
    s.trim()
        .trim_matches(|c| c == '"' || c == '\'')
        .trim()
        .to_string()
}

impl Map {
    /// Read and parse a map file.
    pub fn load(path: &Path) -> Result<Map, MapError> {
        let text = std::fs::read_to_string(path).map_err(|source| MapError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Map::parse(&text)
    }

    /// Parse map YAML text (see the module doc for the subset understood).
    pub fn parse(text: &str) -> Result<Map, MapError> {
        let mut names: Vec<Vec<String>> = Vec::new();
        let mut tile_size_m = TILE_SIZE_M;
        let mut in_tiles = false;
        for (i, raw) in text.lines().enumerate() {
            let line_no = i + 1;
            let line = raw.split('#').next().unwrap_or("");
            if line.trim().is_empty() {
                continue;
            }
            let top_level = !line.starts_with(' ') && !line.starts_with('\t');
            let t = line.trim();
            if top_level && !t.starts_with('-') {
                in_tiles = false;
                let Some((key, value)) = t.split_once(':') else {
                    return Err(MapError::Syntax {
                        line: line_no,
                        message: format!("expected `key: value`, found {t:?}"),
                    });
                };
                match key.trim() {
                    "tiles" => {
                        in_tiles = true;
                        if !value.trim().is_empty() {
                            return Err(MapError::Syntax {
                                line: line_no,
                                message: "write the tile rows on the lines after `tiles:`".into(),
                            });
                        }
                    }
                    "tile_size" => {
                        tile_size_m = value.trim().parse().map_err(|_| MapError::Syntax {
                            line: line_no,
                            message: format!("tile_size {:?} is not a number", value.trim()),
                        })?;
                    }
                    _ => {}
                }
                continue;
            }
            if !in_tiles {
                continue;
            }
            let Some(item) = t.strip_prefix('-') else {
                return Err(MapError::Syntax {
                    line: line_no,
                    message: format!("expected a list item `- ...` in `tiles:`, found {t:?}"),
                });
            };
            let item = item.trim();
            if let Some(flow) = item.strip_prefix('[') {
                let Some(inner) = flow.strip_suffix(']') else {
                    return Err(MapError::Syntax {
                        line: line_no,
                        message: "a tile row `[...]` must close on the same line".into(),
                    });
                };
                names.push(
                    inner
                        .split(',')
                        .map(scalar)
                        .filter(|s| !s.is_empty())
                        .collect(),
                );
            } else if let Some(first) = item.strip_prefix('-') {
                // Block style: `- - a` starts a row; indented `- b` continues it.
                names.push(vec![scalar(first)]);
            } else if !top_level && let Some(row) = names.last_mut() {
                row.push(scalar(item));
            } else {
                return Err(MapError::Syntax {
                    line: line_no,
                    message: format!("expected a tile row, found {t:?}"),
                });
            }
        }
        if !(0.1..=2.0).contains(&tile_size_m) {
            return Err(MapError::TileSize(tile_size_m));
        }
        Map::from_names(&names, tile_size_m)
    }

    /// Build and check a map from tile names (rows north first).
    pub fn from_names<S: AsRef<str>>(names: &[Vec<S>], tile_size_m: f64) -> Result<Map, MapError> {
        let rows = names.len();
        let cols = names.first().map_or(0, |r| r.len());
        if rows == 0 || cols == 0 {
            return Err(MapError::Empty);
        }
        let mut tiles = Vec::with_capacity(rows * cols);
        for (row, r) in names.iter().enumerate() {
            if r.len() != cols {
                return Err(MapError::Ragged {
                    row,
                    len: r.len(),
                    expected: cols,
                });
            }
            for (col, name) in r.iter().enumerate() {
                let name = name.as_ref();
                tiles.push(TileKind::parse(name).ok_or_else(|| MapError::UnknownTile {
                    row,
                    col,
                    name: name.to_string(),
                })?);
            }
        }
        let map = Map {
            cols,
            rows,
            tile_size_m,
            tiles,
        };
        map.check_connections()?;
        Ok(map)
    }

    fn check_connections(&self) -> Result<(), MapError> {
        let mut any_road = false;
        for row in 0..self.rows {
            for col in 0..self.cols {
                let tile = self.tile(col, row);
                let open = tile.open_sides();
                for side in Dir::ALL.into_iter().filter(|&d| open[d as usize]) {
                    any_road = true;
                    let err = |what| MapError::Disconnected {
                        row,
                        col,
                        tile,
                        side,
                        what,
                    };
                    let Some((nc, nr)) = self.neighbour(col, row, side) else {
                        return Err(err("that is the edge of the map"));
                    };
                    if !self.tile(nc, nr).open_sides()[side.opposite() as usize] {
                        return Err(err("the neighbour there has no road on that side"));
                    }
                }
            }
        }
        if any_road {
            Ok(())
        } else {
            Err(MapError::NoRoad)
        }
    }

    pub fn tile(&self, col: usize, row: usize) -> TileKind {
        self.tiles[row * self.cols + col]
    }

    /// The neighbouring tile towards `d`, if inside the grid.
    pub fn neighbour(&self, col: usize, row: usize, d: Dir) -> Option<(usize, usize)> {
        let (c, r) = (col as isize, row as isize);
        let (c, r) = match d {
            Dir::N => (c, r - 1),
            Dir::S => (c, r + 1),
            Dir::E => (c + 1, r),
            Dir::W => (c - 1, r),
        };
        (c >= 0 && r >= 0 && (c as usize) < self.cols && (r as usize) < self.rows)
            .then_some((c as usize, r as usize))
    }

    /// World coordinates of the tile's south-west corner (x east, y north) \[m\].
    pub fn tile_origin(&self, col: usize, row: usize) -> (f64, f64) {
        (
            col as f64 * self.tile_size_m,
            (self.rows - 1 - row) as f64 * self.tile_size_m,
        )
    }

    /// The tile (col, row) containing world point (x, y), if on the grid.
    pub fn tile_at(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let c = (x / self.tile_size_m).floor();
        let r_up = (y / self.tile_size_m).floor();
        if c < 0.0 || r_up < 0.0 || c >= self.cols as f64 || r_up >= self.rows as f64 {
            return None;
        }
        Some((c as usize, self.rows - 1 - r_up as usize))
    }

    /// Width and height of the whole grid \[m\].
    pub fn extent_m(&self) -> (f64, f64) {
        (
            self.cols as f64 * self.tile_size_m,
            self.rows as f64 * self.tile_size_m,
        )
    }
}

impl fmt::Display for Map {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}x{} tiles of {} m",
            self.cols, self.rows, self.tile_size_m
        )
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A 3x3 loop (the lane graph's tests use it too).
    pub(crate) const SMALL: &str = "\
# a 3x3 loop
tile_size: 0.585
tiles:
- [curve_left/W, straight/W, curve_left/N]
- [straight/S, asphalt, straight/N]
- [curve_left/S, straight/E, curve_left/E]
objects: []
";

    #[test]
    fn parses_flow_and_block_rows_and_skips_other_keys() {
        let m = Map::parse(SMALL).unwrap();
        assert_eq!((m.cols, m.rows), (3, 3));
        assert_eq!(m.tile(1, 0), TileKind::Straight(Dir::W));
        let block = "tiles:\n- - curve_left/W\n  - curve_left/N\n- - curve_left/S\n  - curve_left/E\nmeta:\n  walls: true\n";
        let b = Map::parse(block).unwrap();
        assert_eq!((b.cols, b.rows), (2, 2));
        assert_eq!(b.tile(1, 1), TileKind::CurveLeft(Dir::E));
    }

    #[test]
    fn curve_names_follow_duckietown_world() {
        // curve_left/N and curve_right/E are the same tile (duckietown-world's tile tables).
        assert_eq!(
            TileKind::CurveLeft(Dir::N).open_sides(),
            TileKind::CurveRight(Dir::E).open_sides()
        );
        assert_eq!(
            TileKind::ThreeWayLeft(Dir::N).open_sides(),
            [true, false, true, true],
            "3way_left/N lacks the east side"
        );
    }

    #[test]
    fn errors_name_row_and_column() {
        let e = Map::parse("tiles:\n- [straight/E, bogus]\n").unwrap_err();
        assert!(
            matches!(e, MapError::UnknownTile { row: 0, col: 1, .. }),
            "{e}"
        );
        assert!(e.to_string().contains("row 0, column 1"), "{e}");
        let e = Map::parse("tiles:\n- [asphalt, asphalt]\n- [asphalt, straight/N]\n").unwrap_err();
        assert!(
            matches!(
                e,
                MapError::Disconnected {
                    row: 1,
                    col: 1,
                    side: Dir::N,
                    ..
                }
            ),
            "{e}"
        );
        let e = Map::parse("tiles:\n- [straight/E, straight/E]\n").unwrap_err();
        assert!(
            matches!(
                e,
                MapError::Disconnected {
                    row: 0,
                    col: 0,
                    side: Dir::W,
                    ..
                }
            ),
            "{e}"
        );
        assert!(matches!(
            Map::parse("tile_size: 0.585\n"),
            Err(MapError::Empty)
        ));
        assert!(matches!(Map::parse("tiles:\n"), Err(MapError::Empty)));
        assert!(matches!(
            Map::parse("tiles:\n- [asphalt, grass]\n- [floor]\n"),
            Err(MapError::Ragged {
                row: 1,
                len: 1,
                expected: 2
            })
        ));
        assert!(matches!(
            Map::parse("tiles:\n- [asphalt]\n"),
            Err(MapError::NoRoad)
        ));
        assert!(matches!(
            Map::parse("tiles: [a]\n"),
            Err(MapError::Syntax { line: 1, .. })
        ));
    }
}
