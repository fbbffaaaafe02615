"""Detectors under mist and rain: the test clips of ``--config`` composited onto
the real frames of ``--real-dir`` (the ``still`` condition of ``evaluate.py
--real-backgrounds``) as they are, seen through mist, and with rain on the
water (``thermalsynth_torch.weather``: every clip of the set has it, drawn
from the config's ranges), and the procedural test clips with both; each
detector of ``--checkpoints`` scored on the same clips.

    python benchmarks/weather_transfer.py --checkpoints A.pt B.pt ... [--n 1000] [--config configs/quick.yaml]

Each clip set is made once (two DataLoader workers) and kept in memory, so
every detector sees the same clips. Prints a table (accuracy, sensitivity,
specificity, the no-fall clips without any hard negative called falls: the
real water's own false alarms) and writes ``--out``
(default benchmarks/results/weather_transfer.json).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from thermalsynth_torch import load_config  # noqa: E402
from thermalsynth_torch.checkpoint import load_detector  # noqa: E402
from thermalsynth_torch.config import Config, config_from_dict  # noqa: E402
from thermalsynth_torch.realeval import (  # noqa: E402
    condition_config,
    condition_report,
    meta_loader,
    scores_of_batches,
)

MIST = {"mist_probability": 1.0}
RAIN = {"rain_probability": 1.0}


def with_weather(cfg: Config, weather: dict) -> Config:
    data = cfg.to_dict()
    data["weather"] = {**data["weather"], "mist_probability": 0.0, "rain_probability": 0.0, **weather}
    return config_from_dict(data)


def clip_sets(cfg: Config, real_dir: str) -> dict[str, Config]:
    still = condition_config(cfg, real_dir, "still")
    return {"real still, clear": still, "real still, mist": with_weather(still, MIST),
            "real still, rain": with_weather(still, RAIN),
            "procedural, mist and rain": with_weather(cfg, {**MIST, **RAIN})}


def make_set(cfg: Config, n: int, workers: int) -> list[tuple]:
    """The first ``n`` test clips of ``cfg`` as the batches of realeval.meta_loader, in memory."""
    return [tuple(b) for b in meta_loader(cfg, "test", n, 32, workers)]


def summary(rep: dict) -> dict:
    m = rep["metrics"]
    none = rep["per_hard_negative"].get("none", {})
    ae = rep["per_phase"].get("after_entry", {})
    return {"accuracy": m["accuracy"], "sensitivity": m["sensitivity"], "specificity": m["specificity"],
            "no_negative_false_alarms": none.get("n_predicted_fall"), "no_negative_clips": none.get("n"),
            "after_entry_found": ae.get("accuracy")}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoints", nargs="+", required=True, type=Path)
    ap.add_argument("--config", default=str(ROOT / "configs" / "quick.yaml"))
    ap.add_argument("--real-dir", default=str(ROOT.parent / "shared" / "data" / "ltd"))
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "weather_transfer.json")
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg = load_config(args.config)
    models = {p.stem: load_detector(p, device="cpu").model for p in args.checkpoints}
    dev = torch.device("cpu")
    rows, made_s = [], {}
    for name, scfg in clip_sets(cfg, args.real_dir).items():
        t0 = time.perf_counter()
        batches = make_set(scfg, args.n, args.workers)
        made_s[name] = time.perf_counter() - t0
        for mname, model in models.items():
            rep = condition_report(scores_of_batches(model, batches, dev), 0.5)
            rows.append({"set": name, "model": mname, **summary(rep)})
            r = rows[-1]
            print(f"{name:27s} {mname:28s} acc {100 * r['accuracy']:5.1f}  sens {100 * r['sensitivity']:5.1f}  "
                  f"spec {100 * r['specificity']:5.1f}  water-only FA {r['no_negative_false_alarms']}/"
                  f"{r['no_negative_clips']}  after entry {100 * (r['after_entry_found'] or 0):5.1f}", flush=True)
        del batches
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"meta": {"command": " ".join(sys.argv), "config": args.config, "n": args.n,
                                             "seconds_to_make": made_s}, "rows": rows}, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
