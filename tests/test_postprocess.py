import cv2
import numpy as np
import pytest
import torch

from thermalsynth_torch import load_config
from thermalsynth_torch.composite import screen_composite
from thermalsynth_torch.jpeg import block_support, jpeg_codec, jpeg_foreground, jpeg_kornia, jpeg_opencv
from thermalsynth_torch.postprocess import (
    BLUR_SIGMA_121,
    ForegroundPipeline,
    degrade_and_composite,
    gaussian_blur,
    hash_uniform,
    noise_lerp,
)
from thermalsynth_torch.roi import Box, align_box, mask_bbox, roi_box


def psnr(a, b):
    mse = float(((a.double() - b.double()) ** 2).mean())
    return 10 * np.log10(255.0**2 / mse)


# ---------------------------------------------------------------- Eq. 5
def test_screen_identities_and_hand_value():
    b = torch.arange(256, dtype=torch.float32)
    assert torch.equal(screen_composite(torch.zeros(256), b), b)  # F = 0 gives B exactly
    assert torch.equal(screen_composite(torch.full((256,), 255.0), b), torch.full((256,), 255.0))
    assert torch.equal(screen_composite(b, torch.zeros(256)), b)
    # 255 - (255 - 100)(255 - 60)/255 = 255 - 155 * 195 / 255
    assert screen_composite(torch.tensor(100.0), torch.tensor(60.0)).item() == pytest.approx(255 - 155 * 195 / 255)
    f, bb = torch.meshgrid(b, b, indexing="ij")
    c = screen_composite(f, bb)
    assert (c >= torch.maximum(f, bb) - 1e-4).all() and (c <= 255).all()


# ---------------------------------------------------------------- blur
def test_default_blur_is_binomial_kernel():
    x = torch.zeros(1, 1, 7, 7, dtype=torch.float64)
    x[..., 3, 3] = 16.0
    y = gaussian_blur(x, 3, BLUR_SIGMA_121)
    k = torch.tensor([1.0, 2.0, 1.0], dtype=torch.float64)
    ref = torch.outer(k, k)  # 16 * [1,2,1]^T[1,2,1] / 16
    assert torch.allclose(y[0, 0, 2:5, 2:5], ref, atol=1e-6)
    assert y.sum().item() == pytest.approx(16.0)
    # In float32 the default kernel is the binomial one exactly.
    y32 = gaussian_blur(x.float())
    assert torch.equal(y32[0, 0, 2:5, 2:5], ref.float()) and y32.sum().item() == 16.0
    assert load_config(None).postprocess.blur_sigma == BLUR_SIGMA_121
    assert torch.equal(gaussian_blur(x, 3, 0.0), x)
    with pytest.raises(ValueError, match="odd"):
        gaussian_blur(x, 4, 1.0)


def test_blur_on_tiny_regions_is_finite():
    for h, w in [(1, 1), (1, 5), (2, 2), (3, 1)]:
        x = torch.rand(1, 1, h, w) * 255
        y = gaussian_blur(x, 3, 0.85)
        assert y.shape == x.shape and torch.isfinite(y).all()


def test_power_of_two_blur_by_slices_equals_kornia_to_the_bit():
    # The default [1, 2, 1] / 4 blur is summed from shifted slices (0.1x the time on a person's ROI):
    # kornia's gaussian_blur2d (conv2d) is the reference, over ROI-like shapes, leading dims, 8-bit
    # levels with fractions, 0/1 masks and tiny crops (replicated borders).
    from kornia.filters import gaussian_blur2d

    from thermalsynth_torch import postprocess as pp

    assert pp._power_of_two_taps(3, BLUR_SIGMA_121) == (0.25, 0.5, 0.25)
    assert pp._power_of_two_taps(3, 1.3) is None and pp._power_of_two_taps(5, BLUR_SIGMA_121) is None
    g = torch.Generator().manual_seed(3)
    for case in range(300):
        h, w = (int(v) for v in torch.randint(1, 90, (2,), generator=g))
        lead = [(1, 3), (2, 3), (3,), (1, 1)][case % 4]
        x = torch.rand(*lead, h, w, generator=g) * 255.0
        if case % 3 == 1:
            x = (x > 128.0).float()  # a coverage mask
        elif case % 3 == 2:
            x = torch.floor(x) * torch.rand(1, generator=g)  # levels scaled by a contrast
        border = "reflect" if min(h, w) > 1 else "replicate"
        ref = gaussian_blur2d(x.reshape(-1, 1, h, w), (3, 3), (BLUR_SIGMA_121, BLUR_SIGMA_121),
                              border_type=border).reshape(x.shape)
        assert torch.equal(gaussian_blur(x), ref), (case, h, w)
    # other kernels and dtypes still go through kornia
    x = torch.rand(1, 1, 9, 9, generator=g)
    ref = gaussian_blur2d(x, (3, 3), (1.3, 1.3), border_type="reflect")
    assert torch.equal(gaussian_blur(x, 3, 1.3), ref)


# ---------------------------------------------------------------- noise
def test_hash_uniform_is_uniform_and_counter_based():
    yy = torch.arange(256).view(-1, 1)
    xx = torch.arange(256).view(1, -1)
    u = hash_uniform(7, torch.tensor(0), yy, xx)
    assert u.min() >= 0 and u.max() < 1
    assert abs(u.mean().item() - 0.5) < 0.01 and abs(u.var().item() - 1 / 12) < 0.005
    hist = torch.histc(u, bins=10, min=0, max=1) / u.numel()
    assert (hist - 0.1).abs().max() < 0.01
    # Neighbouring pixels are uncorrelated.
    c = np.corrcoef(u[:, :-1].flatten().numpy(), u[:, 1:].flatten().numpy())[0, 1]
    assert abs(c) < 0.02
    sub = hash_uniform(7, torch.tensor(0), yy[40:60], xx[:, 100:130])
    assert torch.equal(sub, u[40:60, 100:130])
    assert not torch.equal(hash_uniform(8, torch.tensor(0), yy, xx), u)
    assert not torch.equal(hash_uniform(7, torch.tensor(1), yy, xx), u)


def test_noise_lerp_amounts_and_person_only():
    fg = torch.full((1, 3, 16, 16), 40.0)
    mask = torch.zeros(1, 3, 16, 16)
    mask[..., 4:12, 4:12] = 1
    assert torch.equal(noise_lerp(fg, mask, 0.0, seed=1), fg)
    full = noise_lerp(fg, mask, 1.0, seed=1)
    inside = full[mask > 0]
    assert inside.min() >= 0 and inside.max() <= 255 and inside.std() > 50  # pure uniform noise
    assert torch.equal(full[mask == 0], fg[mask == 0])
    half = noise_lerp(fg, mask, 0.5, seed=1)
    assert torch.allclose(half, 0.5 * fg + 0.5 * full)  # linear interpolation
    lo = noise_lerp(fg, mask, 1.0, seed=1, low=100.0, high=110.0)[mask > 0]
    assert lo.min() >= 100 and lo.max() <= 110
    with pytest.raises(ValueError, match="amount"):
        noise_lerp(fg, mask, 1.5)


# ---------------------------------------------------------------- JPEG
def test_opencv_backend_is_libjpeg(ltd_frames):
    img = ltd_frames[1]
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 5])
    ref = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    out = jpeg_opencv(torch.from_numpy(img).float(), 5)
    assert np.array_equal(out.numpy().astype(np.uint8), ref)
    assert psnr(out, torch.from_numpy(img)) < 35  # quality 5 is visibly lossy


def test_kornia_backend_agrees_with_libjpeg_on_real_frames(ltd_frames):
    """The issue measured 38.6 dB on an LTD frame; every frame must stay above 37 dB."""
    frames = torch.from_numpy(np.stack(ltd_frames)).float()
    a = jpeg_opencv(frames, 5)
    b = jpeg_kornia(frames, 5)
    values = [psnr(a[i], b[i]) for i in range(len(frames))]
    assert min(values) > 37.0, values
    assert max(values) < 50.0, values  # and it is an approximation, not libjpeg itself


def test_every_quality_and_edge_cases_both_backends():
    rng = np.random.default_rng(0)
    img = torch.from_numpy(rng.integers(0, 256, (24, 40)).astype(np.float32))
    prev = None
    for q in range(1, 101):
        for be in ("opencv", "kornia"):
            out = jpeg_codec(img, q, be)
            assert out.shape == img.shape and torch.isfinite(out).all()
            assert out.min() >= 0 and out.max() <= 255.0001
        err = (jpeg_opencv(img, q) - img).abs().mean().item()
        if prev is not None and q % 10 == 0:
            assert err <= prev + 1.0  # higher quality does not get much worse
        prev = err if q % 10 == 0 or prev is None else prev
    assert (jpeg_opencv(img, 100) - img).abs().mean() < 2.0
    for const in (0.0, 255.0):
        c = torch.full((16, 16), const)
        for be in ("opencv", "kornia"):
            assert (jpeg_codec(c, 50, be) - const).abs().max() <= 2.0
    for shape in [(1, 1), (1, 7), (9, 3), (13, 17)]:
        x = torch.full(shape, 128.0)
        for be in ("opencv", "kornia"):
            assert jpeg_codec(x, 5, be).shape == shape
    with pytest.raises(ValueError, match="quality"):
        jpeg_codec(img, 0)
    with pytest.raises(ValueError, match="backend"):
        jpeg_codec(img, 5, "pillow")


def test_kornia_gradients_are_finite():
    x = (torch.rand(2, 3, 32, 32) * 255).requires_grad_(True)
    for q in (1, 5, 50, 100):
        y = jpeg_kornia(x, q)
        y.sum().backward()
        assert torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0
        x.grad = None


def test_black_block_is_lifted_by_the_codec_but_not_by_jpeg_foreground():
    z = torch.zeros(32, 32)
    assert jpeg_opencv(z, 5).min() > 4  # a black block decodes to ~8 at quality 5
    fg = torch.zeros(32, 32)
    fg[10:14, 10:13] = 200.0
    support = fg > 0
    for be in ("opencv", "kornia"):
        out = jpeg_foreground(fg, support, 5, be)
        keep = block_support(support)
        assert keep[8:16, 8:16].all() and not keep[:8].any() and not keep[16:].any()
        assert (out[~keep] == 0).all()  # away from the person: exactly black
        assert out[keep].max() > 50  # the person survives
    with pytest.raises(ValueError, match="grid"):
        jpeg_foreground(fg, support, 5, "opencv", origin=(3, 0))


# ---------------------------------------------------------------- ROI
def test_roi_box_alignment():
    m = torch.zeros(2, 3, 100, 90)
    m[0, 1, 20:30, 33:40] = 1
    m[1, 2, 50:52, 10:12] = 1
    assert mask_bbox(m) == Box(20, 52, 10, 40)
    b = roi_box(m, margin=4)
    assert b == Box(16, 64, 0, 48)
    assert all(v % 16 == 0 for v in (b.y0, b.x0)) and b.y1 % 16 == 0
    edge = align_box(Box(90, 100, 80, 90), (100, 90))
    assert edge == Box(80, 100, 80, 90)  # clipped to the frame, partial edge blocks kept
    assert roi_box(torch.zeros(5, 5), 2) is None


def _scene(b=2, t=3, h=96, w=128, seed=0):
    g = torch.Generator().manual_seed(seed)
    mask = torch.zeros(b, t, h, w)
    mask[0, :, 30:60, 40:52] = 1
    mask[-1, :, 5:25, 100:127] = 1  # close to the right border
    fg = (30 + 40 * torch.rand(b, t, h, w, generator=g)) * mask
    bg = torch.randint(0, 256, (b, t, h, w), generator=g).float()
    return fg, mask, bg


@pytest.mark.parametrize("backend", ["opencv", "kornia"])
def test_roi_equals_full_frame_and_leaves_background_alone(backend):
    fg, mask, bg = _scene()
    seeds = torch.tensor([11, 12])
    roi = degrade_and_composite(fg, mask, bg, seeds, use_roi=True, jpeg_backend=backend)
    full = degrade_and_composite(fg, mask, bg, seeds, use_roi=False, jpeg_backend=backend)
    assert torch.equal(roi, full)
    box = roi_box(mask, 8)
    outside = torch.ones_like(mask, dtype=torch.bool)
    outside[..., box.y0:box.y1, box.x0:box.x1] = False
    assert torch.equal(roi[outside], bg[outside])
    # Background pixels in blocks without person are untouched even inside the ROI.
    keep = block_support(gaussian_blur(fg, 3, BLUR_SIGMA_121) > 0)
    assert torch.equal(full[~keep], bg[~keep])
    assert (full[mask > 0] >= bg[mask > 0] - 1e-3).all()  # screen never darkens
    assert (full - bg).abs().sum() > 0


def test_empty_mask_skips_everything():
    fg, mask, bg = _scene()
    out = degrade_and_composite(torch.zeros_like(fg), torch.zeros_like(mask), bg)
    assert torch.equal(out, bg)


def test_pipeline_module_from_config_and_seeds():
    fg, mask, bg = _scene()
    pipe = ForegroundPipeline.from_config(load_config().postprocess)
    a = pipe(fg, mask, bg, seed=torch.tensor([1, 2]))
    assert torch.equal(a, pipe(fg, mask, bg, seed=torch.tensor([1, 2])))
    assert not torch.equal(a, pipe(fg, mask, bg, seed=torch.tensor([1, 3])))
    assert torch.equal(a[0], pipe(fg, mask, bg, seed=torch.tensor([1, 3]))[0])
    with pytest.raises(ValueError, match="one shape"):
        pipe(fg, mask[:, :2], bg)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu():
    fg, mask, bg = _scene()
    cpu = degrade_and_composite(fg, mask, bg, 3, jpeg_backend="kornia")
    gpu = degrade_and_composite(fg.cuda(), mask.cuda(), bg.cuda(), 3, jpeg_backend="kornia").cpu()
    assert (cpu - gpu).abs().max() < 0.5
