#!/usr/bin/env python3
"""Peer check of the scatterconv LAS reader and writer against laspy.

Interpreter: the python3 first on PATH (CMake's SCATTERCONV_PYTHON3), with laspy and numpy
installed from PyPI by pip (`python3 -m pip install laspy numpy`). Without them the script
prints why and exits 77, which ctest reports as skipped.

What it checks, every value exactly (doubles bit for bit):
  1. every shared LAS file (../shared/data/las) reads the same in laspy and in our reader:
     each header field laspy exposes and every field of every point;
  2. files our writer makes (each shared file copied to 1.2/format 3 and 1.4/format 6 with the
     same scale and offset, and synthetic files with automatic quantization) read back in
     laspy with the same points and header as our reader sees, and keep the source's points;
  3. files laspy writes in every point format 0..10, and the hand-made fuzz seeds (formats
     4..10, LAS 1.3 waveform data, 1.4 EVLRs, extra bytes), read the same in our reader.

Usage (ctest runs it): laspy_peer_check.py --tool las_peer_tool --info las-info
                                            --data DIR --work DIR
"""

import argparse
import csv
import datetime
import io
import json
import os
import subprocess
import sys

SKIP = 77

try:
    import numpy as np
    import laspy
except ImportError as e:  # pragma: no cover - depends on the machine
    print(f"SKIP: laspy peer check needs laspy and numpy importable by {sys.executable} "
          f"({e}); install them with: {sys.executable} -m pip install laspy numpy")
    sys.exit(SKIP)

# Our dump's columns that hold floating-point values; the rest are integers.
FLOAT64 = {"x", "y", "z", "gps_time"}
FLOAT32 = {"scan_angle"}


class Mismatch(Exception):
    pass


def run(cmd):
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise Mismatch(f"{' '.join(cmd)} exited {p.returncode}: {p.stderr.strip()}")
    return p.stdout


def our_points(tool, path):
    """Every point as read by our reader: a dict of column name -> numpy array."""
    rows = list(csv.reader(io.StringIO(run([tool, "dump", path]))))
    names, data = rows[0], rows[1:]
    cols = {}
    for i, name in enumerate(names):
        values = [r[i] for r in data]
        if name in FLOAT64:
            cols[name] = np.array([float(v) for v in values], dtype=np.float64)
        elif name in FLOAT32:
            cols[name] = np.array([float(v) for v in values], dtype=np.float64).astype(np.float32)
        else:
            cols[name] = np.array([int(v) for v in values], dtype=np.int64)
    return cols


def our_header(info, path):
    return json.loads(run([info, "--json", path]))


def laspy_points(las):
    """laspy's view of the points, in our dump's columns (0 where the format has no field)."""
    fmt = las.header.point_format.id
    names = set(las.point_format.dimension_names)
    n = len(las.points)
    zero = np.zeros(n, dtype=np.int64)

    def dim(name, default=zero):
        return np.asarray(las[name]).astype(np.int64) if name in names else default

    cols = {
        "X": dim("X"), "Y": dim("Y"), "Z": dim("Z"),
        "x": np.asarray(las.x, dtype=np.float64),
        "y": np.asarray(las.y, dtype=np.float64),
        "z": np.asarray(las.z, dtype=np.float64),
        "intensity": dim("intensity"),
        "return_number": dim("return_number"),
        "number_of_returns": dim("number_of_returns"),
        "scan_direction_flag": dim("scan_direction_flag"),
        "edge_of_flight_line": dim("edge_of_flight_line"),
        "classification": dim("classification"),
        "synthetic": dim("synthetic"),
        "key_point": dim("key_point"),
        "withheld": dim("withheld"),
        "overlap": dim("overlap"),
        "scanner_channel": dim("scanner_channel"),
        "user_data": dim("user_data"),
        "point_source_id": dim("point_source_id"),
        "gps_time": (np.asarray(las.gps_time, dtype=np.float64) if "gps_time" in names
                     else np.zeros(n)),
        "red": dim("red"), "green": dim("green"), "blue": dim("blue"),
        "nir": dim("nir"),
    }
    if fmt >= 6:
        raw = dim("scan_angle")
        cols["scan_angle_raw"] = raw
        cols["scan_angle"] = (raw * 0.006).astype(np.float32)
    else:
        raw = dim("scan_angle_rank")
        cols["scan_angle_raw"] = raw
        cols["scan_angle"] = raw.astype(np.float32)
    return cols


def same_arrays(what, ours, theirs):
    if ours.shape != theirs.shape:
        raise Mismatch(f"{what}: {ours.shape[0]} values in ours, {theirs.shape[0]} in laspy")
    # Bit equality for floats: compare the bytes, so that -0.0 vs 0.0 or NaNs would show.
    if ours.dtype.kind == "f":
        bad = np.nonzero(ours.view(np.uint64 if ours.itemsize == 8 else np.uint32)
                         != theirs.astype(ours.dtype).view(
                             np.uint64 if ours.itemsize == 8 else np.uint32))[0]
    else:
        bad = np.nonzero(ours != theirs.astype(ours.dtype))[0]
    if bad.size:
        i = bad[0]
        raise Mismatch(f"{what}: {bad.size} points differ, first at {i}: "
                       f"ours {ours[i]!r}, laspy {theirs[i]!r}")


def same(what, ours, theirs):
    if ours != theirs:
        raise Mismatch(f"{what}: ours {ours!r}, laspy {theirs!r}")


def compare_file(tool, info, path):
    """Our reader and laspy agree on every header field and every point of `path`."""
    las = laspy.read(path)
    lh = las.header
    j = our_header(info, path)
    h = j["header"]
    same("version", (h["version_major"], h["version_minor"]),
         (lh.version.major, lh.version.minor))
    same("point format", h["point_format"], lh.point_format.id)
    same("record length", h["point_record_length"], lh.point_format.size)
    same("point count", h["point_count"], lh.point_count)
    same("offset to point data", h["offset_to_point_data"], lh.offset_to_point_data)
    same("file source id", h["file_source_id"], lh.file_source_id)
    same("global encoding", h["global_encoding"], lh.global_encoding.value)
    same("project id", h["project_id"], str(lh.uuid))
    same("system identifier", h["system_identifier"], lh.system_identifier)
    same("generating software", h["generating_software"], lh.generating_software)
    if lh.creation_date is not None:
        ours = (datetime.date(h["creation_year"], 1, 1)
                + datetime.timedelta(days=h["creation_day"] - 1))
        same("creation date", ours, lh.creation_date)
    for name, theirs in (("scale", lh.scales), ("offset", lh.offsets),
                         ("min", lh.mins), ("max", lh.maxs)):
        same_arrays(f"header {name}", np.array(h[name], dtype=np.float64),
                    np.asarray(theirs, dtype=np.float64))
    by_return = np.array(h["points_by_return"], dtype=np.int64)
    theirs = np.asarray(lh.number_of_points_by_return, dtype=np.int64)
    same_arrays("points by return", by_return[:theirs.size], theirs)
    same("number of VLRs", h["number_of_vlrs"], len(lh.vlrs))
    for i, (ov, lv) in enumerate(zip(j["vlrs"], lh.vlrs)):
        same(f"VLR {i}", (ov["user_id"], ov["record_id"], ov["description"]),
             (lv.user_id, lv.record_id, lv.description))
    if lh.version.minor >= 4:
        # (laspy lists no EVLR for 1.3; we list 1.3's waveform record, so only 1.4 compares.)
        same("number of EVLRs", len(j["evlrs"]), len(lh.evlrs or []))
        for i, (ov, lv) in enumerate(zip(j["evlrs"], lh.evlrs or [])):
            same(f"EVLR {i}", (ov["user_id"], ov["record_id"]), (lv.user_id, lv.record_id))
        same("start of first EVLR", h["start_of_first_evlr"], lh.start_of_first_evlr)
    if lh.version.minor >= 3:
        same("start of waveform data", h["start_of_waveform_data"],
             lh.start_of_waveform_data_packet_record)

    ours_pts = our_points(tool, path)
    theirs_pts = laspy_points(las)
    for name, col in ours_pts.items():
        same_arrays(f"point field {name}", col, theirs_pts[name])
    return las, ours_pts


def check_written(src_las, out_las, fmt):
    """A copy our writer made keeps the source's points (what the target format can hold)."""
    s, o = laspy_points(src_las), laspy_points(out_las)
    keep = ["X", "Y", "Z", "x", "y", "z", "intensity", "return_number", "number_of_returns",
            "scan_direction_flag", "edge_of_flight_line", "classification", "synthetic",
            "key_point", "withheld", "user_data", "point_source_id", "gps_time"]
    if fmt == 3:
        keep += ["red", "green", "blue", "scan_angle_raw"]
    for name in keep:
        same_arrays(f"copied field {name}", o[name], s[name])
    if fmt == 6:
        want = np.rint(s["scan_angle"].astype(np.float64) / 0.006).astype(np.int64)
        same_arrays("copied scan angle (0.006-degree steps)", o["scan_angle_raw"], want)
    check_header_matches_points(out_las)
    sh, oh = src_las.header, out_las.header
    same_arrays("copied scale", np.asarray(oh.scales), np.asarray(sh.scales))
    same_arrays("copied offset", np.asarray(oh.offsets), np.asarray(sh.offsets))
    n = min(5, len(sh.number_of_points_by_return))
    same_arrays("copied points by return (1..5)",
                np.asarray(oh.number_of_points_by_return[:n], dtype=np.int64),
                np.asarray(sh.number_of_points_by_return[:n], dtype=np.int64))


def check_header_matches_points(las):
    """The writer's header: bounds are the point extremes, counts the return histogram."""
    h = las.header
    same("point count vs points", h.point_count, len(las.points))
    if len(las.points):
        for axis, mn, mx in (("x", h.mins[0], h.maxs[0]), ("y", h.mins[1], h.maxs[1]),
                             ("z", h.mins[2], h.maxs[2])):
            v = np.asarray(getattr(las, axis), dtype=np.float64)
            same(f"header min {axis}", float(mn), float(v.min()))
            same(f"header max {axis}", float(mx), float(v.max()))
    # LAS 1.0-1.3 headers count returns 1..5 only; 1.4 counts 1..15.
    slots = 15 if h.version.minor >= 4 else 5
    rn = np.asarray(las.return_number, dtype=np.int64)
    hist = [int(np.count_nonzero(rn == k)) for k in range(1, slots + 1)]
    same("points by return vs points",
         [int(c) for c in h.number_of_points_by_return[:slots]], hist)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tool", required=True, help="las_peer_tool")
    ap.add_argument("--info", required=True, help="las-info")
    ap.add_argument("--data", required=True, help="folder of the shared LAS files")
    ap.add_argument("--work", required=True, help="scratch folder")
    a = ap.parse_args()
    os.makedirs(a.work, exist_ok=True)
    print(f"laspy {laspy.__version__}, numpy {np.__version__}, {sys.executable}")

    shared = sorted(os.path.join(d, f) for d, _, fs in os.walk(a.data)
                    for f in fs if f.endswith(".las"))
    if not shared:
        print(f"no .las files under {a.data}")
        return 1
    passed, failed = 0, 0

    def check(label, fn):
        nonlocal passed, failed
        try:
            fn()
            print(f"ok   {label}")
            passed += 1
        except Mismatch as e:
            print(f"FAIL {label}: {e}")
            failed += 1

    for path in shared:
        rel = os.path.relpath(path, a.data)
        check(f"read {rel}", lambda p=path: compare_file(a.tool, a.info, p))
        for fmt in (3, 6):
            out = os.path.join(a.work, rel.replace(os.sep, "_")[:-4] + f"_f{fmt}.las")

            def written(p=path, o=out, f=fmt):
                run([a.tool, "copy", p, o, str(f)])
                out_las, _ = compare_file(a.tool, a.info, o)
                check_written(laspy.read(p), out_las, f)
            check(f"write {rel} as format {fmt}", written)

    # The fuzz seeds: formats 4..10, 1.3 waveform data, 1.4 VLRs and EVLRs, extra bytes.
    seeds = os.path.join(os.path.dirname(os.path.abspath(__file__)), "fuzz_corpus", "seeds")
    for name in sorted(os.listdir(seeds)):
        if name.endswith(".las"):
            check(f"read seed {name}",
                  lambda p=os.path.join(seeds, name): compare_file(a.tool, a.info, p))

    for fmt in (3, 6):
        out = os.path.join(a.work, f"synthetic_f{fmt}.las")

        def synthetic(o=out, f=fmt):
            run([a.tool, "synth", o, str(f), "20000", str(11 + f)])
            las, _ = compare_file(a.tool, a.info, o)
            check_header_matches_points(las)
            same("synthetic scale", list(las.header.scales), [0.001, 0.001, 0.001])
        check(f"write synthetic format {fmt}", synthetic)

    # Files laspy writes, in every point format: the reader's decoding of formats 4..10.
    src = laspy.read(os.path.join(a.data, "simple.las"))
    rng = np.random.default_rng(5)
    for fmt in range(11):
        out = os.path.join(a.work, f"laspy_written_f{fmt}.las")

        def laspy_written(o=out, f=fmt):
            c = laspy.convert(src, point_format_id=f)
            n = len(c.points)
            if f >= 6:
                c.scan_angle = rng.integers(-15000, 15000, n).astype(np.int16)
                c.scanner_channel = rng.integers(0, 4, n).astype(np.uint8)
                c.overlap = rng.integers(0, 2, n).astype(np.uint8)
                c.classification = rng.integers(0, 256, n).astype(np.uint8)
            if f in (8, 10):
                c.nir = rng.integers(0, 65536, n).astype(np.uint16)
            c.write(o)
            compare_file(a.tool, a.info, o)
        check(f"read laspy-written format {fmt}", laspy_written)

    print(f"{passed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
