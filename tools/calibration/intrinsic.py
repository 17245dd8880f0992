#!/usr/bin/env python3
"""Duckietown's intrinsic calibration from frames of a checkerboard: K and the plumb_bob
distortion, written as camera_intrinsic/ROBOT.yaml (ROS camera_info, as Duckietown's tools write
it). Runs on a laptop (OpenCV), not on the robot.

  intrinsic.py --board 7x5 --square 0.031 --out camera_intrinsic/ROBOT.yaml frame*.png

Each frame shows the whole board (COLSxROWS inner corners, SQUARE metres) at a different angle
and place in the view. As ROS's camera_calibration does by default, k3 is held at 0 and
P = getOptimalNewCameraMatrix(K, D, alpha=0) with R = I. Prints the RMS reprojection error;
exit 1 if fewer than 3 frames show the board. Needs numpy, opencv-python.
"""
import argparse
import sys

import cv2
import numpy as np


def parse_size(text):
    try:
        cols, rows = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected COLSxROWS, e.g. 7x5")
    if cols < 2 or rows < 2:
        raise argparse.ArgumentTypeError(f"{text!r}: at least 2x2 inner corners")
    return cols, rows


def board_points(cols, rows, square):
    return np.array([[j * square, i * square, 0.0] for i in range(rows) for j in range(cols)], dtype=np.float32)


def calibrate(paths, size, square):
    objects, images, shape = [], [], None
    for path in paths:
        grey = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        if grey is None:
            raise SystemExit(f"cannot read {path}")
        if shape is not None and grey.shape != shape:
            raise SystemExit(f"{path}: {grey.shape[1]}x{grey.shape[0]}, the first frame is {shape[1]}x{shape[0]}")
        shape = grey.shape
        found, corners = cv2.findChessboardCorners(grey, size, cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not found:
            print(f"{path}: board not found, skipped", file=sys.stderr)
            continue
        corners = cv2.cornerSubPix(grey, corners, (5, 5), (-1, -1),
                                   (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4))
        objects.append(board_points(*size, square))
        images.append(corners)
    if len(images) < 3:
        raise SystemExit(f"the board was found in {len(images)} frame(s); at least 3 are needed")
    h, w = shape
    rms, k, d, _, _ = cv2.calibrateCamera(objects, images, (w, h), None, None, flags=cv2.CALIB_FIX_K3)
    p, _ = cv2.getOptimalNewCameraMatrix(k, d, (w, h), 0.0)
    return (w, h), rms, len(images), k, d.reshape(-1)[:5], p


def flow(values):
    return "[" + ", ".join(repr(float(v)) for v in values) + "]"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--board", type=parse_size, default=(7, 5))
    ap.add_argument("--square", type=float, default=0.031)
    ap.add_argument("--name", default="camera_node")
    ap.add_argument("--out", required=True)
    ap.add_argument("frames", nargs="+")
    a = ap.parse_args()
    (w, h), rms, used, k, d, p = calibrate(a.frames, a.board, a.square)
    p34 = np.hstack([p, np.zeros((3, 1))])
    with open(a.out, "w") as f:
        f.write(
            f"image_width: {w}\nimage_height: {h}\ncamera_name: {a.name}\n"
            f"camera_matrix:\n  rows: 3\n  cols: 3\n  data: {flow(k.reshape(-1))}\n"
            f"distortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: {flow(d)}\n"
            f"rectification_matrix:\n  rows: 3\n  cols: 3\n  data: {flow(np.eye(3).reshape(-1))}\n"
            f"projection_matrix:\n  rows: 3\n  cols: 4\n  data: {flow(p34.reshape(-1))}\n"
        )
    print(f"{a.out}: from {used} frames, RMS reprojection error {rms:.3f} px; "
          f"fx {k[0, 0]:.2f} fy {k[1, 1]:.2f} cx {k[0, 2]:.2f} cy {k[1, 2]:.2f} k1 {d[0]:.4f} k2 {d[1]:.4f}")


if __name__ == "__main__":
    main()
