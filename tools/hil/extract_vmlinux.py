#!/usr/bin/env python3
"""Extract the uncompressed ELF kernel from a bzImage (vmlinuz) into vmlinux.

Why: qemu boots the uncompressed ELF through its PVH entry point (CONFIG_PVH=y in Debian's
kernel) and skips the in-guest decompression, which costs ~3 s under TCG.

A bzImage carries its payload as one compressed stream somewhere after the setup code; like the
kernel's scripts/extract-vmlinux, look for each known magic and keep the first candidate that
decompresses into an ELF file. Only the formats Python's standard library reads (xz, gzip) are
handled: Debian's amd64 kernels are xz-compressed.

usage: extract_vmlinux.py VMLINUZ VMLINUX
"""

import gzip
import lzma
import sys
import zlib

MAGICS = [
    (b"\xfd7zXZ\x00", "xz"),
    (b"\x1f\x8b\x08", "gzip"),
]


def decompress(data: bytes, fmt: str) -> bytes:
    if fmt == "xz":
        # The stream is followed by unrelated bytes: a decompressor object stops at its end.
        return lzma.LZMADecompressor(format=lzma.FORMAT_XZ).decompress(data)
    d = zlib.decompressobj(16 + zlib.MAX_WBITS)
    return d.decompress(data)


def main() -> int:
    if len(sys.argv) != 3:
        print(__doc__.strip().splitlines()[-1], file=sys.stderr)
        return 2
    src, dst = sys.argv[1], sys.argv[2]
    with open(src, "rb") as f:
        image = f.read()
    for magic, fmt in MAGICS:
        start = image.find(magic)
        while start != -1:
            try:
                out = decompress(image[start:], fmt)
            except (lzma.LZMAError, zlib.error, gzip.BadGzipFile, EOFError):
                out = b""
            if out[:4] == b"\x7fELF":
                with open(dst, "wb") as f:
                    f.write(out)
                print(f"{dst}: {len(out)} bytes ({fmt} payload at offset {start})")
                return 0
            start = image.find(magic, start + 1)
    print(
        f"extract_vmlinux: no xz or gzip payload that decompresses to an ELF kernel in {src}; "
        "boot the compressed image instead (qemu -kernel vmlinuz) or add the format here",
        file=sys.stderr,
    )
    return 1


if __name__ == "__main__":
    sys.exit(main())
