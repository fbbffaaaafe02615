from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

LTD_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "ltd"
REPO = Path(__file__).resolve().parents[1]


def sample_clips(ds, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Samples 0..n-1 of ``ds`` with one torch thread: clips float32
    (n, T, H, W) in [0, 1] and labels int64 (n,)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        got = [ds.sample(i)[:2] for i in range(n)]
    finally:
        torch.set_num_threads(threads)
    return np.stack([c.numpy() for c, _ in got]), np.array([int(y) for _, y in got], np.int64)


def split_clips(cfg, splits, n: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`sample_clips` of the first ``n`` samples of each split in
    ``splits`` (names of ``dataset.SPLITS``), concatenated in that order."""
    from thermalsynth_torch.dataset import ThermalSynthDataset

    clips, labels = zip(*(sample_clips(ThermalSynthDataset(cfg, split=s, num_samples=n), n) for s in splits),
                        strict=True)
    return np.concatenate(clips), np.concatenate(labels)


REFERENCE_MEAN_LEVELS = 1.0
REFERENCE_P99_LEVELS = 4.0
"""How far a sample may stray from its recorded reference, 8-bit levels (mean
and 99th percentile of |difference| per clip). The last bits of a clip depend
on the CPU's SIMD paths and on the numpy / OpenCV build (OpenCV 4.14 against
5.1 on one machine: mean 0.03-0.25, 99th percentile 0.2-1.3 levels, JPEG
blocks flipping a level); a changed draw (another background, person or
noise) moves a clip by tens of levels."""


def reference_mismatches(clips: np.ndarray, labels: np.ndarray, ref_path: Path) -> list[str]:
    """What differs between ``clips`` / ``labels`` (:func:`sample_clips`) and
    the reference recorded by tests/record_reference.py at ``ref_path``
    (clips as rounded 8-bit levels, which adds at most half a level): a line per label
    that differs or clip beyond :data:`REFERENCE_MEAN_LEVELS` /
    :data:`REFERENCE_P99_LEVELS`; empty when they match."""
    ref = np.load(ref_path)
    want = ref["clips"].astype(np.float64) / 255.0
    if want.shape != clips.shape:
        return [f"{ref_path.name}: reference shape {want.shape}, got {clips.shape}"]
    bad = [f"sample {i}: label {int(a)}, reference {int(b)}"
           for i, (a, b) in enumerate(zip(labels, ref["labels"], strict=True)) if a != b]
    for i, (c, w) in enumerate(zip(clips, want, strict=True)):
        d = np.abs(c.astype(np.float64) - w) * 255.0
        mean, p99 = float(d.mean()), float(np.percentile(d, 99))
        if mean > REFERENCE_MEAN_LEVELS or p99 > REFERENCE_P99_LEVELS:
            bad.append(f"sample {i}: mean |difference| {mean:.2f} levels, 99th percentile {p99:.2f}")
    return bad


@pytest.fixture(scope="session")
def ltd_frames() -> list[np.ndarray]:
    """The real LTD frames of ../shared/data/ltd (skipped where absent)."""
    paths = sorted(LTD_DIR.glob("*.jpg"))
    if not paths:
        pytest.skip(f"real LTD frames not found in {LTD_DIR}")
    return [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in paths]


def water_pixels(st, drop_m: float = 2.5, dilate_px: int = 3) -> np.ndarray:
    """bool (H, W): pixels whose ray meets the water plane Z = -drop_m beyond the
    quay edge (the water plane sampled densely and splatted through the camera),
    dilated by ``dilate_px`` (blur and smear margins)."""
    cam = st.scene.camera
    h, w = st.scene.frame_size
    x, y = np.meshgrid(np.linspace(-60.0, -0.5, 600), np.linspace(-20.0, 120.0, 1400))
    uv, z = cam.project(np.stack([x.ravel(), y.ravel(), np.full(x.size, -drop_m)], 1))
    ok = (z > 0) & np.isfinite(uv).all(1)
    uv = np.round(uv[ok]).astype(int)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    m = np.zeros((h, w), np.uint8)
    m[uv[inside, 1], uv[inside, 0]] = 1
    m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
    k = 2 * dilate_px + 1
    return cv2.dilate(m, np.ones((k, k), np.uint8)) > 0
