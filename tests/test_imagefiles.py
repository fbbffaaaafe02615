"""The one rule for folders of frames: which files, in which order, how a frame
is decoded (thermalsynth_torch.imagefiles), and that every reader follows it."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from thermalsynth_torch.backgrounds.folder import ImageFolderSource
from thermalsynth_torch.backgrounds.median import read_frame_folder
from thermalsynth_torch.imagefiles import (
    IMAGE_EXTENSIONS,
    ImageFileError,
    list_images,
    natural_key,
    read_grey,
    read_image,
)
from thermalsynth_torch.realdata import DataError, FrameGeometry, SequencesFolder

LOSSY = {".jpg", ".jpeg", ".webp"}


def _write(path, img) -> None:
    ext = path.suffix.lower()
    params = [cv2.IMWRITE_WEBP_QUALITY, 101] if ext == ".webp" else []  # > 100: lossless
    if ext == ".ppm" and img.ndim == 2:  # PPM is colour only: grey stored as RGB
        img = cv2.merge([img, img, img])
    assert cv2.imwrite(str(path), img, params), f"this OpenCV build cannot write {path.suffix}"


def test_natural_order():
    names = ["img_10.png", "img_2.png", "IMG_3.png", "img_1.png", "img_02.png", "a.png", "10.png"]
    assert sorted(names, key=natural_key) == [
        "10.png", "a.png", "img_1.png", "img_02.png", "img_2.png", "IMG_3.png", "img_10.png"]
    assert natural_key("img_2") < natural_key("img_10")
    # Ties of the number (02 / 2) break by the name, not by the file system's order.
    assert sorted(["f2", "f02"], key=natural_key) == sorted(["f02", "f2"], key=natural_key) == ["f02", "f2"]


@pytest.mark.parametrize("ext", IMAGE_EXTENSIONS)
@pytest.mark.parametrize("upper", [False, True])
def test_every_extension_is_listed_and_read(ext, upper, tmp_path):
    rng = np.random.default_rng(len(ext))
    grey = (64 + rng.integers(0, 128, (12, 16))).astype(np.uint8)
    path = tmp_path / f"frame_1{ext.upper() if upper else ext}"
    _write(path, grey)
    assert list_images(tmp_path) == [path]
    frame = read_grey(path)
    assert frame.dtype == np.uint8 and frame.shape == (12, 16)
    if ext in LOSSY:
        assert np.abs(frame.astype(int) - grey).mean() < 8
    else:
        np.testing.assert_array_equal(frame, grey)


def test_listing_skips_other_files_hidden_files_and_folders(tmp_path):
    for name in ("f_10.PNG", "f_2.jpg", "f_1.tif"):
        _write(tmp_path / name, np.zeros((4, 4), np.uint8))
    (tmp_path / ".f_0.png").write_bytes(b"x")  # e.g. a macOS ._ companion file
    (tmp_path / "notes.txt").write_text("x")
    (tmp_path / "clip.mp4").write_bytes(b"x")
    (tmp_path / "sub.png").mkdir()
    assert [p.name for p in list_images(tmp_path)] == ["f_1.tif", "f_2.jpg", "f_10.PNG"]


def test_rgb_becomes_601_luma_and_bad_images_name_the_file(tmp_path):
    bgr = np.random.default_rng(3).integers(0, 256, (5, 6, 3), dtype=np.uint8)
    _write(tmp_path / "c.png", bgr)
    arr, mode = read_image(tmp_path / "c.png")
    assert mode == "RGB"
    np.testing.assert_array_equal(arr, bgr[:, :, ::-1])
    b, g, r = bgr.astype(np.float64).transpose(2, 0, 1)
    assert np.abs(read_grey(tmp_path / "c.png") - (0.299 * r + 0.587 * g + 0.114 * b)).max() <= 0.51
    grey3 = np.repeat(np.arange(30, dtype=np.uint8).reshape(5, 6, 1), 3, axis=2)
    _write(tmp_path / "g3.png", grey3)
    np.testing.assert_array_equal(read_grey(tmp_path / "g3.png"), grey3[:, :, 0])  # grey as RGB: exact

    _write(tmp_path / "deep.png", np.full((4, 4), 1000, np.uint16))
    _write(tmp_path / "rgba.png", np.zeros((4, 4, 4), np.uint8))
    (tmp_path / "junk.png").write_bytes(b"junk")
    ok, buf = cv2.imencode(".jpg", bgr)
    (tmp_path / "trunc.jpg").write_bytes(buf.tobytes()[: len(buf) // 2])
    for name, what in (("deep.png", "16-bit"), ("rgba.png", "RGBA"), ("junk.png", "not a readable image"),
                       ("trunc.jpg", "cannot decode"), ("missing.png", "no such file")):
        with pytest.raises(ImageFileError, match=what) as info:
            read_grey(tmp_path / name)
        assert str(info.value).startswith(str(tmp_path / name))


def test_background_and_real_data_readers_see_the_same_frames(tmp_path):
    """One folder of mixed extensions and cases: the background folder source,
    the LTD frame-folder reader and the real-data sequences reader agree on the
    files, their order and their levels."""
    seq = tmp_path / "seq"
    seq.mkdir()
    names = ["f_1.png", "f_2.BMP", "f_10.tiff", "f_11.pgm", "f_20.webp"]
    for k, name in enumerate(names):
        _write(seq / name, np.full((115, 185), 20 * k + 5, np.uint8))
    (tmp_path / "labels.csv").write_text("sequence,start,end\n")
    expected = [20 * k + 5 for k in range(len(names))]

    assert [int(f[0, 0]) for f in read_frame_folder(seq)] == expected
    source = ImageFolderSource(seq, n_frames=1)
    assert [int(source.clip(i).frames[0, 0, 0]) for i in range(len(source))] == expected

    geometry = FrameGeometry((288, 384), (115, 185), np.eye(3))
    real = SequencesFolder(tmp_path, geometry, n_frames=1)
    assert [p.name for p in real.sequences["seq"].frames] == names
    assert [round(float(s.clip[0, 0, 0]) * 255) for s in real] == expected


def test_real_data_reports_an_unreadable_frame_as_data_error(tmp_path):
    seq = tmp_path / "seq"
    seq.mkdir()
    _write(seq / "f_1.png", np.zeros((115, 185), np.uint8))
    (seq / "f_2.png").write_bytes(b"junk")
    (tmp_path / "labels.csv").write_text("sequence,start,end\n")
    folder = SequencesFolder(tmp_path, FrameGeometry((288, 384), (115, 185), np.eye(3)), n_frames=1)
    with pytest.raises(DataError, match=r"f_2\.png: not a readable image"):
        list(folder)
