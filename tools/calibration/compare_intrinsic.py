#!/usr/bin/env python3
"""Compare two intrinsic calibrations: where each undistorts a grid of raw pixels (normalised
camera coordinates, times the truth's focal length: pixels of the ideal camera), over the image
inside MARGIN px of its border. Prints the worst and mean; exit 1 if the worst exceeds
--tolerance-px or the mean --mean-tolerance-px.

usage: compare_intrinsic.py TRUTH ESTIMATE [--tolerance-px 2.5] [--mean-tolerance-px 1.5]
                            [--margin 40]
"""
import argparse
import sys

import cv2
import numpy as np

from extrinsic import intrinsics


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("truth")
    ap.add_argument("estimate")
    ap.add_argument("--tolerance-px", type=float, default=2.5)
    ap.add_argument("--mean-tolerance-px", type=float, default=1.5)
    ap.add_argument("--margin", type=int, default=40)
    a = ap.parse_args()
    (w, h), kt, dt, _, _ = intrinsics(a.truth)
    _, ke, de, _, _ = intrinsics(a.estimate)
    m = a.margin
    pixels = np.array([(u, v) for v in range(m, h - m, 10) for u in range(m, w - m, 10)], dtype=np.float64)
    def normalised(k, d):
        # Iterated to convergence, not OpenCV's default five steps: the question is the lens.
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
        eye = np.eye(3)
        return cv2.undistortPointsIter(pixels.reshape(-1, 1, 2), k, d, eye, eye, criteria).reshape(-1, 2)

    nt, ne = normalised(kt, dt), normalised(ke, de)
    errors = np.linalg.norm(nt - ne, axis=1) * kt[0, 0]
    print(f"{len(errors)} pixels: undistorted position error worst {errors.max():.3f} px, mean {errors.mean():.3f} px "
          f"(tolerances {a.tolerance_px}, {a.mean_tolerance_px} px); fx {ke[0, 0]:.2f} vs {kt[0, 0]:.2f}, cx {ke[0, 2]:.2f} vs {kt[0, 2]:.2f}")
    sys.exit(0 if errors.max() <= a.tolerance_px and errors.mean() <= a.mean_tolerance_px else 1)


if __name__ == "__main__":
    main()
