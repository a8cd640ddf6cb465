#!/usr/bin/env python3
"""Check every relative link (and its #anchor) in the repository's markdown files.

    python3 scripts/check_links.py

Markdown files: README.md, docs/**/*.md, the crates' and python's READMEs. A link
`[text](target)` or `![alt](target)` whose target is not a URL must name a file or folder that
exists (relative to the linking file); a `#anchor` must match a heading of the target file,
slugged as GitHub does (lower case, punctuation dropped, spaces to hyphens). Only the standard
library; exits 1 on any broken link.
"""

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def slug(heading):
    text = re.sub(r"[`*_]", "", heading.strip().lower())
    text = re.sub(r"[^\w\- ]", "", text, flags=re.UNICODE)
    return text.replace(" ", "-")


def anchors(path):
    found = set()
    in_code = False
    for line in path.read_text().splitlines():
        if line.startswith("```"):
            in_code = not in_code
        elif not in_code and line.startswith("#"):
            found.add(slug(line.lstrip("#")))
    return found


def files():
    yield ROOT / "README.md"
    yield from sorted((ROOT / "docs").rglob("*.md"))
    yield from sorted(ROOT.glob("crates/*/README.md"))
    yield from sorted(ROOT.glob("python/README.md"))
    yield from sorted(ROOT.glob("benches/README.md"))


def main():
    broken = checked = 0
    for md in files():
        text = md.read_text()
        text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)  # links in code blocks are code
        for target in LINK.findall(text):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target):
                continue  # a URL
            checked += 1
            path, _, anchor = target.partition("#")
            dest = (md.parent / path).resolve() if path else md
            where = md.relative_to(ROOT)
            if not dest.exists():
                broken += 1
                print(f"{where}: link to {target}: {path} does not exist")
            elif anchor and dest.is_file() and dest.suffix == ".md" and anchor not in anchors(dest):
                broken += 1
                print(f"{where}: link to {target}: no heading #{anchor} in {dest.relative_to(ROOT)}")
    print(f"{checked} relative links checked, {broken} broken")
    sys.exit(1 if broken else 0)


if __name__ == "__main__":
    main()
