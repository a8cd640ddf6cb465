#!/usr/bin/env python3
"""Floating-point operations per simulated trajectory step, from instruction counts.

    python3 scripts/flop_count.py BINARY SYSTEM [REPS]
    python3 scripts/flop_count.py --kernel BINARY ADD MUL DIV SQRT
    python3 scripts/flop_count.py --where BINARY SYSTEM

runs `valgrind --tool=callgrind --dump-instr=yes` on `BINARY` (the `rollout_instructions`
example, built for AVX2: valgrind does not run AVX-512) with `REPS` batches (default 2) and with
none, takes each executed instruction's count, reads its mnemonic and operands from `objdump -d`
of the object it belongs to (the example and the shared libraries it calls), and prints the
difference per trajectory step (the example's batches are 48 trajectories of 150 steps) as
JSON, by class.

The mapping from instructions to floating-point operations on doubles (stated, not measured):

* packed `(v)addpd`, `subpd`, `minpd`, `maxpd` (class `add`), `mulpd` (`mul`), `divpd` (`div`),
  `sqrtpd` (`sqrt`): 2 operations with an `xmm` destination, 4 with `ymm`, 8 with `zmm`;
* the scalar `…sd` forms: 1;
* fused `vfmadd…`/`vfmsub…`/`vfnmadd…`/`vfnmsub…` (`fma`): 2 per element (the simulation uses
  none, so that its bits do not depend on the instruction set; the platform's `libm` may);
* comparisons, blends, rounding, conversions, logic on floating-point registers (sign flips,
  masks) and moves are not operations here; comparisons and blends are counted apart
  (`compare`, `blend`), for a view of the rest of the work.

`--kernel` checks the mapping on `peak_kernel` (benches/examples), whose operations are known: it
counts a run of 64·8 rounds less one of none and prints that count next to the kernel's own
(they must agree exactly; the rounds' loop control is integer work).

`--where` says where a system's instructions go: callgrind's self cost per function (of
`callgrind_annotate --inclusive=no`), grouped by the function the code was inlined into, so a
group holds what the compiler inlined there (the lockstep loop holds parts of the normal draws).

Every instruction executed is counted, so the idle lanes of a lockstep group compute too: the
example's batches of 48 fill every lane, so none idle there.
"""

import collections
import json
import re
import subprocess
import sys
import tempfile

CLASSES = {
    "add": ("addpd", "subpd", "minpd", "maxpd", "addsd", "subsd", "minsd", "maxsd"),
    "mul": ("mulpd", "mulsd"),
    "div": ("divpd", "divsd"),
    "sqrt": ("sqrtpd", "sqrtsd"),
}
COMPARE = re.compile(r"^v?cmp\w*p[sd]$|^v?u?comisd$")
BLEND = re.compile(r"^v?blendv?pd$")
FMA = re.compile(r"^vf(n?)m(add|sub)\w*(pd|sd)$")
STEPS_PER_REP = 48 * 150


def width(mnemonic, operands):
    if mnemonic.endswith("sd"):
        return 1
    first = operands.split(",")[0]
    return {"x": 2, "y": 4, "z": 8}.get(first.strip()[:1], 2)


def disassemble(path):
    """Address → (mnemonic, operands) of every instruction of an object."""
    out = subprocess.run(
        ["objdump", "-d", "--no-show-raw-insn", "-M", "intel", path], capture_output=True, text=True, check=True
    ).stdout
    table = {}
    for line in out.splitlines():
        m = re.match(r"^\s*([0-9a-f]+):\s+(\S+)\s*(.*)$", line)
        if m:
            table[int(m.group(1), 16)] = (m.group(2), m.group(3))
    return table


def executed(profile):
    """(object, address) → times executed, from a callgrind profile with `--dump-instr=yes`."""
    counts = collections.Counter()
    names, obj, addr, skip = {}, None, 0, False
    for line in open(profile):
        line = line.rstrip("\n")
        m = re.match(r"^(c?ob)=\((\d+)\)(?: (.*))?$", line)
        if m:  # an object's name is given once, in an `ob=` or a `cob=` line
            if m.group(3):
                names[m.group(2)] = m.group(3)
            if m.group(1) == "ob":
                obj = names.get(m.group(2))
            continue
        if line.startswith("calls="):
            skip = True  # the next cost line is the call's inclusive cost
            continue
        m = re.match(r"^(0x[0-9a-f]+|[+-]\d+|\*)\s+(\S+)\s+(\d+)$", line)
        if not m:
            continue
        a = m.group(1)
        addr = int(a, 16) if a.startswith("0x") else addr + int(a) if a != "*" else addr
        if skip:
            skip = False
            continue
        counts[(obj, addr)] += int(m.group(3))
    return counts


def flops(command):
    with tempfile.TemporaryDirectory() as tmp:
        out = f"{tmp}/callgrind.out"
        subprocess.run(
            ["valgrind", "--tool=callgrind", "--dump-instr=yes", f"--callgrind-out-file={out}", *command],
            capture_output=True, check=True,
        )
        counts = executed(out)
    tables = {}
    totals = collections.Counter()
    for (obj, addr), n in counts.items():
        if obj is None:
            continue
        if obj not in tables:
            try:
                tables[obj] = disassemble(obj)
            except (subprocess.CalledProcessError, FileNotFoundError):
                tables[obj] = {}
        mnemonic, operands = tables[obj].get(addr, ("?", ""))
        totals["instructions"] += n
        bare = mnemonic[1:] if mnemonic.startswith("v") else mnemonic
        for name, members in CLASSES.items():
            if bare in members:
                totals[name] += n * width(bare, operands)
        if FMA.match(mnemonic):
            totals["fma"] += 2 * n * width(mnemonic, operands)
        if COMPARE.match(mnemonic):
            totals["compare"] += n * width(bare, operands)
        if BLEND.match(mnemonic):
            totals["blend"] += n * width(bare, operands)
    return totals


def kernel(binary, mix):
    full, empty = flops([binary, *mix, "rounds=8"]), flops([binary, *mix, "rounds=0"])
    line = subprocess.run([binary, *mix, "rounds=1"], capture_output=True, text=True, check=True).stdout
    width = int(re.search(r"\((\d+) doubles", line).group(1))
    ops = [int(v) for v in re.findall(r"(\d+) (?:add|mul|div|sqrt)", line)]
    expected = dict(zip(("add", "mul", "div", "sqrt"), (8 * 64 * n * width for n in ops)))
    counted = {k: full[k] - empty[k] for k in expected}
    print(json.dumps({"counted": counted, "expected": expected, "agree": counted == expected}))
    return counted == expected


GROUPS = [
    ("derivative", ("derivative",)),
    ("lane step (RK4 sums, reward, bounds)", ("step_lanes", "step_one")),
    ("per-trajectory sums", ("summarize",)),
    ("ChaCha8 refills", ("rand_chacha", "refill")),
    ("normal draws", ("rand_distr", "ziggurat")),
    ("lockstep loop (features, policy, noise, records)", ("engine.rs", "Fn<A> for &F")),
]


def where(binary, system, reps=2):
    with tempfile.TemporaryDirectory() as tmp:
        out = f"{tmp}/callgrind.out"
        subprocess.run(
            ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", binary, str(reps), system],
            capture_output=True, check=True,
        )
        text = subprocess.run(
            ["callgrind_annotate", "--auto=no", "--inclusive=no", "--threshold=100", out],
            capture_output=True, text=True, check=True,
        ).stdout
    total, shares = None, collections.Counter()
    for line in text.splitlines():
        m = re.match(r"^\s*([0-9,]+) \(\s*[0-9.]+%\)\s+(.*)$", line)
        if not m:
            continue
        n, rest = int(m.group(1).replace(",", "")), m.group(2)
        if "PROGRAM TOTALS" in rest:
            total = n
            continue
        group = next((name for name, keys in GROUPS if any(k in rest for k in keys)), "other")
        shares[group] += n
    print(json.dumps({"system": system, "shares": {k: round(v / total, 3) for k, v in shares.most_common()}}))


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--where":
        return where(sys.argv[2], sys.argv[3])
    if len(sys.argv) > 1 and sys.argv[1] == "--kernel":
        raise SystemExit(0 if kernel(sys.argv[2], sys.argv[3:7]) else 1)
    if len(sys.argv) < 3:
        raise SystemExit(__doc__)
    binary, system = sys.argv[1], sys.argv[2]
    reps = int(sys.argv[3]) if len(sys.argv) > 3 else 2
    full, empty = flops([binary, str(reps), system]), flops([binary, "0", system])
    steps = reps * STEPS_PER_REP
    per_step = {k: (full[k] - empty[k]) / steps for k in sorted(set(full) | set(empty))}
    per_step["flops"] = sum(per_step.get(k, 0.0) for k in ("add", "mul", "div", "sqrt", "fma"))
    print(json.dumps({"system": system, "reps": reps, "per_trajectory_step": per_step}))


if __name__ == "__main__":
    main()
