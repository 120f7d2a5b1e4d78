#!/usr/bin/env python3
"""Measures the fuel headroom of the simulator and writes docs/headroom.md.

For each plant (the default, the default with the TCU source, the paper's setting) and each
cycle (FTP-75+HUDDS, Artemis Urban, WLTC-HD), 25 noisy runs (seed 1) of the baseline, every
headroom probe and the preview-DP bound, all through `rpl eval --json`, in one table; the raw
results go to docs/headroom/results.json.

    python3 scripts/headroom.py [--rpl build/cli/rpl] [--runs 25] [--plants default,tcu,paper]
                                [--table-only]

Results are kept per plant and cycle in docs/headroom/results.json (a rerun of some plants
keeps the others'); --table-only rewrites the table from that file. The TCU plant gets no
bound of its own: the preview DP does not depend on the source's gear rule except through the
corridor's envelope of the baseline's run, and the default plant's bound on the same runs
stands for it.
"""
import argparse
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PLANTS = [
    # name, config, description, the bound (with its grid error)
    ("default", None, "AMT, nominal source with observer, 7-15 t fleet on flat/rolling/hilly routes", "grid"),
    ("tcu", "deploy/config/sim_tcu.yaml", "the default with the TCU shift-schedule source", None),
    ("paper", "deploy/config/sim_paper.yaml", "the paper's setting: ideal shifts, ideal inversion, one 9,070 kg truck, flat", "bound"),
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
    ap.add_argument("--plants", default=",".join(p[0] for p in PLANTS))
    ap.add_argument("--table-only", action="store_true")
    args = ap.parse_args()
    path_json = os.path.join(ROOT, "docs/headroom/results.json")
    results = json.load(open(path_json)) if os.path.exists(path_json) else {}
    lines = []
    wanted = args.plants.split(",")
    for name, config, what, dp in PLANTS:
        if args.table_only or name not in wanted:
            continue
        for cycle in CYCLES:
            base = rpl_eval(args.rpl, config, "baseline", cycle, args.runs)
            rows = {"baseline": base}
            for p in PROBES:
                rows[p] = rpl_eval(args.rpl, config, p, cycle, args.runs)
            if dp:
                rows["preview-dp"] = rpl_eval(args.rpl, config, "preview-dp", cycle, args.runs,
                                              ["--dp-grid-error"] if dp == "grid" else [])
            # Merge with what another run of this script wrote meanwhile.
            results = json.load(open(path_json)) if os.path.exists(path_json) else {}
            results[f"{name}/{cycle}"] = rows
            os.makedirs(os.path.dirname(path_json), exist_ok=True)
            with open(path_json, "w") as f:
                json.dump(results, f, indent=1, sort_keys=True)
            print(name, cycle, "done", file=sys.stderr)
    results = json.load(open(path_json))

    for name, config, what, dp in PLANTS:
        if not all(f"{name}/{c}" in results for c in CYCLES):
            continue
        lines.append(f"### {name}: {what}\n")
        lines.append(f"`{('--config ' + config) if config else '(no --config)'}`\n")
        for cycle in CYCLES:
            rows = results[f"{name}/{cycle}"]
            b = rows["baseline"]
            bound = rows.get("preview-dp") or results.get(f"default/{cycle}", {}).get("preview-dp")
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
            best = max(rows[p]["mpg_mean"] for p in PROBES)
            if bound:
                gain = 100 * (bound["mpg_mean"] / b["mpg_mean"] - 1)
                g = bound.get("dp_grid")
                grid = (f"grid: run 0 {g['mpg_run0']:.3f} → {g['mpg_run0_half_steps']:.3f} at half steps "
                        f"({100 * g['rel_diff']:+.2f} %); " if g else "")
                own = "" if "preview-dp" in rows else " (the default plant's bound: same runs)"
                lines.append(f"| **preview-dp bound**{own} | {bound['mpg_mean']:.3f} | {gain:+.2f} % | — | — | 0 | 0 | — | "
                             f"{grid}≥ every probe: {'yes' if bound['mpg_mean'] >= best else 'NO'} |")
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
