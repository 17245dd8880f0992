#!/usr/bin/env python3
"""Compare two extrinsic calibrations of one camera as Duckietown's ground projection uses them:
the floor points of a grid of raw image pixels (undistorted with the intrinsics, then each
homography), over the pixels whose floor point by TRUTH lies at most MAX_M ahead. Prints the
worst and mean distance; exit 1 if the worst exceeds --tolerance-mm.

usage: compare_extrinsic.py INTRINSICS TRUTH ESTIMATE [--max-m 0.6] [--tolerance-mm 5]
"""
import argparse
import sys

import cv2
import numpy as np
import yaml

from extrinsic import intrinsics


def homography(path):
    with open(path) as f:
        return np.array(yaml.safe_load(f)["homography"], dtype=np.float64).reshape(3, 3)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("intrinsics")
    ap.add_argument("truth")
    ap.add_argument("estimate")
    ap.add_argument("--max-m", type=float, default=0.6)
    ap.add_argument("--tolerance-mm", type=float, default=5.0)
    a = ap.parse_args()
    (w, h), k, dist, r, p = intrinsics(a.intrinsics)
    pixels = np.array([(u, v) for v in range(0, h, 8) for u in range(0, w, 8)], dtype=np.float64)
    rect = cv2.undistortPoints(pixels.reshape(-1, 1, 2), k, dist, R=r, P=p)
    truth = cv2.perspectiveTransform(rect, homography(a.truth)).reshape(-1, 2)
    estimate = cv2.perspectiveTransform(rect, homography(a.estimate)).reshape(-1, 2)
    # Ahead of the robot and no further than max-m, and in front of the camera by both.
    keep = (truth[:, 0] > 0) & (truth[:, 0] <= a.max_m) & (estimate[:, 0] > 0)
    errors = np.linalg.norm(truth[keep] - estimate[keep], axis=1) * 1000
    print(f"{keep.sum()} pixels up to {a.max_m} m ahead: floor error worst {errors.max():.2f} mm, "
          f"mean {errors.mean():.2f} mm (tolerance {a.tolerance_mm} mm)")
    sys.exit(0 if keep.sum() > 100 and errors.max() <= a.tolerance_mm else 1)


if __name__ == "__main__":
    main()
