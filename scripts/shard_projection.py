#!/usr/bin/env python3
"""Unit sizes of finished runs and studies, and the wall time a job array of them would take.

    python3 scripts/shard_projection.py results/cp results/studies/readings-quad ...

Reads each folder's saved units (`state/*.json`: a learning phase per seed, a curve per seed and
curve; a study's variants, with each shared curve counted once, from `shared/`) and their
recorded times. Prints per folder the units, their total time and the longest, and the
projected wall time on 8, 32 and 128 nodes, one shard per node running with the threads the
units were timed on. The projection replays the shards' protocol: shard i of N computes the
units u with u mod N = i in order; a seed's learning phase is computed by the first shard
that needs it, while any other that needs it waits. It leaves out start-up, scheduling and the
filesystem, so it is a lower bound. Only the standard library.
"""

import json
import sys
from pathlib import Path

NODES = (8, 32, 128)


def body(path):
    text = path.read_text()
    return json.loads(text.split("\n", 1)[1])


def run_units(folder, shared_times):
    """A run's units in protocol order: (seed, kind, seconds), kind 'learning' or a curve name;
    a curve that the study's shared folder holds is ('shared', key) instead of its time."""
    state = Path(folder) / "state"
    summary = json.loads((Path(folder) / "summary.json").read_text())
    seeds = summary["configuration"]["seeds"]
    names = [c["curve"] for c in summary["curves"]]
    units = []
    for seed in range(seeds):
        learning = body(state / f"seed{seed}-learning.json")
        units.append((seed, "learning", learning["time"]["seconds"], learning["time"]["threads"]))
        for name in names:
            saved = body(state / f"seed{seed}-{name}.json")
            t = saved["time"]
            key = (t["seconds"], t["threads"])
            units.append((seed, name, 0.0 if key in shared_times and shared_times[key] else t["seconds"], t["threads"]))
            if key in shared_times:
                shared_times[key] = True  # counted once, by the first variant that uses it
    return units


def project(runs, shards):
    """Replays `shards` shards over `runs` (a study's variants one after the other, each a list
    of (seed, kind, seconds, threads)); returns the wall time."""
    clock = [0.0] * shards
    for units in runs:
        learning_done = {}
        learning = {u[0]: u[2] for u in units if u[1] == "learning"}
        curves = [u for u in units if u[1] != "learning"]
        # Unit numbers as the protocol gives them: seed by seed, curve by curve.
        for index, (seed, _, seconds, _) in enumerate(curves):
            shard = index % shards
            if seed not in learning_done:
                learning_done[seed] = clock[shard] + learning[seed]
                clock[shard] = learning_done[seed]
            else:
                clock[shard] = max(clock[shard], learning_done[seed])
            clock[shard] += seconds
    return max(clock)


def main():
    if len(sys.argv) < 2:
        raise SystemExit(__doc__)
    print("| folder | units | total (s) | longest unit (s) | threads | " + " | ".join(f"{n} nodes (s)" for n in NODES) + " |")
    print("| --- | --- | --- | --- | --- | " + " | ".join("---" for _ in NODES) + " |")
    for folder in sys.argv[1:]:
        folder = Path(folder)
        if (folder / "study.json").exists():
            shared = {}
            for f in sorted((folder / "shared").glob("*.json")):
                t = body(f)["time"]
                shared[(t["seconds"], t["threads"])] = False
            study = json.loads((folder / "study.json").read_text())
            runs = [run_units(folder / row["variant"], shared) for row in study["rows"]]
        else:
            runs = [run_units(folder, {})]
        units = [u for run in runs for u in run]
        total = sum(u[2] for u in units)
        longest = max(u[2] for u in units)
        threads = sorted({u[3] for u in units})
        cells = [f"{project(runs, n):,.0f}" for n in NODES]
        print(f"| `{folder}` | {len(units)} | {total:,.0f} | {longest:,.0f} | {threads} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
