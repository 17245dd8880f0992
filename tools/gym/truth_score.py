#!/usr/bin/env python3
"""Score ducklane's single-frame lane estimates against the truth of `truth_frames.py`.

Runs `ducklane inspect` on every frame of DIR/truth.csv and prints, per tile kind (straight,
curve, intersection) and with or without domain randomisation, the issue's figures: the median
heading error, the share of frames within 5 degrees, and the median offset error. A frame with no
estimate (neither marking found) counts as a miss: an infinite error. With --against BIN2 the
same frames go through a second binary and both tables are printed side by side, with the
largest per-frame change of the estimates (an exact refactor changes nothing).

--camera says which camera ducklane is told of: `nominal` (the config's, the default),
`true` (each frame's own, an ablation: domain randomisation draws height, pitch and field of
view per episode) or `effective` (the config's with the pitch that makes the frame camera's
straight markings parallel, `camera_model.effective_pitch_deg`: where ducklane's online pitch
correction settles, which a single frame cannot show). Frames that carry bend_ahead_m also get
the curve tiles' median heading error by how much of the bend is still ahead.

usage: tools/gym/truth_score.py --frames DIR [--binary target/release/ducklane]
                                [--config config/gym.toml] [--against BIN2] [--csv OUT]
                                [--camera nominal|true|effective] [--jobs 2]
Standard library only: any python3 runs it.
"""

import argparse
import csv
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
WITHIN_DEG = 5.0

from ducklane_gym.camera_model import (  # noqa: E402
    config_camera, effective_pitch_deg, with_camera, with_true_camera)


def estimate(binary, config, png):
    """ducklane's estimate of one frame: (heading_rad, offset_m), or None if nothing was found."""
    with tempfile.TemporaryDirectory() as out:
        cmd = [binary, "--log", "error", "inspect", png, "--out", out]
        if config:
            cmd += ["--config", config]
        done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({done.returncode}): {done.stderr.strip()}")
    e = json.loads(done.stdout)
    if not (e["found"]["yellow"] or e["found"]["white"]):
        return None
    return e["heading_rad"], e["offset_m"]


def frame_camera(row, forward_m):
    """The camera a truth frame was rendered with (`truth_frames.py`'s columns), `forward_m`
    ahead of the axle (the gym does not randomise that)."""
    return {"height_m": float(row["cam_height_m"]), "pitch_deg": float(row["cam_pitch_deg"]),
            "fov_y_deg": float(row["cam_fov_y_deg"]), "forward_m": forward_m}


def frame_configs(config, rows, camera, folder):
    """Per row, the config to run it with: `config` itself for the nominal camera, else a file
    in `folder` that tells ducklane the frame's true or effective camera."""
    if camera == "nominal":
        return [config] * len(rows)
    with open(config) as f:
        text = f.read()
    nominal = config_camera(text, config)
    paths = []
    for row in rows:
        true = frame_camera(row, nominal["forward_m"])
        if camera == "true":
            out = with_true_camera(text, true, config)
        else:
            out = with_camera(text, {"pitch_deg": round(effective_pitch_deg(true, nominal), 4)},
                              config)
        path = os.path.join(folder, row["file"] + ".toml")
        with open(path, "w") as f:
            f.write(out)
        paths.append(path)
    return paths


def estimates(binary, configs, rows, frames, jobs):
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(lambda rc: estimate(binary, rc[1], os.path.join(frames, rc[0]["file"])),
                             zip(rows, configs)))


def errors(row, est):
    """(|heading error| [deg], |offset error| [m]) of one frame; infinite for a miss."""
    if est is None:
        return math.inf, math.inf
    dh = math.remainder(est[0] - float(row["heading_rad"]), 2 * math.pi)
    return abs(math.degrees(dh)), abs(est[1] - float(row["offset_m"]))


def table(rows, ests):
    """Per (tile kind, randomised) group: frames, median heading error, share within 5 deg,
    median offset error."""
    groups = {}
    for row, est in zip(rows, ests):
        key = (row["tile_kind"], row["domain_rand"] == "1")
        groups.setdefault(key, []).append(errors(row, est))
    out = {}
    for key, errs in groups.items():
        heading = [h for h, _ in errs]
        out[key] = (len(errs), statistics.median(heading),
                    sum(h <= WITHIN_DEG for h in heading) / len(heading),
                    statistics.median(o for _, o in errs))
    return out


# Bins of the bend still ahead on curve tiles [m] (truth.csv's bend_ahead_m).
BEND_AHEAD_BINS = [(0.0, 0.1), (0.1, 0.2), (0.2, 0.4), (0.4, math.inf)]


def bend_table(rows, ests):
    """Curve-tile frames (randomised or not) per (lane turn, bin of the bend still ahead):
    frames and median heading error. Empty for frames rendered without bend_ahead_m."""
    groups = {}
    for row, est in zip(rows, ests):
        ahead = row.get("bend_ahead_m")
        if row["tile_kind"] != "curve" or not ahead:
            continue
        b = next(i for i, (lo, hi) in enumerate(BEND_AHEAD_BINS) if float(ahead) < hi)
        groups.setdefault((row["lane_turn"], b), []).append(errors(row, est)[0])
    return {key: (len(h), statistics.median(h)) for key, h in groups.items()}


def kind_order(key):
    return (["straight", "curve", "intersection"].index(key[0]), key[1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", required=True, help="a truth_frames.py output folder")
    ap.add_argument("--binary", default=os.path.join(REPO, "target", "release", "ducklane"))
    ap.add_argument("--config", default=os.path.join(REPO, "config", "gym.toml"))
    ap.add_argument("--against", help="a second ducklane binary, scored on the same frames")
    ap.add_argument("--csv", help="write every frame's truth and estimates here")
    ap.add_argument("--camera", choices=["nominal", "true", "effective"], default="nominal",
                    help="the camera ducklane is told of (see above)")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()

    with open(os.path.join(args.frames, "truth.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        sys.exit(f"{args.frames}/truth.csv has no frames")
    binaries = [args.binary] + ([args.against] if args.against else [])
    for b in binaries:
        if not os.access(b, os.X_OK):
            sys.exit(f"no ducklane binary at {b} (cargo build --release, or --binary)")
    with tempfile.TemporaryDirectory(prefix="truth-score-") as folder:
        try:
            configs = frame_configs(args.config, rows, args.camera, folder)
        except (KeyError, OSError, ValueError) as e:
            sys.exit(f"truth_score.py: --camera {args.camera}: {e}")
        runs = [estimates(b, configs, rows, args.frames, args.jobs) for b in binaries]
    tables = [table(rows, ests) for ests in runs]

    def cell(t, key):
        n, h, within, o = t[key]
        return f"{h:6.2f}  {100 * within:5.1f}  {100 * o:6.2f}"

    head = "heading° within5% offset cm"
    print(f"{'tiles':<26} {'frames':>6}  " + "  |  ".join(head for _ in tables))
    for key in sorted(tables[0], key=kind_order):
        name = key[0] + (", randomised" if key[1] else "")
        print(f"{name:<26} {tables[0][key][0]:>6}  " + "  |  ".join(cell(t, key) for t in tables))
    bends = [bend_table(rows, ests) for ests in runs]
    if bends[0]:
        print("\ncurve tiles by the bend still ahead: frames, median heading error°")
        for key in sorted(bends[0]):
            lo, hi = BEND_AHEAD_BINS[key[1]]
            name = f"{key[0]} bend, {lo:.1f}-{hi:.1f} m" if hi < math.inf else f"{key[0]} bend, over {lo:.1f} m"
            print(f"{name:<26} {bends[0][key][0]:>6}  "
                  + "  |  ".join(f"{b[key][1]:6.2f}" for b in bends))
    if args.against:
        found = [(a is None) != (b is None) for a, b in zip(*runs)]
        both = [(a, b) for a, b in zip(*runs) if a is not None and b is not None]
        dh = max((abs(math.degrees(a[0] - b[0])) for a, b in both), default=0.0)
        do = max((abs(a[1] - b[1]) for a, b in both), default=0.0)
        print(f"{sum(found)} frames found by one binary only; largest change where both found: "
              f"{dh:.4f}° heading, {1000 * do:.3f} mm offset")
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["file", "tile_kind", "domain_rand", "offset_m", "heading_rad"]
                       + [f"{c}_{i}" for i in range(len(runs)) for c in ("est_offset_m", "est_heading_rad")])
            for n, row in enumerate(rows):
                cells = []
                for ests in runs:
                    e = ests[n]
                    cells += ["", ""] if e is None else [f"{e[1]:.5f}", f"{e[0]:.6f}"]
                w.writerow([row["file"], row["tile_kind"], row["domain_rand"], row["offset_m"],
                            row["heading_rad"]] + cells)


if __name__ == "__main__":
    main()
