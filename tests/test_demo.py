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


def test_demo_timing_leaves_out_the_warm_up(monkeypatch):
    """A fake clock: the first call of the chain costs 100 s (one-off set-up), every later one 1 s."""
    from thermalsynth_torch import demo, load_config

    clock, calls = [0.0], []
    real = demo._shade_and_composite

    def chain(*args):
        calls.append(args[-1])
        clock[0] += 100.0 if len(calls) == 1 else 1.0
        return real(*args)

    monkeypatch.setattr(demo, "perf_counter", lambda: clock[0])
    monkeypatch.setattr(demo, "_shade_and_composite", chain)
    samples = demo.render_samples(load_config(), 2)
    assert [s["ms"] for s in samples] == [1000.0, 1000.0]
    assert calls == [0, 0, 1]  # the warm-up ran sample 0 once more, untimed
    # The warm-up does not change what is drawn: the timed sample 0 equals a fresh run.
    monkeypatch.setattr(demo, "_shade_and_composite", real)
    np.testing.assert_array_equal(demo.render_samples(load_config(), 1)[0]["warped"], samples[0]["warped"])


def test_preview_takes_shipped_config_names(tmp_path):
    def preview(*args):  # from a folder without configs/: the name must resolve to the shipped file
        return subprocess.run([sys.executable, "-m", "thermalsynth_torch.preview", *args], cwd=tmp_path,
                              capture_output=True, text=True, timeout=300)

    r = preview("--help")
    assert r.returncode == 0 and "shipped config name" in r.stdout
    r = preview("--config", "quik", "--out", "unused")
    names = ", ".join(sorted(p.stem for p in (REPO / "configs").glob("*.yaml")))
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"python -m thermalsynth_torch.preview: error: config 'quik' is not a "
                                             f"shipped config; shipped configs: {names}"]
    r = preview("--config", "quick", "--out", "pv", "-n", "2", "--start", "1")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "pv" / "preview.json").read_text())
    assert [s["index"] for s in summary] == [1, 2] and all(s["label"] in (0, 1) for s in summary)
    # A fall has visible person pixels, so a box; an empty clip has none.
    assert all(s["box"] is not None for s in summary if s["label"] == 1)
    assert all(s["box"] is None and s["lod"] is None for s in summary if s["kind"] == "empty")
    sheet = cv2.imread(str(tmp_path / "pv" / "contact_sheet.png"))
    assert sheet is not None and sheet.shape[0] >= 288 and (tmp_path / "pv" / "clip_0002.gif").is_file()
