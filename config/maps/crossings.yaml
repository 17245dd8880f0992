# crossings: a ring of 16 tiles through four 3-way junctions, whose branches meet at a 4-way in
# the middle; counter-clockwise. The route goes straight on at every junction, past red stop
# lines and through tiles without a yellow centre line; the branches open on the robot's left.
tile_size: 0.585
tiles:
- [grass, grass,        grass,      grass,       grass,      grass,        grass]
- [grass, curve_left/W, straight/W, 3way_left/W, straight/W, curve_left/N, grass]
- [grass, straight/S,   grass,      straight/S,  grass,      straight/N,   grass]
- [grass, 3way_left/S,  straight/E, 4way,        straight/E, 3way_left/N,  grass]
- [grass, straight/S,   grass,      straight/S,  grass,      straight/N,   grass]
- [grass, curve_left/S, straight/E, 3way_left/E, straight/E, curve_left/E, grass]
- [grass, grass,        grass,      grass,       grass,      grass,        grass]
