#!/usr/bin/env python3
"""Gym frames with their true lane pose in ducklane's convention, to check perception against.

Writes OUT/NNNNNN.png (640x480 RGB, what the gym's camera sees) and OUT/truth.csv, one row per
frame:
  file, map, tile_i, tile_j, tile_kind (straight/curve/intersection), gym_tile (the gym's tile
  kind), lane_turn (straight/left/right: the lane the pose is measured against), offset_m,
  heading_rad (ducklane convention, src/lane.rs), gym_dist, gym_angle_rad (the gym's own
  get_lane_pos2, its signs), domain_rand, seed, cam_height_m, cam_pitch_deg, cam_fov_y_deg
  (this frame's camera: domain randomisation perturbs it), x, z, angle_rad (the gym pose),
  bend_ahead_m (on a turning lane, its length from the pose to the tile's end: how much of
  the bend is still ahead; empty on a straight lane).

Poses are drawn from --seed: map uniformly from --maps, then the tile class in turn (straight,
curve, intersection where the map has intersections), a tile of that class and one of its lanes
uniformly, the curve parameter t ~ U(0.1, 0.9), offset ~ U(-R, R) and heading ~ U(-H, H) from
that lane (a pose the gym calls invalid is redrawn). offset_m/heading_rad are relative to that
lane, with an exact closest point; the gym's get_lane_pos2 picks the curve by heading and
bisects for the closest point, so gym_dist/gym_angle_rad can differ on intersections (another
curve) and by a few mm / tenths of a degree on curves.

usage: tools/gym/truth_frames.py --out DIR [--maps loop_empty,udem1] [--count 200] [--seed 1]
                                 [--domain-rand off|on|both] [--offset-range 0.08]
                                 [--heading-range-deg 25]
"""

import argparse
import csv
import math
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import numpy as np  # noqa: E402

from ducklane_gym import convention  # noqa: E402
from ducklane_gym.gymenv import camera_geometry, gym_module, make_env, reset_at  # noqa: E402
from ducklane_gym.lanes import LaneMap, arc_length, lane_pose_on  # noqa: E402

COLUMNS = ["file", "map", "tile_i", "tile_j", "tile_kind", "gym_tile", "lane_turn", "offset_m",
           "heading_rad", "gym_dist", "gym_angle_rad", "domain_rand", "seed", "cam_height_m",
           "cam_pitch_deg", "cam_fov_y_deg", "x", "z", "angle_rad", "bend_ahead_m"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--maps", default="loop_empty,udem1")
    ap.add_argument("--count", type=int, default=200, help="frames in all")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--domain-rand", choices=["off", "on", "both"], default="both",
                    help="both: alternate frames without and with domain randomisation")
    ap.add_argument("--offset-range", type=float, default=0.08, help="R [m]")
    ap.add_argument("--heading-range-deg", type=float, default=25.0, help="H [deg]")
    args = ap.parse_args()
    import cv2

    sim = gym_module()
    maps = [m.strip() for m in args.maps.split(",") if m.strip()]
    os.makedirs(args.out, exist_ok=True)
    rng = np.random.default_rng([args.seed, 0x7207])
    envs = {}

    def get(map_name, dr):
        if (map_name, dr) not in envs:
            env = make_env(map_name, seed=args.seed, domain_rand=dr)
            envs[(map_name, dr)] = (env, LaneMap(env))
        return envs[(map_name, dr)]

    counts = {}
    with open(os.path.join(args.out, "truth.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for n in range(args.count):
            dr = {"off": False, "on": True, "both": n % 2 == 1}[args.domain_rand]
            map_name = maps[int(rng.integers(len(maps)))]
            env, lm = get(map_name, dr)
            classes = ["straight", "curve"] + (["intersection"] if any(
                lm.tile_class(t) == "intersection" for t in lm.by_tile) else [])
            cls = classes[n // (2 if args.domain_rand == "both" else 1) % len(classes)]
            tiles = sorted(t for t in lm.by_tile if lm.tile_class(t) == cls)
            for _ in range(200):
                tile = tiles[int(rng.integers(len(tiles)))]
                lane = lm.by_tile[tile][int(rng.integers(len(lm.by_tile[tile])))]
                t = float(rng.uniform(0.1, 0.9))
                off = float(rng.uniform(-args.offset_range, args.offset_range))
                head = math.radians(float(rng.uniform(-args.heading_range_deg, args.heading_range_deg)))
                pos, angle = lm.pose_on_lane(lane, t, off, head)
                if env._valid_pose(pos, angle):
                    break
            seed = int(rng.integers(2 ** 31))
            obs = reset_at(env, pos, angle, seed)
            dist, ang, *_ = lane_pose_on(lane.cps, env.cur_pos, env.cur_angle)
            offset_m, heading_rad = convention.gym_to_ducklane(dist, ang)
            try:
                lp = env.get_lane_pos2(env.cur_pos, env.cur_angle)
                gd, ga = f"{lp.dist:.5f}", f"{lp.angle_rad:.6f}"
            except sim.NotInLane:
                gd = ga = ""
            cam = camera_geometry(env)
            name = f"{n:06d}.png"
            cv2.imwrite(os.path.join(args.out, name), np.ascontiguousarray(obs[:, :, ::-1]))
            w.writerow([name, map_name, tile[0], tile[1], cls, lm.tile_kind[tile], lane.turn,
                        f"{offset_m:.5f}", f"{heading_rad:.6f}", gd, ga, int(dr), seed,
                        f"{cam['height_m']:.4f}", f"{cam['pitch_deg']:.3f}", f"{cam['fov_y_deg']:.3f}",
                        f"{env.cur_pos[0]:.4f}", f"{env.cur_pos[2]:.4f}", f"{env.cur_angle:.6f}",
                        "" if lane.turn == "straight" else f"{arc_length(lane.cps, t):.4f}"])
            counts[(cls, dr)] = counts.get((cls, dr), 0) + 1
            if (n + 1) % 50 == 0:
                print(f"{n + 1}/{args.count} frames", flush=True)
    print(f"wrote {args.count} frames and truth.csv to {args.out}")
    for (cls, dr), c in sorted(counts.items()):
        print(f"  {cls:<13} domain rand {'on ' if dr else 'off'}: {c}")


if __name__ == "__main__":
    main()
