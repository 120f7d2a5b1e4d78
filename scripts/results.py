#!/usr/bin/env python3
"""Learning results: the training runs of docs/results.md and their Table 2 beside the headroom.

  python3 scripts/results.py run [--jobs 2] NAME[:SEED,SEED..] ...
      rpl train --config docs/results/NAME.yaml --seed SEED --out runs/results/NAME_sSEED
      for each (default seed 1), --jobs at a time (each is one thread).
  python3 scripts/results.py table
      For every runs/results/NAME_sSEED/ with a finished run: the final policy (policy.rplw)
      and the selected one (best_policy.rplw) on FTP-75+HUDDS, Artemis Urban and WLTC-HD, 25
      noisy runs (`rpl eval --policy FILE --cycle C --runs 25 --noise --seed 1 --json`, the
      protocol of docs/headroom.md, whose baseline, probes and preview-DP bound are read from
      docs/headroom/results.json); the curve statistics; the files under docs/results/runs/;
      docs/results/table2.json; the table of docs/results.md between its markers; Figure 3
      (docs/results/figure3_default.png, gnuplot via scripts/plot_curves.sh); the headline
      policy (docs/results/headline/).
"""
import argparse
import csv
import json
import os
import shutil
import statistics
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RPL = os.path.join(ROOT, "build", "cli", "rpl")
RUNS = os.path.join(ROOT, "runs", "results")
DOCS = os.path.join(ROOT, "docs", "results")
CYCLES = ["ftp75+hudds", "artemis_urban", "wltc3b_hd"]
# name -> (environment, agent label, rpl eval --config)
RUNS_KNOWN = {
    "default_rpl": ("default", "RPL, bias-free gear head", None),
    "default_rpl_twin": ("default", "RPL, bias-free gear head, two critics", None),
    "default_rpl_summed": ("default", "RPL, the paper's summed gear residual", None),
    "default_rl": ("default", "RL from scratch", None),
    "paperobs_rpl": ("paper-faithful", "RPL, bias-free gear head", "docs/results/sim_paperobs.yaml"),
    "paperobs_rpl_summed": ("paper-faithful", "RPL, the paper's summed gear residual",
                            "docs/results/sim_paperobs.yaml"),
    "paperobs_rl": ("paper-faithful", "RL from scratch", "docs/results/sim_paperobs.yaml"),
}
BEGIN, END = "<!-- results table begin -->", "<!-- results table end -->"


def run_one(name, seed):
    out = os.path.join(RUNS, f"{name}_s{seed}")
    shutil.rmtree(out, ignore_errors=True)
    os.makedirs(RUNS, exist_ok=True)
    cmd = [RPL, "train", "--config", os.path.join(DOCS, f"{name}.yaml"), "--seed", str(seed),
           "--out", out]
    with open(out + ".log", "w") as log:
        rc = subprocess.call(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
    return name, seed, rc


def cmd_run(args):
    todo = []
    for spec in args.runs:
        name, _, seeds = spec.partition(":")
        if name not in RUNS_KNOWN:
            sys.exit(f"results.py: unknown run {name} (known: {', '.join(RUNS_KNOWN)})")
        for s in (seeds.split(",") if seeds else ["1"]):
            todo.append((name, int(s)))
    with ThreadPoolExecutor(args.jobs) as pool:
        for name, seed, rc in pool.map(lambda t: run_one(*t), todo):
            print(f"{name} seed {seed}: exit {rc}", flush=True)


def rpl_eval(policy, cycle, config, runs=25, noise=True):
    cmd = [RPL, "eval", "--policy", policy, "--cycle", cycle, "--runs", str(runs), "--seed", "1",
           "--json"]
    if noise:
        cmd.append("--noise")
    if config:
        cmd += ["--config", config]
    return json.loads(subprocess.check_output(cmd, cwd=ROOT))


def curve_stats(run_dir, config):
    rows = list(csv.DictReader(open(os.path.join(run_dir, "curve.csv"))))
    source = rpl_eval("baseline", "ftp75+hudds", config, runs=3, noise=False)
    active = [r for r in rows if r["residual_active"] == "1"]
    below = [r for r in active if float(r["eval_mpg"]) < source["mpg_mean"]]
    gate = int(active[0]["cycle"]) if active else None
    final_gain = 100 * (float(rows[-1]["eval_mpg"]) / source["mpg_mean"] - 1)
    return {"cycles": len(rows), "gate_cycle": gate, "evals_after_gate": len(active),
            "evals_below_source": len(below), "source_eval_mpg": source["mpg_mean"],
            "source_eval_reward": source["mean_reward"],
            "best_eval_reward": max(float(r["eval_mean_reward"]) for r in rows),
            "final_eval_gain_pct": final_gain, "wall_s": float(rows[-1]["wall_s"]),
            "curve": [(int(r["cycle"]), float(r["eval_mpg"])) for r in rows]}


def first_cycle_reaching(curve, source_mpg, gain_pct):
    for c, mpg in curve:
        if 100 * (mpg / source_mpg - 1) >= gain_pct:
            return c
    return None


def cmd_table(_):
    headroom = json.load(open(os.path.join(ROOT, "docs", "headroom", "results.json")))
    results = {}
    for d in sorted(os.listdir(RUNS)):
        run_dir = os.path.join(RUNS, d)
        name, _, seed = d.rpartition("_s")
        if name not in RUNS_KNOWN or not os.path.exists(os.path.join(run_dir, "table2.json")):
            continue
        env, label, config = RUNS_KNOWN[name]
        r = {"name": name, "seed": int(seed), "environment": env, "agent": label,
             "curve_stats": curve_stats(run_dir, config), "eval": {}}
        for which, f in (("final", "policy.rplw"), ("selected", "best_policy.rplw")):
            path = os.path.join(run_dir, f)
            if not os.path.exists(path):
                continue
            r["eval"][which] = {c: rpl_eval(path, c, config) for c in CYCLES}
        results[d] = r
        dest = os.path.join(DOCS, "runs", d)
        os.makedirs(dest, exist_ok=True)
        for f in ("curve.csv", "table2.md", "table2.json", "policy.rplw", "best_policy.rplw"):
            if os.path.exists(os.path.join(run_dir, f)):
                shutil.copy(os.path.join(run_dir, f), dest)
        print(f"evaluated {d}", flush=True)
    json.dump(results, open(os.path.join(DOCS, "table2.json"), "w"), indent=1)

    def gain(mpg, base):
        return 100 * (mpg / base - 1)

    lines = []
    for cycle in CYCLES:
        h = headroom[f"default/{cycle}"]
        base = h["baseline"]
        b = base["mpg_mean"]
        lines.append(f"\n**{cycle}** — 25 noisy runs (seed 1), the runs of docs/headroom.md "
                     f"(baseline {b:.3f} MPG, accel RMSE {base['accel_rmse']:.3f} m/s², "
                     f"{base['shifts_mean']:.0f} shifts)\n")
        lines.append("| environment | policy | MPG | gain | accel RMSE | shifts | collisions | "
                     "corridor s | mean reward | off-source gear |")
        lines.append("|---|---|---|---|---|---|---|---|---|---|")
        lines.append(f"| (both) | baseline (source) | {b:.3f} | +0.00 % | {base['accel_rmse']:.3f} | "
                     f"{base['shifts_mean']:.0f} | {base['collisions']} | "
                     f"{base['corridor_violation_s']:.1f} | {base['mean_reward']:.5f} | — |")
        for probe in ("glide", "gap-coast", "glide-wide"):
            p = h[probe]
            lines.append(f"| (both) | probe: {probe} | {p['mpg_mean']:.3f} | "
                         f"{gain(p['mpg_mean'], b):+.2f} % | {p['accel_rmse']:.3f} | "
                         f"{p['shifts_mean']:.0f} | {p['collisions']} | "
                         f"{p['corridor_violation_s']:.1f} | {p['mean_reward']:.5f} | — |")
        groups = {}
        for key, r in results.items():
            for which in ("selected", "final"):
                if which in r["eval"]:
                    groups.setdefault((r["environment"], r["agent"], which), []).append(
                        r["eval"][which][cycle])
        for (env, agent, which), evs in sorted(groups.items()):
            mpgs = [e["mpg_mean"] for e in evs]
            gains = [gain(m, b) for m in mpgs]
            g = (f"{statistics.mean(gains):+.2f} ± {statistics.stdev(gains):.2f} % ({len(evs)} seeds)"
                 if len(evs) > 1 else f"{gains[0]:+.2f} %")
            mean = lambda k: statistics.mean(e[k] for e in evs)
            lines.append(f"| {env} | {agent} ({which}) | {statistics.mean(mpgs):.3f} | {g} | "
                         f"{mean('accel_rmse'):.3f} | {mean('shifts_mean'):.0f} | "
                         f"{sum(e['collisions'] for e in evs)} | {mean('corridor_violation_s'):.1f} | "
                         f"{mean('mean_reward'):.5f} | {100 * mean('gear_off_source_share'):.2f} % |")
        bound = h["preview-dp"]
        lines.append(f"| (both) | **preview-DP bound** | {bound['mpg_mean']:.3f} | "
                     f"{gain(bound['mpg_mean'], b):+.2f} % | — | — | 0 | 0 | — | — |")
    lines.append("\nCurves (noise-free evaluation after each cycle, 3 runs: flat, rolling, hilly):\n")
    lines.append("| run | cycles | gate opened (cycle) | evals after the gate below the source | "
                 "final eval gain | best eval reward (source) | first cycle ≥ +1 % / +3 % | wall |")
    lines.append("|---|---|---|---|---|---|---|---|")
    for key, r in sorted(results.items()):
        cs = r["curve_stats"]
        c1 = first_cycle_reaching(cs["curve"], cs["source_eval_mpg"], 1.0)
        c3 = first_cycle_reaching(cs["curve"], cs["source_eval_mpg"], 3.0)
        lines.append(f"| {key} | {cs['cycles']} | {cs['gate_cycle']} | "
                     f"{cs['evals_below_source']} of {cs['evals_after_gate']} | "
                     f"{cs['final_eval_gain_pct']:+.2f} % | {cs['best_eval_reward']:.5f} "
                     f"({cs['source_eval_reward']:.5f}) | {c1} / {c3} | "
                     f"{cs['wall_s'] / 60:.1f} min |")
    md_path = os.path.join(ROOT, "docs", "results.md")
    md = open(md_path).read()
    if BEGIN in md and END in md:
        md = md[:md.index(BEGIN) + len(BEGIN)] + "\n" + "\n".join(lines) + "\n" + md[md.index(END):]
        open(md_path, "w").write(md)
    else:
        print("\n".join(lines))

    # Figure 3: seed 1 of each default-environment agent.
    specs = [f"{RUNS_KNOWN[n][1]}={os.path.join(DOCS, 'runs', n + '_s1')}"
             for n in ("default_rpl", "default_rpl_summed", "default_rl")
             if os.path.exists(os.path.join(DOCS, "runs", n + "_s1", "curve.csv"))]
    any_run = next((r for r in results.values() if r["environment"] == "default"), None)
    if specs and any_run:
        subprocess.call(["bash", os.path.join(ROOT, "scripts", "plot_curves.sh"),
                         os.path.join(DOCS, "figure3_default.png"),
                         str(any_run["curve_stats"]["source_eval_mpg"]), *specs], cwd=ROOT)
        env = dict(os.environ, COLUMN="6",
                   YLABEL="evaluation mean reward per step (noise-free FTP-75+HUDDS)")
        subprocess.call(["bash", os.path.join(ROOT, "scripts", "plot_curves.sh"),
                         os.path.join(DOCS, "figure3_default_reward.png"),
                         str(any_run["curve_stats"]["source_eval_reward"]), *specs], cwd=ROOT,
                        env=env)
    # The headline: the selected policy of the bias-free agent's best seed on FTP-75+HUDDS.
    heads = [(r["eval"]["selected"]["ftp75+hudds"]["mpg_mean"], k) for k, r in results.items()
             if r["name"] == "default_rpl" and "selected" in r["eval"]]
    if heads:
        _, k = max(heads)
        dest = os.path.join(DOCS, "headline")
        os.makedirs(dest, exist_ok=True)
        shutil.copy(os.path.join(RUNS, k, "best_policy.rplw"), os.path.join(dest, "policy.rplw"))
        shutil.copy(os.path.join(ROOT, "deploy", "config", "sim.yaml"), os.path.join(dest, "sim.yaml"))
        open(os.path.join(dest, "README.md"), "w").write(
            f"# The headline policy\n\n`policy.rplw`: the selected policy of run `{k}` "
            f"(docs/results/default_rpl.yaml, seed {results[k]['seed']}), trained and evaluated on "
            "`sim.yaml` (deploy/config/sim.yaml, the default plant).\n\n"
            "    rpl eval --policy docs/results/headline/policy.rplw --config "
            "docs/results/headline/sim.yaml --cycle ftp75+hudds --runs 25 --noise --seed 1\n")


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--jobs", type=int, default=2)
    r.add_argument("runs", nargs="+")
    sub.add_parser("table")
    args = p.parse_args()
    if not os.path.exists(RPL):
        sys.exit(f"results.py: {RPL} not built (bash scripts/build.sh)")
    {"run": cmd_run, "table": cmd_table}[args.cmd](args)


if __name__ == "__main__":
    main()
