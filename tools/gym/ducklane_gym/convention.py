"""The lane pose: the gym's sign convention, ducklane's, and the in-lane rule.

gym-duckietown (`Simulator.get_lane_pos2`):
  * `dist`      [m]   positive = the robot is RIGHT of the right lane's centre curve;
  * `angle_rad` [rad] positive = the robot heads to the RIGHT of the lane direction.
ducklane (`src/lane.rs`, REP-103, y to the left, counter-clockwise positive):
  * `offset_m`    positive = the robot's axle centre is LEFT of its lane centre (towards yellow);
  * `heading_rad` positive = the robot points LEFT of the lane direction.

Both are measured at the same point (the gym's `cur_pos` is the centre of rotation, the axle
midpoint, which is ducklane's reference point too) and against the same lane direction, so the
conversion is a sign flip of each. It lives here only: eval.py, truth_frames.py and the test all
call `gym_to_ducklane`.
"""

import math

# gym-duckietown road geometry (every shipped map has tile_size 0.585 m):
#  * the right-lane centre curves (`Simulator._get_curve`) run 0.20 tile = 0.117 m right of the
#    tile's centre line;
#  * the tile texture (`tiles-processed/photos/straight/texture.jpg`, 512 px = 0.585 m) has the
#    yellow dashes on the centre line (columns 248-274: 31 mm wide, centre within 6 mm of the
#    tile centre) and the white edge lines at columns 0-37 and 467-511 (43-51 mm wide), whose
#    centres are 0.267-0.271 m from the tile centre.
# So, seen from the right lane's centre, the yellow line's centre is 0.117 m to the left and the
# white line's centre 0.269 - 0.117 = 0.152 m to the right: the lane between the two line
# centres is 0.269 m wide, a half-width of 0.134 m = 0.585/4 - 0.012 m, but the gym's lane
# centre is 1.7 cm left of that span's middle, so the bounds are taken one-sided, like
# ducklane's own simulator (src/sim/world/metrics.rs: yellow centre +0.117, white centre -0.129 m
# in its 21 cm lanes).
TILE_SIZE_M = 0.585
LANE_CENTRE_FROM_TILE_CENTRE_M = 0.20 * TILE_SIZE_M  # 0.117
WHITE_CENTRE_FROM_TILE_CENTRE_M = 0.269
# In ducklane's convention: in lane iff -WHITE_SIDE_M <= offset_m <= YELLOW_SIDE_M.
YELLOW_SIDE_M = LANE_CENTRE_FROM_TILE_CENTRE_M  # 0.117: the robot centre on the yellow line
WHITE_SIDE_M = WHITE_CENTRE_FROM_TILE_CENTRE_M - LANE_CENTRE_FROM_TILE_CENTRE_M  # 0.152
# Heading more than this away from the lane direction is driving the wrong way [rad].
WRONG_WAY_RAD = math.pi / 2


def gym_to_ducklane(dist_m, angle_rad):
    """(gym lp.dist, gym lp.angle_rad) -> (ducklane offset_m, ducklane heading_rad)."""
    return -float(dist_m), -float(angle_rad)


def ducklane_to_gym(offset_m, heading_rad):
    """The inverse of `gym_to_ducklane` (used to place the robot at a ducklane-convention pose)."""
    return -float(offset_m), -float(heading_rad)


def in_lane(offset_m, heading_rad):
    """ducklane-convention lane pose -> whether the robot counts as in its lane.

    In lane: the robot centre between the yellow line's centre and the white line's centre of
    its own (right) lane, and heading within +-90 deg of the lane direction (not wrong-way).
    """
    return (
        -WHITE_SIDE_M <= offset_m <= YELLOW_SIDE_M
        and abs(heading_rad) <= WRONG_WAY_RAD
    )
