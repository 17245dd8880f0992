#!/usr/bin/env python3
"""Evaluate lane following in gym-duckietown: ducklane over the pipe, or a privileged
pure-pursuit baseline, N runs per map from seeded start poses, scored like AIDO / the paper's
Figure 2. See tools/gym/README.md.

usage: tools/gym/eval.py [--maps loop_empty,udem1] [--runs 5] [--seconds 60] [--seed 1]
                         [--domain-rand] [--binary PATH] [--config FILE] [--json OUT]
                         [--trace DIR [--record-every N]] [--controller ducklane|purepursuit]
                         [--jobs 1] [--true-camera]
       tools/gym/eval.py --list-maps [--json OUT]

Exit code: 0 when every run lasted its full time, 1 when one ended early, 2 for a bad argument
or a missing binary, 3 when ducklane failed (stopped answering, bad exit code).
"""

import argparse
import json
import os
import platform
import sys
import time
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)

from ducklane_gym import report  # noqa: E402
from ducklane_gym.camera_model import config_camera, effective_pitch_deg  # noqa: E402


def run_seed(seed, map_name, run):
    """The seed of one run's reset (domain randomisation), stable across Python versions."""
    return (int(seed) * 1_000_003 + zlib.crc32(map_name.encode()) + 7919 * run) % (2 ** 31)


def make_controller(args):
    from ducklane_gym.controllers import DucklaneController, PurePursuitController
    if args.controller == "ducklane":
        return DucklaneController(args.binary, args.config, args.record_every, args.true_camera)
    return PurePursuitController(speed_mps=args.pp_speed, lookahead_m=args.pp_lookahead)


_cache = {}


def _env_for(map_name, args):
    from ducklane_gym.gymenv import make_env
    from ducklane_gym.lanes import LaneMap
    if map_name not in _cache:
        env = make_env(map_name, seed=args.seed, domain_rand=args.domain_rand)
        lm = LaneMap(env)
        starts = lm.start_poses(args.runs, run_seed(args.seed, map_name, -1))
        _cache[map_name] = (env, lm, starts)
    return _cache[map_name]


def run_one(map_name, run, args):
    from ducklane_gym.episode import run_episode
    env, lm, starts = _env_for(map_name, args)
    start = starts[run]
    res = run_episode(env, lm, start, make_controller(args), args.seconds,
                      run_seed(args.seed, map_name, run), map_name, trace_dir=args.trace)
    out = res.as_dict()
    if args.nominal_camera and out.get("camera"):
        out["model_pitch_correction_deg"] = model_pitch_correction_deg(out["camera"],
                                                                       args.nominal_camera)
    return out


def model_pitch_correction_deg(camera, nominal):
    """Where ducklane's pitch correction should settle for an episode's `camera` seen through
    the `nominal` one its config describes (camera_model.effective_pitch_deg) [deg]; None
    beyond the model's ±10° search."""
    try:
        return round(effective_pitch_deg(camera, nominal) - nominal["pitch_deg"], 3)
    except ValueError:
        return None


def _worker(task):
    map_name, run, args = task
    return run_one(map_name, run, args)


def progress_line(r, total_done, total):
    start = f"{r['start_kind']}/{r['start_direction']} tile {r['start_tile'][0]},{r['start_tile'][1]}"
    ended = r["ended"] + (f" ({r['out_cause']})" if r.get("out_cause") else "")
    return (f"[{total_done}/{total}] {r['map']} run {r['run']} {r['controller']} {start}: "
            f"{r['survival_s']:.1f} s, {r['tiles']} tiles, {r['distance_m']:.2f} m, "
            f"out {r['out_of_lane_s']:.2f} s, |off| {r['mean_abs_offset_m'] * 100:.1f} cm, "
            f"ended {ended}; wall {r['wall_s']:.1f} s = {r['wall_s_per_60s']:.1f} s per 60 s "
            f"(gym {r['gym_ms_per_step']:.1f} ms/step, controller {r['controller_ms_per_step']:.1f} ms/step)"
            + report.learned_note(r))


def list_maps(args):
    from ducklane_gym.gymenv import make_env, gym_module
    from ducklane_gym.lanes import LaneMap
    gym_module()
    import duckietown_world
    maps_dir = os.path.join(os.path.dirname(duckietown_world.__file__), "data", "gd1", "maps")
    names = sorted(f[:-5] for f in os.listdir(maps_dir) if f.endswith(".yaml"))
    rows = {}
    print(f"maps in {maps_dir}")
    print(f"{'map':<40} {'tiles':>5} {'3way':>4} {'4way':>4} {'objs':>4} {'dead':>4}  closed  usable")
    for name in names:
        try:
            env = make_env(name, width=64, height=48)
            a = LaneMap(env).analyse()
        except Exception as e:  # a map the gym cannot load
            a = {"error": f"{type(e).__name__}: {e}"[:200]}
            print(f"{name:<40} cannot load: {a['error'][:60]}")
            rows[name] = a
            continue
        # usable for lane following: a closed lane network and no objects in the lanes
        a["usable_for_lane_following"] = a["closed"] and a["objects_in_lanes"] == 0
        rows[name] = a
        print(f"{name:<40} {a['drivable_tiles']:>5} {a['three_way']:>4} {a['four_way']:>4} "
              f"{a['objects_in_lanes']:>4} {a['dead_end_lanes']:>4}  {str(a['closed']):<6}  "
              f"{'yes' if a['usable_for_lane_following'] else 'no'}"
              f"{' (loop, no intersections)' if a['loop_without_intersections'] else ''}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--maps", default="loop_empty", help="comma-separated gym map names")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--domain-rand", action="store_true")
    ap.add_argument("--binary", default=os.path.join(REPO, "target", "release", "ducklane"))
    ap.add_argument("--config", help="ducklane configuration passed through (e.g. config/gym.toml)")
    ap.add_argument("--json", help="write everything as JSON to this file")
    ap.add_argument("--trace", help="write a per-step CSV (and ducklane's log) per episode here")
    ap.add_argument("--record-every", type=int, metavar="N",
                    help="with --trace: record ducklane's cycles to ducklane.dlog per episode "
                         "(for `ducklane replay` and `export`), every Nth frame's pixels")
    ap.add_argument("--true-camera", action="store_true",
                    help="ablation: give ducklane each episode's randomised camera (height, "
                         "pitch, field of view) in its --config, to measure what the camera's "
                         "perturbation costs; not a result")
    ap.add_argument("--controller", choices=["ducklane", "purepursuit"], default="ducklane")
    ap.add_argument("--jobs", type=int, default=1, help="episodes in parallel (processes)")
    ap.add_argument("--pp-speed", type=float, default=0.3, help="purepursuit speed [m/s]")
    ap.add_argument("--pp-lookahead", type=float, default=0.25, help="purepursuit look-ahead [m]")
    ap.add_argument("--list-maps", action="store_true", help="analyse the gym's shipped maps")
    args = ap.parse_args()

    if args.list_maps:
        return list_maps(args)
    maps = [m.strip() for m in args.maps.split(",") if m.strip()]
    if not maps or args.runs < 1 or args.seconds <= 0 or args.jobs < 1:
        ap.error("need at least one map, --runs >= 1, --seconds > 0, --jobs >= 1")
    if args.config:
        args.config = os.path.abspath(args.config)
        if not os.path.isfile(args.config):
            ap.error(f"--config {args.config}: no such file")
    if args.controller == "ducklane":
        args.binary = os.path.abspath(args.binary)
        if not (os.path.isfile(args.binary) and os.access(args.binary, os.X_OK)):
            print(f"eval.py: ducklane binary not found: {args.binary} (build it with "
                  f"`cargo build --release` or pass --binary)", file=sys.stderr)
            return 2
    if args.record_every is not None and (not args.trace or args.record_every < 1
                                          or args.controller != "ducklane"):
        print("eval.py: --record-every N (N >= 1) needs --trace DIR and the ducklane controller",
              file=sys.stderr)
        return 2
    if args.true_camera and not (args.config and args.controller == "ducklane"):
        print("eval.py: --true-camera needs --config FILE and the ducklane controller",
              file=sys.stderr)
        return 2
    # The camera the config describes, for what the camera model says ducklane's pitch
    # correction should learn (not with --true-camera, whose config is each episode's camera).
    args.nominal_camera = None
    if args.config and args.controller == "ducklane" and not args.true_camera:
        with open(args.config) as f:
            try:
                args.nominal_camera = config_camera(f.read(), args.config)
            except ValueError as e:
                print(f"eval.py: {e}; the learned pitch is not compared with the camera model",
                      file=sys.stderr)
    if args.trace:
        args.trace = os.path.abspath(args.trace)
        os.makedirs(args.trace, exist_ok=True)

    tasks = [(m, r, args) for m in maps for r in range(args.runs)]
    print(f"{args.controller}: {len(maps)} map(s) × {args.runs} run(s) × {args.seconds:g} s, "
          f"seed {args.seed}, domain rand {'on' if args.domain_rand else 'off'}"
          + (", TRUE CAMERA (ablation)" if args.true_camera else "")
          + (f", binary {args.binary}, config {args.config or '(defaults)'}"
             if args.controller == "ducklane" else ""), flush=True)
    t0 = time.perf_counter()
    results = []
    failed = None
    from ducklane_gym.pipe import DucklaneError
    try:
        import multiprocessing as mp
        # Every episode in a process of its own: the gym's reset does not restore all of its
        # state, and an episode run after another in the same process could end differently
        # (small_loop_cw run 1: 11.3 s after run 0, 45.8 s alone).
        with mp.get_context("spawn").Pool(args.jobs, maxtasksperchild=1) as pool:
            for r in pool.imap_unordered(_worker, tasks):
                results.append(r)
                print(progress_line(r, len(results), len(tasks)), flush=True)
                if r["controller_info"].get("exit_code") not in (None, 0):
                    print(f"  ducklane exited with {r['controller_info']['exit_code']}:\n"
                          f"{r['controller_info'].get('log_tail', '')}", flush=True)
    except DucklaneError as e:
        failed = str(e)
        print(f"eval.py: {e}", file=sys.stderr)
    wall = time.perf_counter() - t0

    results.sort(key=lambda r: (maps.index(r["map"]), r["run"]))
    per_map = {m: [r for r in results if r["map"] == m] for m in maps}
    print()
    for m in maps:
        if per_map[m]:
            print(report.map_table(m, args.controller, per_map[m], args.seconds,
                                   args.domain_rand, args.seed))
            print()
    print(report.totals_table({m: v for m, v in per_map.items() if v}, args.controller))
    walls = [r["wall_s_per_60s"] for r in results if r["survival_s"] >= 5]
    if walls:
        print(f"wall time per 60 s episode: mean {sum(walls) / len(walls):.1f} s, "
              f"min {min(walls):.1f} s, max {max(walls):.1f} s; total wall {wall:.0f} s")

    if args.json:
        import numpy
        doc = {
            "controller": args.controller,
            "binary": args.binary if args.controller == "ducklane" else None,
            "config": args.config,
            "maps": maps, "runs_per_map": args.runs, "seconds": args.seconds,
            "seed": args.seed, "domain_rand": args.domain_rand,
            "true_camera": args.true_camera,
            "rules": {"out_of_lane_limit_s": 0.5, "parked_limit_s": 15.0,
                      "in_lane_offset_m": [-0.152, 0.117], "wrong_way_deg": 90},
            "environment": {"python": platform.python_version(), "numpy": numpy.__version__,
                            "gym_duckietown": _version("duckietown-gym-daffy"),
                            "machine": platform.machine()},
            "per_map": {m: {"summary": report.summarise(v), "runs": v} for m, v in per_map.items() if v},
            "total": report.summarise(results) if results else None,
            "wall_s": round(wall, 2),
            "error": failed,
        }
        with open(args.json, "w") as f:
            json.dump(doc, f, indent=1)
    if failed:
        return 3
    if any(r["controller_info"].get("exit_code") not in (None, 0) for r in results):
        return 3
    return 0 if all(r["ended"] == "time" for r in results) else 1


def _version(dist):
    try:
        from importlib.metadata import version
        return version(dist)
    except Exception:
        return None


if __name__ == "__main__":
    sys.exit(main())
