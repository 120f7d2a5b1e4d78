#!/usr/bin/env python3
"""The picture of docs/architecture.md, drawn from the build: the project's libraries and
binaries (CMake targets rpl*, tests and fuzzers left out) and what links what, grouped by the
folder that defines them.

    cmake -S . -B /tmp/graph -G Ninja --graphviz=/tmp/graph/deps.dot
    python3 scripts/architecture_graph.py /tmp/graph/deps.dot docs/architecture.svg
"""
import re
import subprocess
import sys

FOLDER = [  # target-name pattern -> folder (the CMakeLists.txt that defines it)
    (r"^rpl-actor$|^rpl_actor|^rpl_policy_client$", "actor"),
    (r"^rpl-replay$|^rpl_replay", "replay"),
    (r"^rpl-learner$|^rpl_learner|^rpl_policy_(store|service)$", "learner"),
    (r"^rpl_fleet_observation$|^rpl_policy$", "policy"),
    (r"^rpl_fleet_sim$", "fleet_sim"),
    (r"^rpl_(proto|dds_types|dds_idl)$", "proto"),
    (r"^rpl_(common|tls|signing|metrics|sha256)$", "common"),
    (r"^rpl_(bench|service_bench)$", "bench"),
    (r"^rpl$|^rpl_(fleet_launcher|dashboard_server|health|report)$", "cli"),
]


def folder_of(name):
    for pattern, folder in FOLDER:
        if re.search(pattern, name):
            return folder
    return None


def main():
    dot_in, svg_out = sys.argv[1], sys.argv[2]
    text = open(dot_in).read()
    names = dict(re.findall(r'"(node\d+)" \[ label = "([^"]+)"', text))
    edges = re.findall(r'"(node\d+)" -> "(node\d+)"', text)
    keep = {n: l for n, l in names.items()
            if l.startswith("rpl") and not l.endswith("_test") and folder_of(l)}
    out = ["digraph rpl {", '  rankdir=LR; node [shape=box, fontname="Helvetica", fontsize=10];',
           '  graph [fontname="Helvetica", fontsize=11];']
    for folder in sorted({folder_of(l) for l in keep.values()}):
        out.append(f'  subgraph "cluster_{folder}" {{ label="{folder}/"; style=rounded;')
        for n, l in sorted(keep.items(), key=lambda kv: kv[1]):
            if folder_of(l) == folder:
                shape = ", shape=ellipse, style=bold" if not l.startswith("rpl_") else ""
                out.append(f'    "{l}" [label="{l}"{shape}];')
        out.append("  }")
    seen = set()
    for a, b in edges:
        if a in keep and b in keep and (keep[a], keep[b]) not in seen and keep[a] != keep[b]:
            seen.add((keep[a], keep[b]))
            out.append(f'  "{keep[a]}" -> "{keep[b]}";')
    out.append("}")
    dot = "\n".join(out) + "\n"
    # The transitive reduction (tred) keeps the picture readable: an edge implied by a path stays out.
    reduced = subprocess.run(["tred"], input=dot, capture_output=True, text=True, check=True).stdout
    subprocess.run(["dot", "-T" + svg_out.rsplit(".", 1)[-1], "-o", svg_out], input=reduced, text=True, check=True)
    print(f"architecture_graph: {len(keep)} targets, {len(seen)} links -> {svg_out}")


if __name__ == "__main__":
    main()
