#!/usr/bin/env python3
"""A measured roofline of the rollouts: each system's floating-point operations per trajectory
step against the machine's unfused peak for that operation mix.

    python3 scripts/roofline.py FLOPS.jsonl TARGET_DIR [RUNS]

`FLOPS.jsonl` holds one line of `scripts/flop_count.py` per system (counted on the AVX2 build:
the operations are the same on every instruction set, the bits being the same). `TARGET_DIR`
is a release build of `benches`' examples `peak_kernel` and `rollout_instructions` (for
example `target` for the native build, `target/avx2` for one with `RUSTFLAGS="-C
target-cpu=x86-64-v3"`). For each system it runs, `RUNS` times (default 5) and alternating,
the peak kernel with the system's mix (add, mul, div, sqrt) and the rollout example on one
thread, and prints their medians as a Markdown table:

* the peak, GFlop/s, for the system's mix;
* the limit, trajectory steps per second, at which the counted operations would run at that peak;
* the achieved rate, from the example (48 trajectories of 150 steps, the bounds lifted);
* the achieved fraction of the limit, and the instructions per step of the AVX2 build (from
  the count), of which the arithmetic is a small part.
"""

import json
import re
import statistics
import subprocess
import sys

REPS = {"3cp": 2}  # the example's batches per run: 3CP's steps are 100× dearer


def run(command):
    return subprocess.run(command, capture_output=True, text=True, check=True).stdout


def main():
    if len(sys.argv) < 3:
        raise SystemExit(__doc__)
    rows = [json.loads(line) for line in open(sys.argv[1]) if line.strip()]
    target = sys.argv[2].rstrip("/")
    runs = int(sys.argv[3]) if len(sys.argv) > 3 else 5
    kernel = f"{target}/release/examples/peak_kernel"
    example = f"{target}/release/examples/rollout_instructions"
    width = re.search(r"\((\d+) doubles", run([kernel, "1", "0", "0", "0", "0.01"])).group(1)
    print(f"{target}: {width} doubles per register; medians of {runs} alternating runs\n")
    print("| system | flops per step | of which div | peak for its mix | limit | achieved | fraction | instructions per step (AVX2 build) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for row in rows:
        system, c = row["system"], row["per_trajectory_step"]
        mix = [str(c.get(k, 0.0)) for k in ("add", "mul", "div", "sqrt")]
        peaks, rates = [], []
        for _ in range(runs):
            peaks.append(float(run([kernel, *mix, "1"]).split()[0]) * 1e9)
            rates.append(float(run([example, str(REPS.get(system, 20)), system]).split()[1]) * 1e6)
        peak, rate = statistics.median(peaks), statistics.median(rates)
        limit = peak / c["flops"]
        print(
            f"| {system} | {c['flops']:.0f} | {c.get('div', 0):.1f} | {peak / 1e9:.1f} GFlop/s | {limit / 1e6:.1f} M/s "
            f"| {rate / 1e6:.2f} M/s | {100 * rate / limit:.0f}% | {c['instructions']:.0f} |"
        )


if __name__ == "__main__":
    main()
