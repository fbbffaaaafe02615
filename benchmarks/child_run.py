"""One measurement in a fresh Python process, for the benchmarks that compare
settings a process fixes once (thread pools, imports, batch sizes)."""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile


def run_child(code: str, args: list[str], what: str, env: dict[str, str] | None = None) -> dict:
    """Run ``code`` (``python -c``) with ``args`` from a temporary folder (so that
    nothing is imported from the caller's working directory by accident); its
    last line of output, read as JSON. Exits naming ``what`` with the end of
    its stderr when it fails."""
    r = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                       cwd=tempfile.gettempdir(), env=env)
    if r.returncode:
        raise SystemExit(f"{what} failed:\n{r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])
