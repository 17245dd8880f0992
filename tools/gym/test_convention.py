#!/usr/bin/env python3
"""The lane-pose sign conversion, checked on frames the gym renders at known poses.

Run with `python -m pytest tools/gym/test_convention.py` or `python tools/gym/test_convention.py`
(the venv's python: it needs the gym).
"""

import math
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import numpy as np  # noqa: E402

from ducklane_gym import convention  # noqa: E402
from ducklane_gym.gymenv import make_env, reset_at  # noqa: E402
from ducklane_gym.lanes import LaneMap, arc_length, lane_pose_on  # noqa: E402

_env = None


def env_and_lanes():
    global _env
    if _env is None:
        env = make_env("loop_empty", seed=0)
        _env = (env, LaneMap(env))
    return _env


def straight_lane(lm):
    """A lane on a straight tile whose neighbours along the lane are straights too."""
    for lane in lm.lanes:
        if lane.tile_kind == "straight" and lm.start_kind(lane) == "straight":
            nxt = lm.lanes[lane.successors[0]]
            prv = lm.lanes[lane.predecessors[0]]
            if nxt.tile_kind == "straight" and prv.tile_kind == "straight":
                return lane
    raise AssertionError("loop_empty has no straight between straights")


def render_at(offset_m, heading_deg):
    env, lm = env_and_lanes()
    lane = straight_lane(lm)
    pos, angle = lm.pose_on_lane(lane, 0.5, offset_m, math.radians(heading_deg))
    obs = reset_at(env, pos, angle, seed=0)
    assert np.allclose(env.cur_pos, pos) and abs(env.cur_angle - angle) < 1e-9
    return env, lane, obs


def marking_masks(obs):
    """Yellow and white pixels of the lower half of an RGB frame (the floor near the robot)."""
    import cv2
    hsv = cv2.cvtColor(np.ascontiguousarray(obs), cv2.COLOR_RGB2HSV).astype(int)
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    yellow = (h >= 18) & (h <= 33) & (s >= 70) & (v >= 100)  # the tape: H 27; grass is H 38-46
    white = (s <= 60) & (v >= 150)
    half = obs.shape[0] // 2
    return yellow[half:], white[half:]


def test_conversion_is_a_sign_flip():
    assert convention.gym_to_ducklane(0.04, 0.1) == (-0.04, -0.1)
    assert convention.gym_to_ducklane(-0.02, -0.3) == (0.02, 0.3)
    for off, head in [(0.03, -0.2), (-0.1, 1.0), (0.0, 0.0)]:
        assert convention.gym_to_ducklane(*convention.ducklane_to_gym(off, head)) == (off, head)


def test_in_lane_bounds():
    assert convention.in_lane(0.0, 0.0)
    assert convention.in_lane(0.11, 0.5) and not convention.in_lane(0.12, 0.0)  # yellow side
    assert convention.in_lane(-0.15, -0.5) and not convention.in_lane(-0.155, 0.0)  # white side
    assert not convention.in_lane(0.0, math.radians(91))  # wrong way
    assert not convention.in_lane(0.0, -math.radians(91))


def test_right_of_centre_heading_right():
    """4 cm right of the lane centre, heading 10 deg right, on a straight tile."""
    env, lane, obs = render_at(offset_m=-0.04, heading_deg=-10.0)
    lp = env.get_lane_pos2(env.cur_pos, env.cur_angle)
    # The gym's own signs: right of the centre and heading right are positive.
    assert abs(lp.dist - 0.04) < 1e-3, lp
    assert abs(math.degrees(lp.angle_rad) - 10.0) < 0.1, lp
    offset, heading = convention.gym_to_ducklane(lp.dist, lp.angle_rad)
    assert abs(offset - (-0.04)) < 1e-3, offset
    assert abs(math.degrees(heading) - (-10.0)) < 0.1, heading
    # The tools' own lane pose agrees with the gym's on a straight.
    dist, ang, *_ = lane_pose_on(lane.cps, env.cur_pos, env.cur_angle)
    assert abs(dist - lp.dist) < 1e-4 and abs(ang - lp.angle_rad) < 1e-4
    # The pose is what we think it is: the yellow centre line on the left half of the picture,
    # the white edge line on the right half.
    yellow, white = marking_masks(obs)
    w = obs.shape[1]
    yl, yr = int(yellow[:, : w // 2].sum()), int(yellow[:, w // 2:].sum())
    wl, wr = int(white[:, : w // 2].sum()), int(white[:, w // 2:].sum())
    assert yl > 500 and yl > 10 * yr, (yl, yr)
    assert wr > 500 and wr > 3 * wl, (wl, wr)


def test_left_of_centre_heading_left():
    env, _lane, obs = render_at(offset_m=0.04, heading_deg=10.0)
    lp = env.get_lane_pos2(env.cur_pos, env.cur_angle)
    offset, heading = convention.gym_to_ducklane(lp.dist, lp.angle_rad)
    assert abs(offset - 0.04) < 1e-3 and abs(math.degrees(heading) - 10.0) < 0.1, (offset, heading)
    yellow, _white = marking_masks(obs)
    w = obs.shape[1]
    assert yellow[:, : w // 2].sum() > 10 * max(1, yellow[:, w // 2:].sum())


def test_a_turning_lane_is_longer_than_its_chord_and_shorter_than_its_control_polygon():
    # truth_frames.py's bend_ahead_m: all of a lane from its start, none of it at its end.
    _env, lanes = env_and_lanes()
    turning = [lane for lane in lanes.lanes if lane.turn != "straight"]
    assert turning
    for lane in turning:
        whole = arc_length(lane.cps)
        p = lane.cps[:, [0, 2]]
        chord = float(np.hypot(*(p[3] - p[0])))
        polygon = sum(float(np.hypot(*(p[k + 1] - p[k]))) for k in range(3))
        assert chord < whole < polygon, (chord, whole, polygon)
        assert arc_length(lane.cps, 1.0) == 0.0
        assert arc_length(lane.cps, 0.25) < arc_length(lane.cps, 0.1) < whole


if __name__ == "__main__":
    tests = [(k, v) for k, v in sorted(globals().items()) if k.startswith("test_") and callable(v)]
    for name, fn in tests:
        fn()
        print(f"ok   {name}")
    print(f"{len(tests)} passed")
