"""Compare procedural harbour frames with the four real LTD frames.

Statistics (all in 8-bit levels unless noted), computed the same way for real
and procedural frames, with the same region masks
(:func:`thermalsynth_torch.backgrounds.procedural.harbour_masks`):

* grey-level histogram of the whole frame: mean, std, percentiles, and the
  earth mover's (1-D Wasserstein) distance between histograms, levels;
* region means and the water-vs-quay contrast ``mean(quay) - mean(water)``;
* the radially averaged power spectrum of the high-pass residual
  (``frame - GaussianBlur(frame, sigma=2 px)``) in a water patch and a quay
  patch: the noise/texture spectrum, compared in dB.

Usage::

    python benchmarks/procedural_vs_ltd.py [--clips 256] [--seed 0] [--ltd DIR]

Prints a table, writes ``docs/procedural_vs_ltd.json`` and the figures
``docs/img/procedural_vs_ltd.png`` (real frames top row, procedural bottom row)
and ``docs/img/procedural_stats.png`` (histograms and spectra).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from thermalsynth_torch.backgrounds.procedural import ProceduralHarbourSource, harbour_masks  # noqa: E402

DEFAULT_LTD = ROOT.parent / "shared" / "data" / "ltd"
# (x0, y0, x1, y1) px in 384x288: open water near the camera, and the flattest
# asphalt of all four real frames (right of the pole, clear of the wires and of
# the pedestrians of the day frame), so that its residual is the noise floor.
WATER_PATCH = (4, 210, 52, 258)
QUAY_PATCH = (208, 246, 240, 278)
PERCENTILES = (1, 5, 25, 50, 75, 95, 99)


def load_real(folder: Path) -> tuple[list[str], np.ndarray]:
    """The real LTD frames of ``folder`` as uint8 ``(N, 288, 384)``."""
    paths = sorted(folder.glob("*.jpg"))
    if not paths:
        raise FileNotFoundError(f"no LTD frames (*.jpg) in {folder}")
    frames = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in paths]
    return [p.stem for p in paths], np.stack(frames)


def histogram(frame: np.ndarray) -> np.ndarray:
    """Normalised 256-bin grey-level histogram (sums to 1)."""
    h = np.bincount(frame.ravel(), minlength=256).astype(np.float64)
    return h / h.sum()


def emd(h1: np.ndarray, h2: np.ndarray) -> float:
    """Earth mover's distance between two 256-bin histograms, in levels
    (the 1-D Wasserstein-1 distance: area between the two CDFs)."""
    return float(np.abs(np.cumsum(h1) - np.cumsum(h2)).sum())


def highpass(frame: np.ndarray) -> np.ndarray:
    """Residual after a sigma = 2 px Gaussian low-pass, float32 levels."""
    f = frame.astype(np.float32)
    return f - cv2.GaussianBlur(f, (0, 0), 2.0)


def radial_spectrum(patch: np.ndarray) -> np.ndarray:
    """Radially averaged power spectrum (levels^2 per frequency bin) of a
    square patch, Hann-windowed; bin r is |f| = r / n cycles/px, r = 1..n/2-1."""
    n = patch.shape[0]
    p = patch - patch.mean()
    win = np.outer(np.hanning(n), np.hanning(n))
    power = np.abs(np.fft.fftshift(np.fft.fft2(p * win))) ** 2 / (win**2).sum()
    yy, xx = np.mgrid[:n, :n] - n // 2
    r = np.hypot(yy, xx).round().astype(int)
    spec = np.bincount(r.ravel(), power.ravel()) / np.maximum(np.bincount(r.ravel()), 1)
    return spec[1 : n // 2]


def crop(a: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    x0, y0, x1, y1 = box
    return a[y0:y1, x0:x1]


def frame_stats(frame: np.ndarray, masks: dict[str, np.ndarray]) -> dict:
    """Every per-frame statistic of the comparison."""
    f = frame.astype(np.float64)
    hp = highpass(frame)
    water, quay = f[masks["water"]], f[masks["quay"]]
    pct = np.percentile(f, PERCENTILES)
    return {
        "mean": float(f.mean()),
        "std": float(f.std()),
        **{f"p{q}": float(v) for q, v in zip(PERCENTILES, pct, strict=True)},
        "water_mean": float(water.mean()),
        "quay_mean": float(quay.mean()),
        "far_mean": float(f[masks["far"]].mean()),
        "contrast_quay_minus_water": float(quay.mean() - water.mean()),
        "water_std": float(water.std()),
        "water_hp_std": float(crop(hp, WATER_PATCH).std()),
        "quay_hp_std": float(crop(hp, QUAY_PATCH).std()),
        "_hist": histogram(frame),
        "_spec_water": radial_spectrum(crop(hp, WATER_PATCH)),
        "_spec_quay": radial_spectrum(crop(hp, QUAY_PATCH)),
    }


def summarise(values: list[float]) -> dict:
    v = np.asarray(values, np.float64)
    return {
        "mean": float(v.mean()),
        "min": float(v.min()),
        "p10": float(np.percentile(v, 10)),
        "median": float(np.median(v)),
        "p90": float(np.percentile(v, 90)),
        "max": float(v.max()),
    }


def spectrum_db_distance(s_real: np.ndarray, s_proc: np.ndarray) -> float:
    """Mean absolute difference of two log spectra over all frequency bins, dB."""
    return float(np.mean(np.abs(10.0 * np.log10(s_real + 1e-6) - 10.0 * np.log10(s_proc + 1e-6))))


def compare(real: np.ndarray, proc: np.ndarray) -> dict:
    """All statistics of ``real`` (N, H, W) and ``proc`` (M, H, W) frames."""
    masks = harbour_masks(frame_size=real.shape[1:])
    rs = [frame_stats(f, masks) for f in real]
    ps = [frame_stats(f, masks) for f in proc]
    keys = [k for k in rs[0] if not k.startswith("_")]
    h_real = np.mean([s["_hist"] for s in rs], 0)
    h_proc = np.mean([s["_hist"] for s in ps], 0)
    real_pairs = [emd(a["_hist"], b["_hist"]) for i, a in enumerate(rs) for b in rs[i + 1 :]]
    spec = {}
    for region in ("water", "quay"):
        # Medians on both sides: the per-frequency centre of each set, robust
        # to the one or two choppy frames that dominate a mean.
        sr = np.median([s[f"_spec_{region}"] for s in rs], 0)
        sp = np.median([s[f"_spec_{region}"] for s in ps], 0)
        spec[region] = {
            "freq_cycles_per_px": (np.arange(1, len(sr) + 1) / (2 * (len(sr) + 1))).tolist(),
            "real_median": sr.tolist(),
            "procedural_median": sp.tolist(),
            "mean_abs_db_difference": spectrum_db_distance(sr, sp),
        }
    return {
        "n_real": len(rs),
        "n_procedural": len(ps),
        "stats": {k: {"real": [s[k] for s in rs], "real_summary": summarise([s[k] for s in rs]),
                      "procedural_summary": summarise([s[k] for s in ps])} for k in keys},
        "histogram": {
            "real_pooled": h_real.tolist(),
            "procedural_pooled": h_proc.tolist(),
            "emd_pooled_levels": emd(h_real, h_proc),
            "emd_real_to_pooled_procedural_levels": [emd(s["_hist"], h_proc) for s in rs],
            "emd_real_pairs_levels": real_pairs,
            "emd_procedural_to_pooled_real_median_levels": float(np.median([emd(s["_hist"], h_real) for s in ps])),
        },
        "spectra": spec,
        "_proc_hists": [s["_hist"] for s in ps[:40]],
    }


def print_table(res: dict) -> str:
    rows = [("statistic (8-bit levels)", "real mean [min..max]", "procedural mean [p10..p90]")]
    for k, v in res["stats"].items():
        r, p = v["real_summary"], v["procedural_summary"]
        rows.append((k, f"{r['mean']:7.1f} [{r['min']:6.1f}..{r['max']:6.1f}]",
                     f"{p['mean']:7.1f} [{p['p10']:6.1f}..{p['p90']:6.1f}]"))
    h = res["histogram"]
    rows.append(("histogram EMD, levels", f"{np.mean(h['emd_real_pairs_levels']):7.1f} real vs real",
                 f"{h['emd_pooled_levels']:7.1f} pooled vs pooled real"))
    for region, s in res["spectra"].items():
        rows.append((f"{region} residual spectrum, dB", "median spectrum",
                     f"{s['mean_abs_db_difference']:7.1f} mean abs diff, medians"))
    w = [max(len(r[i]) for r in rows) for i in range(3)]
    lines = ["| " + " | ".join(r[i].ljust(w[i]) for i in range(3)) + " |" for r in rows]
    lines.insert(1, "|" + "|".join("-" * (w[i] + 2) for i in range(3)) + "|")
    text = "\n".join(lines)
    print(text)
    return text


def side_by_side(real: np.ndarray, proc: np.ndarray, names: list[str], path: Path) -> None:
    """Real frames on the top row, procedural frames on the bottom row."""
    def label(img: np.ndarray, text: str) -> np.ndarray:
        c = img.copy()  # stays single-channel: a third of the PNG size
        cv2.rectangle(c, (0, c.shape[0] - 16), (c.shape[1], c.shape[0]), 0, -1)
        cv2.putText(c, text, (4, c.shape[0] - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, 255, 1, cv2.LINE_AA)
        return c

    top = np.concatenate([label(f, f"real {n}") for f, n in zip(real, names, strict=True)], 1)
    bottom = np.concatenate([label(f, f"procedural #{i}") for i, f in enumerate(proc)], 1)
    gap = np.full((4, top.shape[1]), 255, np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.concatenate([top, gap, bottom], 0), [cv2.IMWRITE_PNG_COMPRESSION, 9])


def stats_figure(res: dict, path: Path) -> None:
    """Histograms (pooled and per frame) and the water/quay residual spectra."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    lv = np.arange(256)
    for h in res["_proc_hists"]:
        ax[0].plot(lv, np.convolve(h, np.ones(5) / 5, "same"), color="tab:orange", alpha=0.12, lw=0.8)
    for h in res["_real_hists"]:
        ax[0].plot(lv, np.convolve(h, np.ones(5) / 5, "same"), color="tab:blue", alpha=0.35, lw=0.8)
    ax[0].plot(lv, np.convolve(res["histogram"]["real_pooled"], np.ones(5) / 5, "same"), color="tab:blue", lw=2,
               label="real (4 frames, pooled)")
    ax[0].plot(lv, np.convolve(res["histogram"]["procedural_pooled"], np.ones(5) / 5, "same"), color="tab:orange", lw=2,
               label=f"procedural ({res['n_procedural']} frames, pooled)")
    ax[0].set(title=f"grey-level histogram (EMD {res['histogram']['emd_pooled_levels']:.1f} levels)",
              xlabel="8-bit level", ylabel="fraction")
    ax[0].legend(fontsize=8)
    for i, region in enumerate(("water", "quay")):
        s = res["spectra"][region]
        f = s["freq_cycles_per_px"]
        for spec in res[f"_real_spec_{region}"]:
            ax[i + 1].semilogy(f, spec, color="tab:blue", alpha=0.35, lw=0.8)
        ax[i + 1].semilogy(f, s["real_median"], color="tab:blue", lw=2, label="real median")
        ax[i + 1].fill_between(f, res[f"_proc_spec_{region}_p10"], res[f"_proc_spec_{region}_p90"],
                               color="tab:orange", alpha=0.25, label="procedural p10..p90")
        ax[i + 1].semilogy(f, s["procedural_median"], color="tab:orange", lw=2, label="procedural median")
        ax[i + 1].set(title=f"{region} patch: high-pass residual spectrum ({s['mean_abs_db_difference']:.1f} dB)",
                      xlabel="spatial frequency (cycles/px)", ylabel="power (levels^2)")
        ax[i + 1].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clips", type=int, default=256, help="procedural clips to draw (3 frames each)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ltd", type=Path, default=DEFAULT_LTD, help="folder of the real LTD frames (*.jpg)")
    ap.add_argument("--json", type=Path, default=ROOT / "docs" / "procedural_vs_ltd.json")
    ap.add_argument("--img-dir", type=Path, default=ROOT / "docs" / "img")
    ap.add_argument("--no-figures", action="store_true")
    args = ap.parse_args(argv)

    names, real = load_real(args.ltd)
    src = ProceduralHarbourSource(n_clips=args.clips, frame_size=real.shape[1:], seed=args.seed, n_frames=3)
    src.clip(0)  # warm the layout cache before timing
    t0 = time.perf_counter()
    clips = [src.clip(i) for i in range(len(src))]
    ms_per_clip = 1000.0 * (time.perf_counter() - t0) / len(src)
    proc = np.concatenate([c.frames for c in clips])
    res = compare(real, proc)
    masks = harbour_masks(frame_size=real.shape[1:])
    rs = [frame_stats(f, masks) for f in real]
    ps = [frame_stats(f, masks) for f in proc]
    res["real_names"] = names
    res["_real_hists"] = [s["_hist"] for s in rs]
    for region in ("water", "quay"):
        res[f"_real_spec_{region}"] = [s[f"_spec_{region}"] for s in rs]
        arr = np.array([s[f"_spec_{region}"] for s in ps])
        res[f"_proc_spec_{region}_p10"] = np.percentile(arr, 10, 0)
        res[f"_proc_spec_{region}_p90"] = np.percentile(arr, 90, 0)
    res["ms_per_3_frame_clip"] = ms_per_clip
    res["seed"] = args.seed
    table = print_table(res)
    print(f"\n{len(src)} procedural clips, {ms_per_clip:.1f} ms per 3-frame clip")
    out = {k: v for k, v in res.items() if not k.startswith("_")}
    out["table_markdown"] = table
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=1))
    if not args.no_figures:
        # Bottom row: the first four clips, not hand-picked ones.
        side_by_side(real, np.stack([c.frames[0] for c in clips[:4]]), names, args.img_dir / "procedural_vs_ltd.png")
        stats_figure(res, args.img_dir / "procedural_stats.png")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
