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
