# zigzag: a loop whose north-east side is a staircase of alternating left and right curves
# (20 tiles), in the spirit of duckietown-world's zigzag_dists; counter-clockwise.
tile_size: 0.585
tiles:
- [grass, grass,        grass,      grass,         grass,      grass,         grass,      grass,        grass]
- [grass, curve_left/W, straight/W, curve_left/N,  grass,      grass,         grass,      grass,        grass]
- [grass, straight/S,   grass,      curve_right/W, straight/W, curve_left/N,  grass,      grass,        grass]
- [grass, straight/S,   grass,      grass,         grass,      curve_right/W, straight/W, curve_left/N, grass]
- [grass, straight/S,   grass,      grass,         grass,      grass,         grass,      straight/N,   grass]
- [grass, curve_left/S, straight/E, straight/E,    straight/E, straight/E,    straight/E, curve_left/E, grass]
- [grass, grass,        grass,      grass,         grass,      grass,         grass,      grass,        grass]
