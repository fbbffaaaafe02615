"""The tree stays clean under the ruff configuration of pyproject.toml."""
import shutil
import subprocess
import sys

import pytest

from conftest import REPO


def test_ruff_clean():
    exe = shutil.which("ruff") or str(REPO / ".venv" / "bin" / "ruff")
    try:
        out = subprocess.run([exe, "check", "--no-cache", str(REPO)], capture_output=True, text=True, timeout=120)
    except FileNotFoundError:
        out = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", str(REPO)], capture_output=True,
                             text=True, timeout=120)
    if out.returncode != 0 and "No module named ruff" in out.stderr:
        pytest.fail("ruff is not installed: pip install -e '.[test]'")
    assert out.returncode == 0, out.stdout[-3000:]
