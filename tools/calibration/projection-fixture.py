#!/usr/bin/env python3
"""Floor points of a pixel grid as Duckietown's ground projection computes them, for ducklane's
projection tests: each pixel is undistorted with cv2.undistortPoints(K, D, R=R, P=P) (what
dt-core's Rectify.rectify_point does) and the rectified pixel is mapped by the extrinsic
homography (GroundProjectionGeometry.pixel2ground). Writes CSV: u,v,x_m,y_m.

usage: projection-fixture.py CALIBRATION_DIR ROBOT OUT.csv
  (reads CALIBRATION_DIR/camera_intrinsic/ROBOT.yaml and camera_extrinsic/ROBOT.yaml;
   needs numpy, opencv-python and PyYAML)
"""
import sys

import cv2
import numpy as np
import yaml


def main():
    directory, robot, out = sys.argv[1:4]
    with open(f"{directory}/camera_intrinsic/{robot}.yaml") as f:
        intr = yaml.safe_load(f)
    with open(f"{directory}/camera_extrinsic/{robot}.yaml") as f:
        h = np.array(yaml.safe_load(f)["homography"], dtype=np.float64).reshape(3, 3)
    k = np.array(intr["camera_matrix"]["data"], dtype=np.float64).reshape(3, 3)
    d = np.array(intr["distortion_coefficients"]["data"], dtype=np.float64)
    r = np.array(intr["rectification_matrix"]["data"], dtype=np.float64).reshape(3, 3)
    p = np.array(intr["projection_matrix"]["data"], dtype=np.float64).reshape(3, 4)
    w, hgt = intr["image_width"], intr["image_height"]
    pixels = [(u, v) for v in range(hgt // 2, hgt, 16) for u in range(0, w, 32)]
    src = np.array(pixels, dtype=np.float64).reshape(-1, 1, 2)
    rect = cv2.undistortPoints(src, k, d, R=r, P=p).reshape(-1, 2)
    with open(out, "w") as f:
        f.write("u,v,x_m,y_m\n")
        for (u, v), (ur, vr) in zip(pixels, rect):
            g = h @ np.array([ur, vr, 1.0])
            f.write(f"{u},{v},{g[0] / g[2]:.9f},{g[1] / g[2]:.9f}\n")


if __name__ == "__main__":
    main()
