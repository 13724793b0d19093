#!/usr/bin/env python3
"""Writes the hand-made seed files of the LAS reader's fuzz corpus into seeds/.

The shared files (../shared/data/las) cover LAS 1.0-1.2 and formats 0-3; these small files add
what they lack, so that the fuzzer starts from every branch of the reader: formats 4-10,
LAS 1.3 with waveform data, LAS 1.4 with the 64-bit count, VLRs and EVLRs, extra bytes per
record, and an empty file. Plain python3, no packages. Run it again only to change the seeds;
the output is committed and is the same on every run.
"""

import os
import struct

SIZES = [20, 28, 26, 34, 57, 63, 30, 36, 38, 59, 67]


def record(fmt, length, i):
    r = bytearray(b"\xee" * length)
    struct.pack_into("<iiiH", r, 0, 1000 + i, -2000 - i, 30 + i, 500 + i)
    if fmt < 6:
        r[14] = 2 | (3 << 3) | (1 << 6)
        r[15] = 9 | (1 << 5)
        struct.pack_into("<bBH", r, 16, -12, 7, 42)
        at = 20
        if fmt in (1, 3, 4, 5):
            struct.pack_into("<d", r, at, 123456.5 + i)
            at += 8
        if fmt in (2, 3, 5):
            struct.pack_into("<HHH", r, at, 1, 2, 65535)
    else:
        r[14] = 11 | (13 << 4)
        r[15] = 0x9 | (2 << 4) | (1 << 6)
        struct.pack_into("<BBhHd", r, 16, 200, 7, -5000, 42, 123456.5 + i)
        if fmt in (7, 8, 10):
            struct.pack_into("<HHH", r, 30, 1, 2, 65535)
        if fmt in (8, 10):
            struct.pack_into("<H", r, 36, 4321)
    return bytes(r)


def las(minor, fmt, count, extra=0, vlrs=(), evlrs=()):
    hsize = 375 if minor >= 4 else 235 if minor == 3 else 227
    length = SIZES[fmt] + extra
    vlr_bytes = b""
    for user, rid, data in vlrs:
        vlr_bytes += struct.pack("<H16sHH32s", 0, user, rid, len(data), b"seed") + data
    offset = hsize + len(vlr_bytes)
    points = b"".join(record(fmt, length, i) for i in range(count))
    evlr_start = offset + len(points)
    evlr_bytes = b""
    for user, rid, data in evlrs:
        evlr_bytes += struct.pack("<H16sHQ32s", 0, user, rid, len(data), b"seed") + data
    h = bytearray(hsize)
    h[0:4] = b"LASF"
    h[24], h[25] = 1, minor
    h[26:26 + 4] = b"seed"
    h[58:58 + 15] = b"make_seeds.py\0\0"
    struct.pack_into("<HHHIIBH", h, 90, 1, 2025, hsize, offset, len(vlrs), fmt, length)
    legacy = count if (fmt < 6 or minor < 4) else 0
    struct.pack_into("<I5I", h, 107, legacy, count, 0, 0, 0, 0)
    struct.pack_into("<3d3d6d", h, 131, 0.01, 0.01, 0.01, 0.0, -7.0, 0.5,
                     10.0, 0.0, 10.0, -30.0, 1.0, 0.0)
    if minor == 3 and evlrs:
        struct.pack_into("<Q", h, 227, evlr_start)
    if minor >= 4:
        struct.pack_into("<QIQ", h, 235, evlr_start if evlrs else 0, len(evlrs), count)
        struct.pack_into("<15Q", h, 255, count, *([0] * 14))
    return bytes(h) + vlr_bytes + points + evlr_bytes


def main():
    out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "seeds")
    os.makedirs(out, exist_ok=True)
    seeds = {}
    for fmt in range(11):
        minor = 0 if fmt <= 1 else 2 if fmt <= 3 else 3 if fmt <= 5 else 4
        seeds[f"v1{minor}_f{fmt}.las"] = las(minor, fmt, 3)
    seeds["v12_f3_extra_bytes.las"] = las(2, 3, 2, extra=5)
    seeds["v13_f4_waveform.las"] = las(3, 4, 1, evlrs=[(b"LASF_Spec", 65535, b"\x01" * 40)])
    seeds["v14_f6_vlr_evlr.las"] = las(4, 6, 2, vlrs=[(b"LASF_Projection", 2112, b"WKT\0")],
                                       evlrs=[(b"first", 7, b"\x02" * 20), (b"second", 8, b"")])
    seeds["v14_f10_extra_bytes.las"] = las(4, 10, 2, extra=3)
    seeds["v12_empty.las"] = las(2, 0, 0)
    for name, data in seeds.items():
        with open(os.path.join(out, name), "wb") as f:
            f.write(data)
    print(f"{len(seeds)} seeds in {out}")


if __name__ == "__main__":
    main()
