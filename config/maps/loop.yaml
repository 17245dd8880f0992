# loop: a plain 7x5 loop of road (20 tiles), counter-clockwise, grass around it.
# Duckietown map YAML (duckietown-world): row 0 is north; the orientation letter of a road tile
# is the direction of travel on its right lane.
tile_size: 0.585
tiles:
- [grass, grass,        grass,      grass,      grass,      grass,      grass,      grass,        grass]
- [grass, curve_left/W, straight/W, straight/W, straight/W, straight/W, straight/W, curve_left/N, grass]
- [grass, straight/S,   grass,      grass,      grass,      grass,      grass,      straight/N,   grass]
- [grass, straight/S,   grass,      grass,      grass,      grass,      grass,      straight/N,   grass]
- [grass, straight/S,   grass,      grass,      grass,      grass,      grass,      straight/N,   grass]
- [grass, curve_left/S, straight/E, straight/E, straight/E, straight/E, straight/E, curve_left/E, grass]
- [grass, grass,        grass,      grass,      grass,      grass,      grass,      grass,        grass]
