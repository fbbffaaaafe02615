"""Falls as a harbour watch sees them: whole synthetic falls as footage, the
detector slid over it stack by stack, its decisions read as alarms
(:mod:`thermalsynth_torch.alarms`). Prints tables and writes
benchmarks/results/fall_alarms.json.

    python benchmarks/fall_alarms.py --checkpoint runs/quick/last.pt [-n 120] [--frames 150] [--workers 2]
        [--real-backgrounds ../shared/data/ltd]

Footage. Each fall sequence is one clip of the checkpoint's config with
``clip.n_frames = --frames`` (150: 6 s at 25 FPS) and ``motion.fall_window:
full``: the whole fall from 0-0.5 s before its onset, through the flight and
the entry, to seconds afloat (the after-entry motion of the config). The
annotated fall interval is what the real annotations mark (the harbour
mannequin intervals run from the edge to seconds in the water): from the
first frame after the person's feet leave the quay (``t_leave_quay``) to the
last frame, whether or not the body still shows. Each no-fall sequence is a
clip of the same length with ``motion.fall_ratio = 0``: people on the quay,
empty water, gulls, floating objects, boats, glints (the config's mix). The
sensor model's steady drift (``sensor.drift_px``, a per-frame drift meant for
three-frame clips: 45 px over 150 frames) is off; its per-frame jitter, gain
breathing and noise stay. With ``--real-backgrounds`` the same footage is also
made over the real stills of the folder (``realeval``'s still condition: the
stills have no camera motion of their own).

Scoring. Stacks of 3 consecutive frames at stride 1, a fall where the fall
probability is >= 0.5; a stack is a fall stack when a frame of it lies in the
interval. Per rule (1 of 1, 2 of 3, 3 of 5; events at most 1 s apart are one):
the share of falls that raise an alarm and how late (from leaving the quay),
the false alarms per hour of footage outside the falls (the no-fall sequences
and the frames of the fall sequences before the fall), and beside them the
stack metrics of the same stacks (sensitivity before and after the entry,
specificity), the numbers the paper's protocol reports.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from fall_subsets import TestSplitMeta  # noqa: E402

from thermalsynth_torch.alarms import AlarmRule, SequenceDecisions, score_alarms  # noqa: E402
from thermalsynth_torch.checkpoint import config_with_overrides, load_detector  # noqa: E402
from thermalsynth_torch.distractors import KINDS as DISTRACTOR_KINDS  # noqa: E402
from thermalsynth_torch.realeval import condition_config  # noqa: E402

RULES = ((1, 1), (2, 3), (3, 5))
GAP_S = 1.0
STACK = 3


class _Footage(TestSplitMeta):
    """The test split's long clips: ``(clip, label, t_leave_quay, t_com_entry, mannequin, what)`` (event times
    in seconds from the first frame, NaN without a fall; ``what`` the motion kind and the hard negatives in
    the clip, ``"walk+gull"``)."""

    @staticmethod
    def fields(meta: dict) -> tuple:
        ev = meta["events"]
        what = [str(meta["kind"])] + [k for k in DISTRACTOR_KINDS if meta["distractors"][k]]
        if meta["n_bystanders"]:
            what.append("bystanders")
        return float(ev["t_leave_quay"]), float(ev["t_com_entry"]), bool(meta["mannequin"]), "+".join(what)


def footage_overrides(frames: int) -> list[str]:
    """The config overrides that make a test-split clip ``frames`` frames of footage (module doc)."""
    return [f"clip.n_frames={frames}", "motion.fall_window=full", "sensor.drift_px=0.0"]


def fall_interval(t_leave_s: float, fps: float, frames: int) -> tuple[int, int]:
    """The annotated interval of a fall sequence: the first frame at or after ``t_leave_s`` (seconds from the
    first frame) to the last frame, inclusive."""
    first = max(int(np.ceil(t_leave_s * fps - 1e-9)), 0)
    return min(first, frames - 1), frames - 1


def _stack_scores(model, clip: torch.Tensor) -> np.ndarray:
    """Fall probability of every 3-frame stack of one clip (T, H, W), stride 1."""
    stacks = clip.unfold(0, STACK, 1).permute(0, 3, 1, 2)  # (T - 2, 3, H, W)
    out = []
    for i in range(0, len(stacks), 64):
        out.append(torch.softmax(model(stacks[i:i + 64].float().contiguous()), 1)[:, 1].double().numpy())
    return np.concatenate(out)


def footage(model, cfg, n: int, workers: int, frames: int) -> list[dict]:
    """Per sequence: stack scores, frames, the fall interval (or None), entry frame, mannequin."""
    fps = 1.0 / cfg.motion.frame_interval_s
    loader = torch.utils.data.DataLoader(_Footage(cfg, n), batch_size=1, num_workers=workers)
    seqs = []
    with torch.inference_mode():
        for clip, y, t_leave, t_entry, mannequin, what in loader:
            interval = None
            entry = None
            if int(y[0]) == 1:
                interval = fall_interval(float(t_leave[0]), fps, frames)
                entry = int(np.ceil(float(t_entry[0]) * fps - 1e-9))
            seqs.append({"scores": _stack_scores(model, clip[0]), "interval": interval, "entry_frame": entry,
                         "mannequin": bool(mannequin[0]), "what": what[0]})
    return seqs


def report(seqs: list[dict], frames: int, fps: float) -> dict:
    """Alarm metrics per rule and the stack metrics of the same stacks."""
    starts = np.arange(frames - STACK + 1)
    out: dict = {"n_fall_sequences": sum(s["interval"] is not None for s in seqs),
                 "n_no_fall_sequences": sum(s["interval"] is None for s in seqs), "rules": {}}
    for sel_name, sel in (("all", lambda s: True), ("mannequins", lambda s: s["interval"] is None or s["mannequin"]),
                          ("people", lambda s: s["interval"] is None or not s["mannequin"])):
        chosen = [s for s in seqs if sel(s)]
        decs = [SequenceDecisions(f"s{i}", starts, s["scores"] >= 0.5, [s["interval"]] if s["interval"] else [],
                                  frames, STACK, 1) for i, s in enumerate(chosen)]
        out["rules"][sel_name] = {f"{k}/{n}": score_alarms(decs, AlarmRule(k, n, GAP_S, fps)) for k, n in RULES}
        for r in out["rules"][sel_name].values():
            r.pop("falls")  # per-fall rows: kept in the summary numbers only
    # stack metrics of the same stacks
    last = starts + STACK - 1
    before, after, neg = [], [], []
    for s in seqs:
        pred = s["scores"] >= 0.5
        if s["interval"] is None:
            neg.append(pred)
            continue
        a = s["interval"][0]
        fall = last >= a
        neg.append(pred[~fall])
        in_air = fall & (starts < s["entry_frame"])
        before.append(pred[in_air])
        after.append(pred[fall & ~in_air])
    out["false_alarms_by_content"] = _false_alarms_by_content(seqs, starts, frames, fps)
    cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0, bool)  # noqa: E731
    b, af, ng = cat(before), cat(after), cat(neg)
    out["stacks"] = {"sensitivity_before_entry": float(b.mean()) if len(b) else None, "n_before_entry": int(len(b)),
                     "sensitivity_after_entry": float(af.mean()) if len(af) else None, "n_after_entry": int(len(af)),
                     "specificity": float(1.0 - ng.mean()) if len(ng) else None, "n_no_fall": int(len(ng))}
    return out


def _false_alarms_by_content(seqs: list[dict], starts: np.ndarray, frames: int, fps: float) -> dict:
    """No-fall sequences by what is in them (each motion kind; each hard negative, alone or not): how many,
    and the false-alarm events they raised under each rule."""
    out: dict = {}
    for s in seqs:
        if s["interval"] is not None:
            continue
        kind, *negs = s["what"].split("+")
        dec = SequenceDecisions("s", starts, s["scores"] >= 0.5, [], frames, STACK, 1)
        fa = {f"{k}/{n}": score_alarms([dec], AlarmRule(k, n, GAP_S, fps))["n_false_alarms"] for k, n in RULES}
        for key in [f"kind:{kind}", *(f"with:{g}" for g in negs or ["nothing"])]:
            row = out.setdefault(key, {"n_sequences": 0, **{r: 0 for r in fa}, **{f"sequences_alarmed_{r}": 0
                                                                                for r in fa}})
            row["n_sequences"] += 1
            for r, v in fa.items():
                row[r] += v
                row[f"sequences_alarmed_{r}"] += int(v > 0)
    return dict(sorted(out.items()))


def _print(name: str, rep: dict) -> None:
    st = rep["stacks"]
    f3 = lambda v: "-" if v is None else f"{v:.3f}"  # noqa: E731
    print(f"\n{name}: {rep['n_fall_sequences']} falls, {rep['n_no_fall_sequences']} no-fall sequences; stacks: "
          f"sensitivity {f3(st['sensitivity_before_entry'])} before entry ({st['n_before_entry']}), "
          f"{f3(st['sensitivity_after_entry'])} after ({st['n_after_entry']}), specificity {f3(st['specificity'])} "
          f"({st['n_no_fall']})")
    print("falls | rule | alarmed | median / max delay | false alarms | per hour outside falls")
    for sel, rules in rep["rules"].items():
        for rule, r in rules.items():
            d = r["delay_s"]
            fa = r["false_alarms_per_hour"]
            print(f"{sel} | {rule} | {r['n_detected']} / {r['n_falls']} | "
                  + (f"{d['median']:.2f} / {d['max']:.2f} s" if d else "-") + f" | {r['n_false_alarms']} | "
                  + ("-" if fa is None else f"{fa:.0f}"))
    print("no-fall sequences with | n | false alarms 1/1, 2/3, 3/5 | sequences alarmed at 3/5")
    for key, row in rep["false_alarms_by_content"].items():
        print(f"{key} | {row['n_sequences']} | " + ", ".join(str(row[f"{k}/{n}"]) for k, n in RULES)
              + f" | {row['sequences_alarmed_3/5']}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("-n", type=int, default=120, help="fall sequences (default 120)")
    ap.add_argument("--no-fall", type=int, default=None, metavar="N", help="no-fall sequences (default: -n)")
    ap.add_argument("--real-only", action="store_true", help="only the footage over --real-backgrounds")
    ap.add_argument("overrides", nargs="*", metavar="section.key=value",
                    help="config overrides for all footage (e.g. distractors.glint_probability=0.0)")
    ap.add_argument("--frames", type=int, default=150, help="frames per sequence (default 150: 6 s at 25 FPS)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--real-backgrounds", default=None, metavar="DIR", help="also over the stills of DIR")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "fall_alarms.json"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    ck = load_detector(args.checkpoint, device="cpu")
    long = [*footage_overrides(args.frames), *args.overrides]
    n_no_fall = args.n if args.no_fall is None else args.no_fall
    if args.real_only and not args.real_backgrounds:
        ap.error("--real-only needs --real-backgrounds DIR")
    bases = {} if args.real_only else {"procedural": ck.config}
    if args.real_backgrounds:
        bases["real_stills"] = condition_config(ck.config, args.real_backgrounds, "still")
    fps = 1.0 / ck.config.motion.frame_interval_s
    result = {"meta": {"checkpoint": args.checkpoint, "n": args.n, "n_no_fall": n_no_fall, "frames": args.frames,
                       "fps": fps,
                       "threshold": 0.5, "gap_s": GAP_S, "overrides": long}, "backgrounds": {}}
    for name, base in bases.items():
        t0 = time.perf_counter()
        seqs = []
        for ratio, count in (("1.0", args.n), ("0.0", n_no_fall)):
            if count:
                cfg = config_with_overrides(base.to_dict(), [*long, f"motion.fall_ratio={ratio}"])
                seqs += footage(ck.model, cfg, count, args.workers, args.frames)
        rep = report(seqs, args.frames, fps)
        rep["seconds"] = time.perf_counter() - t0
        result["backgrounds"][name] = rep
        _print(name, rep)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1))
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
