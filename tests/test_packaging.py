"""The wheel as a user installs it: shipped configs by name and the console scripts.

Builds the wheel from a copy of the working tree (no network, no build
isolation), installs it into a temporary target and imports it from another
folder, so nothing of the checkout can stand in for what the wheel ships.
About 15 s: one build, one install, one interpreter start.
"""
import configparser
import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from thermalsynth_torch import load_config

from conftest import REPO

SCRIPTS = {
    "thermalsynth-train": "thermalsynth_torch.train:main",
    "thermalsynth-evaluate": "thermalsynth_torch.evaluate:main",
    "thermalsynth-preview": "thermalsynth_torch.preview:main",
}

# Run in the installed copy: where it was imported from, every shipped config as a dict, the entry points resolved.
PROBE = """
import importlib, json, sys
import thermalsynth_torch
from thermalsynth_torch import load_config, shipped_configs
from importlib.resources import files
scripts = json.loads(sys.argv[1])
resolved = {}
for name, target in scripts.items():
    module, attr = target.split(":")
    resolved[name] = callable(getattr(importlib.import_module(module), attr))
print(json.dumps({"package": thermalsynth_torch.__file__, "configs": str(files("thermalsynth_torch.configs")),
                  "loaded": {n: load_config(n).to_dict() for n in shipped_configs()}, "resolved": resolved}))
"""


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("src") / "tree"
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(".git", ".venv", "runs", "build", "dist", "*.egg-info",
                                                             "__pycache__", ".pytest_cache", ".hypothesis"))
    out = tmp_path_factory.mktemp("dist")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
                        "-q", "-w", str(out), str(src)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    (whl,) = out.glob("thermalsynth_torch-*.whl")
    return whl


def test_wheel_holds_every_package_file_and_config(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    files = {p.relative_to(REPO).as_posix() for p in (REPO / "thermalsynth_torch").rglob("*")
             if p.is_file() and "__pycache__" not in p.parts}
    missing = sorted(files - names)
    assert not missing, f"not in the wheel (add to [tool.setuptools] packages or package-data): {missing}"
    configs = {f"thermalsynth_torch/configs/{p.name}" for p in (REPO / "configs").glob("*.yaml")}
    assert configs and configs <= names
    # The package index page: the long description links nothing by relative path.
    (metadata,) = [n for n in names if n.endswith(".dist-info/METADATA")]
    description = zipfile.ZipFile(wheel).read(metadata).decode().split("\n\n", 1)[1]
    assert "ThermalSynthDataset" in description and not re.search(r"\]\((?!https?://)", description)


def test_installed_wheel_loads_every_shipped_config_by_name(wheel, tmp_path):
    target = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "-q", "--target",
                        str(target), str(wheel)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    (info,) = target.glob("thermalsynth_torch-*.dist-info")
    ep = configparser.ConfigParser()
    ep.read(info / "entry_points.txt")
    assert dict(ep["console_scripts"]) == SCRIPTS

    elsewhere = tmp_path / "elsewhere"  # no configs/ folder and no checkout on the path
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(target)}
    r = subprocess.run([sys.executable, "-c", PROBE, json.dumps(SCRIPTS)], cwd=elsewhere, env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.splitlines()[-1])
    assert Path(got["package"]).is_relative_to(target) and Path(got["configs"]).is_relative_to(target)
    stems = sorted(p.stem for p in (REPO / "configs").glob("*.yaml"))
    assert sorted(got["loaded"]) == stems
    for name in stems:
        assert got["loaded"][name] == load_config(REPO / "configs" / f"{name}.yaml").to_dict(), name
    assert got["resolved"] == {name: True for name in SCRIPTS}
