from pathlib import Path

import cv2
import numpy as np
import pytest

LTD_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "ltd"
REPO = Path(__file__).resolve().parents[1]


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
