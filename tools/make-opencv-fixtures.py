#!/usr/bin/env python3
"""Make the OpenCV parity fixtures of ducklane's vision kernels (tests/vision_opencv_parity.rs).

Writes small files into tests/fixtures/opencv/ (committed, so CI needs no Python):
  scene-N.pgm           8-bit input images: thick tape-like lines, a curve, blobs and noise
  scene-N.blur.pgm      cv2.GaussianBlur(img, (5, 5), 0)
  scene-N.canny-L-H.pgm cv2.Canny(blurred, L, H)            (aperture 3, L1)
  scene-N.hough-T-M-G.txt cv2.HoughLinesP(canny-80-200, 1, pi/180, T, minLineLength=M,
                        maxLineGap=G): one "x1 y1 x2 y2" per line, in OpenCV's order
  hsv.bin               4096 random RGB pixels followed by cv2.cvtColor(RGB2HSV) of them
  versions.txt          the OpenCV and numpy versions used

Usage: python3 tools/make-opencv-fixtures.py [OUT_DIR]
"""
import os
import sys

import cv2
import numpy as np

CANNY = [(80, 200), (50, 100), (20, 40)]
HOUGH = [(10, 8, 4), (2, 3, 1), (30, 20, 10)]


def write_pgm(path, img):
    h, w = img.shape
    with open(path, "wb") as f:
        f.write(b"P5\n%d %d\n255\n" % (w, h))
        f.write(np.ascontiguousarray(img, dtype=np.uint8).tobytes())


def scenes():
    rng = np.random.default_rng(7)
    out = []
    # 0: a road-like mask, 160x60 (the default ROI region size order), binary.
    a = np.zeros((60, 160), np.uint8)
    cv2.line(a, (20, 59), (70, 0), 255, 6)
    cv2.line(a, (150, 59), (100, 5), 255, 10)
    cv2.ellipse(a, (80, 70), (60, 40), 0, 200, 340, 255, 4)
    out.append(a)
    # 1: grey levels, anti-aliased lines, noise: exercises every gradient sector.
    b = (rng.normal(60, 12, (72, 96))).clip(0, 255).astype(np.uint8)
    cv2.line(b, (5, 70), (90, 3), 220, 3, cv2.LINE_AA)
    cv2.line(b, (0, 30), (95, 36), 180, 2, cv2.LINE_AA)
    cv2.circle(b, (48, 40), 18, 250, 3, cv2.LINE_AA)
    cv2.rectangle(b, (60, 50), (80, 65), 140, -1)
    out.append(b)
    # 2: odd size, dashes and blobs near the borders.
    c = np.zeros((41, 77), np.uint8)
    for i in range(0, 77, 12):
        cv2.line(c, (i, 40), (i + 6, 20), 255, 3)
    cv2.circle(c, (0, 0), 8, 200, -1)
    cv2.circle(c, (76, 40), 6, 255, -1)
    c[rng.random(c.shape) < 0.02] = 255
    out.append(c)
    return out


def main():
    out_dir = sys.argv[1] if len(sys.argv) > 1 else os.path.join(
        os.path.dirname(os.path.abspath(__file__)), "..", "tests", "fixtures", "opencv")
    os.makedirs(out_dir, exist_ok=True)
    for n, img in enumerate(scenes()):
        base = os.path.join(out_dir, "scene-%d" % n)
        write_pgm(base + ".pgm", img)
        blur = cv2.GaussianBlur(img, (5, 5), 0)
        write_pgm(base + ".blur.pgm", blur)
        for lo, hi in CANNY:
            write_pgm(base + ".canny-%d-%d.pgm" % (lo, hi), cv2.Canny(blur, lo, hi))
        edges = cv2.Canny(blur, 80, 200)
        for t, m, g in HOUGH:
            lines = cv2.HoughLinesP(edges, 1, np.pi / 180, t, minLineLength=m, maxLineGap=g)
            with open(base + ".hough-%d-%d-%d.txt" % (t, m, g), "w") as f:
                # (N, 1, 4) in OpenCV 4, (N, 4) in 5: flatten either.
                for l in (np.asarray(lines).reshape(-1, 4) if lines is not None else []):
                    f.write("%d %d %d %d\n" % tuple(l))
    rng = np.random.default_rng(11)
    rgb = rng.integers(0, 256, (64, 64, 3), dtype=np.uint8)
    # Include the extremes and greys.
    rgb[0, :16] = np.array([[v, v, v] for v in range(0, 256, 17)], np.uint8)[:16]
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    with open(os.path.join(out_dir, "hsv.bin"), "wb") as f:
        f.write(rgb.tobytes())
        f.write(hsv.tobytes())
    with open(os.path.join(out_dir, "versions.txt"), "w") as f:
        f.write("opencv %s\nnumpy %s\n" % (cv2.__version__, np.__version__))


if __name__ == "__main__":
    main()
