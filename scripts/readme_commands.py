#!/usr/bin/env python3
"""Print the README's quick-start commands, one per line, exactly as written there.

    python3 scripts/readme_commands.py            # both
    python3 scripts/readme_commands.py 1          # the first (the main job)

The quick start is the first ```sh block under the heading "## Quick start". CI runs what this
prints, so the README and CI cannot drift. Exits 1 if the block is missing or does not hold
exactly two commands, the first a `cargo xtask reproduce` and the second a `cargo test`.
"""

import re
import sys
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def commands(text):
    section = re.search(r"^## Quick start\n(.*?)(?=^## )", text, re.S | re.M)
    if not section:
        raise SystemExit("README.md has no '## Quick start' section")
    block = re.search(r"^```sh\n(.*?)^```", section.group(1), re.S | re.M)
    if not block:
        raise SystemExit("README.md's quick start has no ```sh block")
    lines = [line.strip() for line in block.group(1).splitlines() if line.strip()]
    lines = [line for line in lines if not line.startswith("#")]
    if len(lines) != 2 or not lines[0].startswith("cargo xtask reproduce") or not lines[1].startswith("cargo test"):
        raise SystemExit(f"README.md's quick start must hold two commands (reproduce, then test); it holds {lines}")
    return lines


def main():
    found = commands(README.read_text())
    if len(sys.argv) == 2:
        print(found[int(sys.argv[1]) - 1])
    else:
        print("\n".join(found))


if __name__ == "__main__":
    main()
