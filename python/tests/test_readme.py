"""Every Python code block of the README files runs as written (each in a fresh interpreter)."""

import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def blocks():
    for readme in (ROOT / "README.md", ROOT / "python" / "README.md"):
        for i, code in enumerate(BLOCK.findall(readme.read_text())):
            yield pytest.param(code, id=f"{readme.relative_to(ROOT)}#{i}")


@pytest.mark.parametrize("code", list(blocks()))
def test_the_readme_block_runs(code, tmp_path):
    pytest.importorskip("gymnasium")
    result = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "nan" not in result.stdout.lower(), result.stdout
