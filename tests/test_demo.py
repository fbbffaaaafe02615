import json
import subprocess
import sys

import cv2
import numpy as np

from conftest import LTD_DIR, REPO


def _run(*args):
    return subprocess.run([sys.executable, "-m", "thermalsynth_torch.demo", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=300)


def test_demo_writes_contact_sheet_on_default_backgrounds(tmp_path):
    r = _run("--out", str(tmp_path), "-n", "3")
    assert r.returncode == 0, r.stderr
    sheet = cv2.imread(str(tmp_path / "contact_sheet.png"))
    assert sheet is not None and sheet.shape[0] >= 3 * 288
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["n"] == 3 and summary["warped_shape"] == [3, 185, 115]
    assert summary["background"] == "procedural"


def test_demo_on_a_folder_of_real_frames(tmp_path, ltd_frames):
    r = _run("--out", str(tmp_path), "-n", "2", "--background", str(LTD_DIR))
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "summary.json").read_text())["background"] == "folder"


def test_demo_bad_input_exits_2_with_message(tmp_path):
    r = _run("--out", str(tmp_path), "postprocess.jpeg_quality=0")
    assert r.returncode == 2 and "postprocess.jpeg_quality" in r.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    r = _run("--out", str(tmp_path), "--background", str(empty))
    assert r.returncode == 2 and str(empty) in r.stderr


def test_silhouette_falls_towards_the_water():
    from thermalsynth_torch import load_config
    from thermalsynth_torch.demo import _edge_from_polygon, silhouette_frames

    cfg = load_config()
    albedo, part, mask = silhouette_frames(np.random.default_rng(0), (288, 384), 3,
                                           _edge_from_polygon(cfg.warp.polygon))
    assert albedo.shape == (3, 3, 288, 384) and mask.sum(axis=(1, 2)).min() > 20
    ys = [np.nonzero(m)[0].mean() for m in mask]
    assert ys[0] < ys[1] < ys[2]  # it drops
    assert set(np.unique(part)) <= {-1, 0, 1} and (part == 0).any()
