#!/usr/bin/env python3
"""Measures the fuel headroom of the simulator and writes docs/headroom.md.

For each plant (the default, the default with the TCU source, the paper's setting) and each
cycle (FTP-75+HUDDS, Artemis Urban, WLTC-HD), 25 noisy runs (seed 1) of the baseline, every
headroom probe and the preview-DP bound, all through `rpl eval --json`, in one table; the raw
results go to docs/headroom/results.json.

    python3 scripts/headroom.py [--rpl build/cli/rpl] [--runs 25]
"""
import argparse
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PLANTS = [
    ("default", None, "AMT, nominal source with observer, 7-15 t fleet on flat/rolling/hilly routes"),
    ("tcu", "deploy/config/sim_tcu.yaml", "the default with the TCU shift-schedule source"),
    ("paper", "deploy/config/sim_paper.yaml", "the paper's setting: ideal shifts, ideal inversion, one 9,070 kg truck, flat"),
]
CYCLES = ["ftp75+hudds", "artemis_urban", "wltc3b_hd"]
PROBES = ["glide", "gap-coast", "calm-shift", "over-shift", "lag", "glide-wide", "gear-oracle"]


def rpl_eval(rpl, config, policy, cycle, runs, extra=()):
    cmd = [rpl, "eval", "--policy", policy, "--cycle", cycle, "--runs", str(runs), "--noise",
           "--seed", "1", "--json", *extra]
    if config:
        cmd[2:2] = ["--config", config]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"{' '.join(cmd)}: {out.stderr}")
    return json.loads(out.stdout)


def verdict(p, b):
    if p["mpg_mean"] <= b["mpg_mean"] * 1.001:
        return "no saving"
    why = []
    if p["accel_rmse"] > b["accel_rmse"] + 0.15:
        why.append("outside the RMSE budget")
    if p["collisions"] > 0:
        why.append("collides")
    if p["shifts_mean"] > 1.3 * b["shifts_mean"]:
        why.append("over-shifts")
    if p["corridor_violation_s"] > b["corridor_violation_s"] + 0.5:
        why.append("leaves the corridor")
    return "saves, inside the budget" if not why else "saves, but " + ", ".join(why)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rpl", default=os.path.join(ROOT, "build/cli/rpl"))
    ap.add_argument("--runs", type=int, default=25)
    args = ap.parse_args()
    results = {}
    lines = []
    for name, config, what in PLANTS:
        for cycle in CYCLES:
            base = rpl_eval(args.rpl, config, "baseline", cycle, args.runs)
            rows = {"baseline": base}
            for p in PROBES:
                rows[p] = rpl_eval(args.rpl, config, p, cycle, args.runs)
            rows["preview-dp"] = rpl_eval(args.rpl, config, "preview-dp", cycle, args.runs,
                                          ["--dp-grid-error"])
            results[f"{name}/{cycle}"] = rows
            print(name, cycle, "done", file=sys.stderr)
    os.makedirs(os.path.join(ROOT, "docs/headroom"), exist_ok=True)
    with open(os.path.join(ROOT, "docs/headroom/results.json"), "w") as f:
        json.dump(results, f, indent=1, sort_keys=True)

    for name, config, what in PLANTS:
        lines.append(f"### {name}: {what}\n")
        lines.append(f"`{('--config ' + config) if config else '(no --config)'}`\n")
        for cycle in CYCLES:
            rows = results[f"{name}/{cycle}"]
            b = rows["baseline"]
            dp = rows["preview-dp"]
            g = dp["dp_grid"]
            lines.append(f"**{cycle}** (baseline {b['mpg_mean']:.3f} ± {b['mpg_std']:.3f} MPG, "
                         f"accel RMSE {b['accel_rmse']:.3f} m/s², {b['shifts_mean']:.0f} shifts, "
                         f"{b['collisions']} collisions, {b['corridor_violation_s']:.1f} s outside the corridor)\n")
            lines.append("| policy | MPG | gain | accel RMSE | shifts | collisions | corridor s | mean reward | verdict |")
            lines.append("|---|---|---|---|---|---|---|---|---|")
            for p in ["baseline"] + PROBES:
                r = rows[p]
                gain = 100 * (r["mpg_mean"] / b["mpg_mean"] - 1)
                v = "—" if p == "baseline" else verdict(r, b)
                lines.append(f"| {p} | {r['mpg_mean']:.3f} | {gain:+.2f} % | {r['accel_rmse']:.3f} | "
                             f"{r['shifts_mean']:.0f} | {r['collisions']} | {r['corridor_violation_s']:.1f} | "
                             f"{r['mean_reward']:.5f} | {v} |")
            gain = 100 * (dp["mpg_mean"] / b["mpg_mean"] - 1)
            best = max(rows[p]["mpg_mean"] for p in PROBES)
            lines.append(f"| **preview-dp bound** | {dp['mpg_mean']:.3f} | {gain:+.2f} % | — | — | 0 | 0 | — | "
                         f"grid: run 0 {g['mpg_run0']:.3f} → {g['mpg_run0_half_steps']:.3f} at half steps "
                         f"({100 * g['rel_diff']:+.2f} %); ≥ every probe: {'yes' if dp['mpg_mean'] >= best else 'NO'} |")
            lines.append("")
    table = "\n".join(lines)
    path = os.path.join(ROOT, "docs/headroom.md")
    text = open(path).read() if os.path.exists(path) else ""
    begin, end = "<!-- headroom table begin -->", "<!-- headroom table end -->"
    if begin in text and end in text:
        text = text[:text.index(begin) + len(begin)] + "\n" + table + "\n" + text[text.index(end):]
    else:
        text += f"\n{begin}\n{table}\n{end}\n"
    with open(path, "w") as f:
        f.write(text)


if __name__ == "__main__":
    main()
