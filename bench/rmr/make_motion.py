#!/usr/bin/python3
"""Writes the RMR benchmark's motion and load as OpenSim .sto files (the same motion as bench/rmr_bench.cpp):
abduction with plane_elv 0.35 rad and axial_rot 0 held, shoulder_elv = 0.2 + 0.8 (1 - cos 2 pi t / 4 s) rad,
10 s at 100 Hz (1,001 rows), and 2 kg held at the elbow brace (19.6 N down at a point 2 cm below the ulna's origin).
usage: make_motion.py MOTION.sto LOADS.sto"""
import math
import sys


def write(path, name, columns, rows):
    with open(path, "w") as f:
        f.write(f"{name}\nversion=1\nnRows={len(rows)}\nnColumns={len(columns)}\ninDegrees=no\nendheader\n")
        f.write("\t".join(columns) + "\n")
        for r in rows:
            f.write("\t".join(f"{v:.17g}" for v in r) + "\n")


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    w = 2 * math.pi / 4.0
    times = [0.01 * k for k in range(1001)]
    write(sys.argv[1], "rmr_bench_abduction", ["time", "plane_elv", "shoulder_elv", "axial_rot"],
          [[t, 0.35, 0.2 + 0.8 * (1 - math.cos(w * t)), 0.0] for t in times])
    write(sys.argv[2], "rmr_bench_brace_2kg", ["time", "force_x", "force_y", "force_z", "point_x", "point_y", "point_z"],
          [[t, 0.0, -2 * 9.80665, 0.0, 0.0, -0.02, 0.0] for t in times])


if __name__ == "__main__":
    main()
