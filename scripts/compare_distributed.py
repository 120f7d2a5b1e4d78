#!/usr/bin/env python3
"""The distributed path against rpl train, on the same protocol (docs/results.md).

Reads rpl train's curve.csv files and the evaluation drives of rpl-actor's log (the lines
"episode VEHICLE N eval mpg M accel_rmse_mps2 R shifts S policy_version V"), and writes a
per-cycle CSV and a Markdown summary.

  scripts/compare_distributed.py --baseline 8.514494 \
      --train runs/train_s1 runs/train_s2 runs/train_s3 \
      --distributed runs/distributed_s1 runs/distributed_s2 \
      --csv docs/results/distributed/comparison.csv --md docs/results/distributed/comparison.md
"""
import argparse
import csv
import os


def train_curve(d):
    rows = list(csv.DictReader(open(os.path.join(d, "curve.csv"))))
    return [(float(r["eval_mpg"]), float(r["eval_accel_rmse"]), float(r["eval_shifts"])) for r in rows]


def distributed_curve(d):
    out = []
    for line in open(os.path.join(d, "logs", "actor-a0.out")):
        w = line.split()
        if len(w) >= 12 and w[0] == "episode" and w[3] == "eval":
            out.append((float(w[5]), float(w[7]), float(w[9])))
    return out


def summary(name, curve, base):
    g = [100.0 * (m / base - 1.0) for m, _, _ in curve]
    n = len(g)
    late = g[n // 2:]
    return {
        "run": name,
        "cycles": n,
        "gain_c10": g[9] if n >= 10 else float("nan"),
        "gain_c30": g[29] if n >= 30 else float("nan"),
        "gain_final": g[-1],
        "gain_mean_2nd_half": sum(late) / len(late),
        "gain_best": max(g),
        "below_baseline": sum(1 for x in g if x < 0),
        "rmse_final": curve[-1][1],
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--baseline", type=float, required=True)
    ap.add_argument("--train", nargs="+", default=[])
    ap.add_argument("--distributed", nargs="+", default=[])
    ap.add_argument("--csv", required=True)
    ap.add_argument("--md", required=True)
    a = ap.parse_args()
    runs = [(f"rpl train ({os.path.basename(d)})", train_curve(d)) for d in a.train]
    runs += [(f"distributed ({os.path.basename(d)})", distributed_curve(d)) for d in a.distributed]
    n = min(len(c) for _, c in runs)
    with open(a.csv, "w") as f:
        f.write("cycle," + ",".join(name.replace(",", ";") for name, _ in runs) + "\n")
        for i in range(n):
            f.write(f"{i + 1}," + ",".join(f"{c[i][0]:.6f}" for _, c in runs) + "\n")
    with open(a.md, "w") as f:
        f.write(f"Evaluated MPG (noise-free FTP-75+HUDDS, policy mode) per training cycle against the "
                f"baseline's {a.baseline:.6f}; gains in %.\n\n")
        f.write("| run | cycles | cycle 10 | cycle 30 | final | mean of 2nd half | best | cycles below baseline | final accel RMSE |\n")
        f.write("|---|---|---|---|---|---|---|---|---|\n")
        for name, c in runs:
            s = summary(name, c[:n], a.baseline)
            f.write(f"| {s['run']} | {s['cycles']} | {s['gain_c10']:+.3f} | {s['gain_c30']:+.3f} | "
                    f"{s['gain_final']:+.3f} | {s['gain_mean_2nd_half']:+.3f} | {s['gain_best']:+.3f} | "
                    f"{s['below_baseline']} | {s['rmse_final']:.4f} |\n")
    print(open(a.md).read())


if __name__ == "__main__":
    main()
