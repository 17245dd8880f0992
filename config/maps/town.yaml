# town: a larger loop (34 tiles) with long straights, a notch of right curves in the south and a
# step in the east; counter-clockwise.
tile_size: 0.585
tiles:
- [grass, grass,        grass,      grass,         grass,      grass,         grass,         grass,      grass,      grass,        grass]
- [grass, curve_left/W, straight/W, straight/W,    straight/W, straight/W,    curve_left/N,  grass,      grass,      grass,        grass]
- [grass, straight/S,   grass,      grass,         grass,      grass,         straight/N,    grass,      grass,      grass,        grass]
- [grass, straight/S,   grass,      grass,         grass,      grass,         curve_right/W, straight/W, straight/W, curve_left/N, grass]
- [grass, straight/S,   grass,      grass,         grass,      grass,         grass,         grass,      grass,      straight/N,   grass]
- [grass, straight/S,   grass,      grass,         grass,      grass,         grass,         grass,      grass,      straight/N,   grass]
- [grass, straight/S,   grass,      curve_right/N, straight/E, curve_right/E, grass,         grass,      grass,      straight/N,   grass]
- [grass, straight/S,   grass,      straight/N,    grass,      straight/S,    grass,         grass,      grass,      straight/N,   grass]
- [grass, curve_left/S, straight/E, curve_left/E,  grass,      curve_left/S,  straight/E,    straight/E, straight/E, curve_left/E, grass]
- [grass, grass,        grass,      grass,         grass,      grass,         grass,         grass,      grass,      grass,        grass]
