"""One closed-loop episode in the gym: the end rules and the AIDO-like metrics.

Each step: the frame of time t_k = k/30 s goes to the controller, its (left, right) duties go to
`env.step` unchanged (wheel duties of the gym's DB18 model), and the pose after the step is
scored against the tracked lane (lanes.LaneTracker).

A run ends at the first of:
  * "time":         the time is up;
  * "invalid_pose": the gym's `done` (a wheel or the centre off the drivable tiles, or a
                    collision);
  * "out_of_lane":  out of its lane for more than 0.5 s in a row. Out of lane = the robot centre
                    not between the yellow line's centre (offset +0.117 m) and the white line's
                    centre (-0.152 m) of its own right lane, or heading more than 90 deg off the
                    lane (wrong way), or off the tracked route, or the gym raising NotInLane
                    (centre on a non-drivable tile);
  * "parked":       no new tile entered for 15 s (the Duckietown lane-following benchmark does
                    not credit a robot that stands still).
Metrics:
  * survival_s:  simulated time until the end;
  * tiles:       entries into a tile other than the current one and the one just left (so a
                 robot wobbling across a tile border is credited once);
  * distance_m:  integral of the forward speed projected on the tracked lane's direction,
                 sum of (pos_k - pos_k-1) . tangent (AIDO's `driven_lanedir`: v cos(theta) dt);
  * out_of_lane_s, mean_abs_offset_m (time average of |offset| while on the road).
"""

import csv
import math
import os
import time
from dataclasses import dataclass, field, asdict

import numpy as np

from . import convention
from .gymenv import FRAME_RATE, camera_geometry, gym_module, reset_at
from .lanes import LaneTracker

OUT_OF_LANE_LIMIT_S = 0.5
PARKED_LIMIT_S = 15.0
TRACE_COLUMNS = ["step", "t_s", "x", "z", "angle_rad", "tile_i", "tile_j", "offset_m",
                 "heading_rad", "in_lane", "out_cause", "gym_dist", "gym_angle_rad", "left",
                 "right"]


@dataclass
class EpisodeResult:
    map: str
    run: int
    seed: int
    controller: str
    start_kind: str
    start_direction: str
    start_tile: list
    start_offset_m: float
    start_heading_deg: float
    survival_s: float = 0.0
    tiles: int = 0
    distance_m: float = 0.0
    out_of_lane_s: float = 0.0
    mean_abs_offset_m: float = 0.0
    ended: str = "time"
    out_cause: str = ""
    wall_s: float = 0.0
    wall_s_per_60s: float = 0.0
    gym_ms_per_step: float = 0.0
    controller_ms_per_step: float = 0.0
    camera: dict = field(default_factory=dict)
    controller_info: dict = field(default_factory=dict)
    trace: str = ""

    def as_dict(self):
        return asdict(self)


def _cause(tp, not_in_lane):
    if not_in_lane or not tp.on_road:
        return "not_in_lane"
    if not tp.on_route:
        return "off_route"
    if abs(tp.heading_rad) > convention.WRONG_WAY_RAD:
        return "wrong_way"
    if tp.offset_m > convention.YELLOW_SIDE_M:
        return "over_yellow"
    if tp.offset_m < -convention.WHITE_SIDE_M:
        return "over_white"
    return ""


def run_episode(env, lanemap, start, controller, seconds, seed, map_name, trace_dir=None):
    sim = gym_module()
    dt = 1.0 / FRAME_RATE
    n_steps = int(round(seconds * FRAME_RATE))
    res = EpisodeResult(
        map=map_name, run=start.run, seed=seed, controller=controller.name,
        start_kind=start.kind, start_direction=start.direction, start_tile=list(start.lane.tile),
        start_offset_m=round(start.offset_m, 4),
        start_heading_deg=round(math.degrees(start.heading_rad), 2),
    )
    episode_dir = None
    writer = trace_file = None
    if trace_dir:
        episode_dir = os.path.join(trace_dir, f"{map_name}-{controller.name}-run{start.run}")
        os.makedirs(episode_dir, exist_ok=True)
        res.trace = os.path.join(episode_dir, "trace.csv")
        trace_file = open(res.trace, "w", newline="")
        writer = csv.writer(trace_file)
        writer.writerow(TRACE_COLUMNS)

    wall0 = time.perf_counter()
    obs = reset_at(env, start.pos, start.angle, seed)
    res.camera = camera_geometry(env)
    tracker = LaneTracker(lanemap)
    tracker.reset(start.lane)
    controller.start(env, lanemap, start, episode_dir)

    def observe():
        pos, angle = np.array(env.cur_pos, dtype=float), float(env.cur_angle)
        tp = tracker.update(pos, angle)
        try:
            lp = env.get_lane_pos2(pos, angle)
            gym_lp, not_in_lane = (float(lp.dist), float(lp.angle_rad)), False
        except sim.NotInLane:
            gym_lp, not_in_lane = (math.nan, math.nan), True
        return pos, angle, tp, gym_lp, not_in_lane

    pos, angle, tp, gym_lp, not_in_lane = observe()
    prev_pos = pos
    cur_tile, prev_tile = tp.tile, None
    last_new_tile_k = 0
    out_streak = 0.0
    on_road_s = abs_off = 0.0
    gym_s = ctl_s = 0.0
    k = 0
    ended = None
    cause = ""
    try:
        while True:
            inl = tp.in_lane and not not_in_lane
            row = [k, f"{k * dt:.4f}", f"{pos[0]:.4f}", f"{pos[2]:.4f}", f"{angle:.5f}",
                   tp.tile[0], tp.tile[1], f"{tp.offset_m:.4f}", f"{tp.heading_rad:.5f}",
                   int(inl), _cause(tp, not_in_lane), f"{gym_lp[0]:.4f}", f"{gym_lp[1]:.5f}"]
            if ended is not None or k >= n_steps:
                if writer:
                    writer.writerow(row + ["", ""])
                break
            c0 = time.perf_counter()
            left, right = controller.act(env, obs, k)
            c1 = time.perf_counter()
            if writer:
                writer.writerow(row + [f"{left:.4f}", f"{right:.4f}"])
            obs, _reward, done, _info = env.step(np.array([left, right], dtype=float))
            c2 = time.perf_counter()
            ctl_s += c1 - c0
            gym_s += c2 - c1
            k += 1
            pos, angle, tp, gym_lp, not_in_lane = observe()
            # metrics of the step that ended at time k*dt
            if tp.tangent is not None:
                res.distance_m += float(np.dot(pos - prev_pos, tp.tangent))
            prev_pos = pos
            if tp.tile != cur_tile:
                if tp.tile != prev_tile and tp.on_road:
                    res.tiles += 1
                    last_new_tile_k = k
                prev_tile, cur_tile = cur_tile, tp.tile
            if tp.on_road and not math.isnan(tp.offset_m):
                on_road_s += dt
                abs_off += abs(tp.offset_m) * dt
            if tp.in_lane and not not_in_lane:
                out_streak = 0.0
            else:
                res.out_of_lane_s += dt
                out_streak += dt
            res.survival_s = k * dt
            if done:
                ended = "invalid_pose"
            elif out_streak > OUT_OF_LANE_LIMIT_S + 1e-9:
                ended = "out_of_lane"
                cause = _cause(tp, not_in_lane)
            elif (k - last_new_tile_k) * dt >= PARKED_LIMIT_S - 1e-9:
                ended = "parked"
    finally:
        info = controller.finish()
        if trace_file:
            trace_file.close()
    res.ended = ended or "time"
    res.out_cause = cause
    res.mean_abs_offset_m = abs_off / on_road_s if on_road_s > 0 else 0.0
    res.wall_s = time.perf_counter() - wall0
    res.wall_s_per_60s = res.wall_s * 60.0 / res.survival_s if res.survival_s > 0 else 0.0
    res.gym_ms_per_step = 1000 * gym_s / max(k, 1)
    res.controller_ms_per_step = 1000 * ctl_s / max(k, 1)
    res.controller_info = info
    res.survival_s = round(res.survival_s, 4)
    res.distance_m = round(res.distance_m, 4)
    res.out_of_lane_s = round(res.out_of_lane_s, 4)
    return res
