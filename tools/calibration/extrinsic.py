#!/usr/bin/env python3
"""Duckietown's extrinsic calibration from one frame: the homography from rectified pixels to the
floor, written as camera_extrinsic/ROBOT.yaml. Runs on a laptop (OpenCV), not on the robot.

Place Duckietown's 8 x 6 board (31 mm squares, 7 x 5 inner corners) as Duckietown's procedure
does: the robot's wheels on the marks, so that the squares span 0.160-0.346 m ahead of the axle
and +-0.124 m to the sides. Then:

  extrinsic.py --intrinsics camera_intrinsic/ROBOT.yaml --image frame.png \
      --out camera_extrinsic/ROBOT.yaml

As dt-core does, the frame is rectified with K, D, R, P, the inner corners are found in it, and
the homography maps their rectified pixels onto their floor points. Prints the corners' floor
error through the homography. Exit 1 if the board is not found. Needs numpy, opencv-python and
PyYAML.
"""
import argparse
import sys

import cv2
import numpy as np
import yaml

SQUARE_M = 0.031
INNER = (7, 5)  # corners across (y), corners along (x)
NEAR_M = 0.16  # near edge of the squares, ahead of the axle
LEFT_M = 0.124  # left edge of the squares


def intrinsics(path):
    with open(path) as f:
        d = yaml.safe_load(f)
    k = np.array(d["camera_matrix"]["data"], dtype=np.float64).reshape(3, 3)
    dist = np.array(d["distortion_coefficients"]["data"], dtype=np.float64)
    r = np.array(d["rectification_matrix"]["data"], dtype=np.float64).reshape(3, 3)
    p = np.array(d["projection_matrix"]["data"], dtype=np.float64).reshape(3, 4)
    return (d["image_width"], d["image_height"]), k, dist, r, p


def board_floor_points():
    """Floor points of the inner corners, image order: rows from the farthest, left to right."""
    cols, rows = INNER
    return np.array(
        [[NEAR_M + (rows - i) * SQUARE_M, LEFT_M - (j + 1) * SQUARE_M] for i in range(rows) for j in range(cols)],
        dtype=np.float64,
    )


def ordered(corners):
    """OpenCV may report the corners from either end (7 x 5 is symmetric under a half turn):
    put them in image order, top (far) row first, each row left to right."""
    cols, rows = INNER
    grid = corners.reshape(rows, cols, 2)
    if grid[0, :, 1].mean() > grid[-1, :, 1].mean():
        grid = grid[::-1]
    if grid[:, 0, 0].mean() > grid[:, -1, 0].mean():
        grid = grid[:, ::-1]
    return grid.reshape(-1, 2)


def homography(image, size, k, dist, r, p):
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if (grey.shape[1], grey.shape[0]) != tuple(size):
        raise SystemExit(f"the frame is {grey.shape[1]}x{grey.shape[0]}, the intrinsics are {size[0]}x{size[1]}")
    map1, map2 = cv2.initUndistortRectifyMap(k, dist, r, p, tuple(size), cv2.CV_32FC1)
    rectified = cv2.remap(grey, map1, map2, cv2.INTER_LINEAR)
    found, corners = cv2.findChessboardCorners(rectified, INNER, cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        return None, None
    corners = cv2.cornerSubPix(
        rectified, corners, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    )
    pixels = ordered(corners.reshape(-1, 2).astype(np.float64))
    floor = board_floor_points()
    h, _ = cv2.findHomography(pixels, floor, 0)
    h = h / h[2, 2]
    projected = cv2.perspectiveTransform(pixels.reshape(-1, 1, 2), h).reshape(-1, 2)
    return h, np.linalg.norm(projected - floor, axis=1)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--intrinsics", required=True)
    ap.add_argument("--image", required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    size, k, dist, r, p = intrinsics(a.intrinsics)
    image = cv2.imread(a.image, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise SystemExit(f"cannot read {a.image}")
    h, errors = homography(image, size, k, dist, r, p)
    if h is None:
        print(f"{a.image}: the board's {INNER[0]}x{INNER[1]} inner corners were not found", file=sys.stderr)
        sys.exit(1)
    with open(a.out, "w") as f:
        f.write("homography: [" + ", ".join(repr(float(x)) for x in h.reshape(-1)) + "]\n")
    print(f"{a.out}: homography from {len(errors)} corners; floor error mean {1000 * errors.mean():.2f} mm, "
          f"max {1000 * errors.max():.2f} mm")


if __name__ == "__main__":
    main()
