# small_loop: the smallest loop, 3x3 tiles of road (8 tiles) around one asphalt tile, like
# duckietown-world's small_loop; counter-clockwise.
tile_size: 0.585
tiles:
- [grass, grass,        grass,      grass,        grass]
- [grass, curve_left/W, straight/W, curve_left/N, grass]
- [grass, straight/S,   asphalt,    straight/N,   grass]
- [grass, curve_left/S, straight/E, curve_left/E, grass]
- [grass, grass,        grass,      grass,        grass]
