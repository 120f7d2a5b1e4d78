#!/usr/bin/env python3
"""Writes the synthetic route grade profiles data/road/rolling.csv and data/road/hilly.csv.

Each is a sum of three sinusoids in distance (wavelengths and phases below), scaled so that the
largest |grade| over the 80 km is the profile's amplitude: 2 % (rolling) and 4 % (hilly).
Points every 25 m; the simulator interpolates linearly and
holds the last grade beyond 80 km. See data/PROVENANCE.md, "Road grade profiles".
"""
import math
import os

LENGTH_M = 80000
STEP_M = 25
PROFILES = {
    # name: (amplitude %, [(wavelength m, weight, phase rad)])
    "rolling": (2.0, [(1800.0, 1.0, 0.0), (700.0, 0.45, 1.1), (4300.0, 0.6, 2.3)]),
    "hilly": (4.0, [(2600.0, 1.0, 0.0), (900.0, 0.4, 0.7), (6100.0, 0.7, 1.9)]),
}


def shape(s, parts):
    return sum(w * (math.sin(2 * math.pi * s / lam + ph)) for lam, w, ph in parts)


def main():
    out_dir = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "data", "road")
    os.makedirs(out_dir, exist_ok=True)
    for name, (amplitude, parts) in PROFILES.items():
        xs = list(range(0, LENGTH_M + 1, STEP_M))
        raw = [shape(s, parts) for s in xs]
        scale = amplitude / max(abs(v) for v in raw)
        with open(os.path.join(out_dir, name + ".csv"), "w") as f:
            f.write("position_m,grade_pct\n")
            for s, v in zip(xs, raw):
                f.write(f"{s},{v * scale:.4f}\n")


if __name__ == "__main__":
    main()
