#!/usr/bin/env python3
"""Reference client of ducklane's pipe protocol v1 (numpy only).

Sends every PNG of FRAMES_DIR (sorted by name; 8-bit RGB or RGBA, non-interlaced) to
`ducklane run --world pipe` as RGB3 frames, one every 1/RATE s of virtual time, reads the
command answering each, and prints `seq t_ns left right`.

usage: tools/pipe-client.py FRAMES_DIR [--rate 30] [--ducklane PATH] [--config FILE]
"""
import argparse
import pathlib
import struct
import subprocess
import sys
import zlib

import numpy as np

FRAME = struct.Struct("<4sIQHH4sI")
COMMAND = struct.Struct("<4sIQff")


def read_png(path):
    """Decode an 8-bit RGB/RGBA PNG into an HxWx3 uint8 array (no dependency beyond numpy)."""
    data = path.read_bytes()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        sys.exit(f"{path}: not a PNG file")
    pos, idat, width = 8, b"", None
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind, body = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + length]
        pos += 12 + length
        if kind == b"IHDR":
            width, height, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", body)
            if depth != 8 or colour not in (2, 6) or interlace:
                sys.exit(f"{path}: only 8-bit RGB/RGBA, non-interlaced PNGs are supported")
            channels = 3 if colour == 2 else 4
        elif kind == b"IDAT":
            idat += body
    if width is None:
        sys.exit(f"{path}: no IHDR chunk")
    raw = np.frombuffer(zlib.decompress(idat), dtype=np.uint8)
    stride = width * channels
    rows = raw.reshape(height, stride + 1)
    out = np.zeros((height, stride), dtype=np.int32)
    prev = np.zeros(stride, dtype=np.int32)
    for y in range(height):
        f, line = rows[y, 0], rows[y, 1:].astype(np.int32)
        if f == 0:
            cur = line
        elif f == 2:
            cur = (line + prev) & 0xFF
        else:
            cur = np.zeros(stride, dtype=np.int32)
            for x in range(stride):
                a = cur[x - channels] if x >= channels else 0
                b = prev[x]
                c = prev[x - channels] if x >= channels else 0
                if f == 1:
                    pred = a
                elif f == 3:
                    pred = (a + b) // 2
                else:  # Paeth
                    p = a + b - c
                    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                    pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                cur[x] = (line[x] + pred) & 0xFF
        out[y] = cur
        prev = cur
    img = out.astype(np.uint8).reshape(height, width, channels)
    return np.ascontiguousarray(img[:, :, :3])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("frames", type=pathlib.Path)
    ap.add_argument("--rate", type=float, default=30.0)
    ap.add_argument("--ducklane", default="ducklane")
    ap.add_argument("--config")
    args = ap.parse_args()
    files = sorted(args.frames.glob("*.png"))
    if not files:
        sys.exit(f"{args.frames}: no PNG frames")
    cmd = [args.ducklane, "run", "--world", "pipe"] + (["--config", args.config] if args.config else [])
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    for seq, path in enumerate(files):
        img = read_png(path)
        h, w, _ = img.shape
        t_ns = int(1_000_000_000 + seq * 1e9 / args.rate)
        payload = img.tobytes()
        proc.stdin.write(FRAME.pack(b"DLF1", seq, t_ns, w, h, b"RGB3", len(payload)) + payload)
        proc.stdin.flush()
        answer = proc.stdout.read(COMMAND.size)
        if len(answer) < COMMAND.size:
            sys.exit(f"ducklane stopped answering at frame {seq} ({path})")
        magic, aseq, at, left, right = COMMAND.unpack(answer)
        if magic != b"DLC1" or aseq != seq:
            sys.exit(f"unexpected answer to frame {seq}: {magic!r} seq {aseq}")
        print(f"{aseq} {at} {left:+.4f} {right:+.4f}")
    proc.stdin.close()
    code = proc.wait()
    sys.exit(code)


if __name__ == "__main__":
    main()
