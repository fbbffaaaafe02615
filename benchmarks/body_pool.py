"""What a body pool (``people.body_pool``) saves and what it costs in diversity.

Speed: pool off and each pool size render the same ``-n`` indices of one
config in one process (one torch thread, background caches warm), the
variants interleaved clip by clip (order rotated), each with its own worker
state and its own anny rest-body caches (swapped in per clip, as separate
workers would have). The pools are filled first (every slot of the timed
generation measured and built at the four LODs ``choose_lod`` picks), so the
timed clips show the steady state; the generation's one-off cost is reported
apart, as an upper bound per clip (every slot used at every LOD) over
``people.body_pool_refresh`` clips.

Diversity, over ``--clips`` (10,000) clips, without rendering: distinct
bodies (analytic: ``P (1 - (1 - 1/P)^m)`` per generation of ``m`` body
draws, and counted from drawn slot choices, with the bodies per clip drawn
from those seen in the timed run); the main person's height (metres,
measured), weight, muscle and age (years) quantiles, pooled vs not pooled,
with the two-sample KS statistic (and its 5 % critical value for the sample
sizes). Slot choices and the unpooled phenotypes come from generators of
their own (``[seed, tag, index]``): statistically the draws the samples make.

    python benchmarks/body_pool.py [-n 150] [--pools 32 128] [--refresh 2000] [--clips 10000] [overrides ...]

Writes benchmarks/results/body_pool.json.
"""
from __future__ import annotations

import argparse
import collections
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from dataset_throughput import warm_backgrounds  # noqa: E402

from thermalsynth_torch import load_config, people  # noqa: E402
from thermalsynth_torch import sample as sample_mod  # noqa: E402
from thermalsynth_torch.body_pool import slot_phenotype  # noqa: E402
from thermalsynth_torch.dataset import ThermalSynthDataset  # noqa: E402

LODS = ("default", "notoes_collapse10pc", "notoes_collapse5pc", "notoes_collapse3pc")
QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)
FIELDS = ("height_m", "weight", "muscle", "age_years")


class Counters:
    """Rest-body builds, cache hits, height measurements and body draws, counted by wrapping anny's wrapper."""

    def __init__(self) -> None:
        self.n = collections.Counter()
        lod_cls = people._LodModel
        build, rest_body, height = lod_cls._build_rest, lod_cls.rest_body, lod_cls.rest_height
        draw = sample_mod.draw_phenotype
        c = self.n

        def _build(model, phen):
            c["builds"] += 1
            c[f"builds {model.lod}"] += 1
            return build(model, phen)

        def _rest(model, phen):
            c["rest_calls"] += 1
            return rest_body(model, phen)

        def _height(model, phen):
            c["measures"] += 1
            return height(model, phen)

        def _draw(*a, **k):
            c["bodies"] += 1
            return draw(*a, **k)

        lod_cls._build_rest, lod_cls.rest_body, lod_cls.rest_height = _build, _rest, _height
        sample_mod.draw_phenotype = _draw


def swap_caches(store: dict) -> None:
    """Point every loaded LOD model at this variant's own rest-body caches."""
    for key, model in people._MODELS.items():
        model._rest_cache = store.setdefault(key, collections.OrderedDict())


def ks_statistic(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sample Kolmogorov-Smirnov statistic: the largest gap between the empirical CDFs."""
    a, b = np.sort(a), np.sort(b)
    x = np.concatenate([a, b])
    return float(np.max(np.abs(np.searchsorted(a, x, "right") / a.size - np.searchsorted(b, x, "right") / b.size)))


def fields_of(phen: people.Phenotype) -> dict[str, float]:
    return {"height_m": phen.height_m, "weight": phen.weight, "muscle": phen.muscle, "age_years": phen.age_years}


def timing(args, base_cfg_overrides):
    counters = Counters()
    variants = [("off", 0)] + [(f"pool {p}", p) for p in args.pools]
    runs = {}
    for name, size in variants:
        ov = [*base_cfg_overrides, f"people.body_pool={size}", f"people.body_pool_refresh={args.refresh}"]
        ds = ThermalSynthDataset(load_config(args.config, ov), num_samples=args.n, return_meta=True)
        runs[name] = {"ds": ds, "caches": {}, "ms": [], "n": collections.Counter(), "size": size,
                     "per_clip_bodies": []}
    start = args.refresh // 4  # timed indices inside one generation
    for lod in LODS:  # every LOD model exists before the caches are swapped, so each variant's stay its own
        people._lod_model(lod, "cpu")
    gen_cost = {}
    shared_bg = None
    for name, run in runs.items():
        swap_caches(run["caches"])
        ds = run["ds"]
        for i in range(3):
            ds.sample(10**7 + i)  # loads the LODs, the GL context
        if shared_bg is None:  # the variants differ in bodies only: one warm background cache serves all
            warm_backgrounds(ds)
            shared_bg = ds._worker().bg_cache
        ds._worker().bg_cache = shared_bg
        swap_caches(run["caches"])
        if run["size"]:
            # Fill the timed generation: every slot measured and built at each LOD (timed, for the one-off cost).
            pool, body = ds._worker().pool(ds.config), ds._worker().body
            t0 = time.perf_counter()
            phens = [pool.phenotype(0, start, j) for j in range(run["size"])]
            t_measure = time.perf_counter() - t0
            build_ms = {}
            with torch.no_grad():
                for lod in LODS:
                    t0 = time.perf_counter()
                    for p in phens:
                        people._lod_model(lod, body.device).rest_body(p)
                    build_ms[lod] = (time.perf_counter() - t0) / run["size"] * 1e3
            t_build = sum(build_ms.values()) * run["size"] / 1e3
            gen_cost[name] = {"measure_ms_per_slot": t_measure / run["size"] * 1e3, "build_ms_per_lod": build_ms,
                              "build_ms_per_slot_all_lods": t_build / run["size"] * 1e3,
                              "upper_bound_ms_per_clip": (t_measure + t_build) / args.refresh * 1e3}
    names = list(runs)
    for i in range(args.n):
        for k in range(len(names)):
            run = runs[names[(i + k) % len(names)]]
            swap_caches(run["caches"])
            before = collections.Counter(counters.n)
            t0 = time.perf_counter()
            run["ds"].sample(start + i)
            run["ms"].append((time.perf_counter() - t0) * 1e3)
            delta = counters.n - before
            run["n"].update(delta)
            run["per_clip_bodies"].append(delta["bodies"])
    off = statistics.fmean(runs["off"]["ms"])
    # What the pool should save per clip at most: the pool-off clips' builds and measures at the unit costs
    # timed while filling the pools (the timed ratio also carries the variants' different sample mixes).
    unit = next(iter(gen_cost.values()), None)
    n_off = runs["off"]["n"]
    predicted = None if unit is None else (
        sum(n_off[f"builds {lod}"] * ms for lod, ms in unit["build_ms_per_lod"].items())
        + n_off["measures"] * unit["measure_ms_per_slot"]) / args.n
    off_med = statistics.median(runs["off"]["ms"])
    rows = []
    for name, run in runs.items():
        n = run["n"]
        mean = statistics.fmean(run["ms"])
        rows.append({"variant": name, "pool": run["size"], "ms_per_clip": mean,
                     "median_ms": statistics.median(run["ms"]), "ratio_to_off": mean / off,
                     "median_ratio_to_off": statistics.median(run["ms"]) / off_med,
                     "bodies_per_clip": n["bodies"] / args.n, "rest_builds_per_clip": n["builds"] / args.n,
                     "rest_hit_rate": 1.0 - n["builds"] / max(n["rest_calls"], 1),
                     "measures_per_clip": n["measures"] / args.n,
                     "generation_cost": gen_cost.get(name),
                     "builds_per_clip_by_lod": {lod: n[f"builds {lod}"] / args.n for lod in LODS},
                     "predicted_saving_ms_per_clip": None if name == "off" else predicted,
                     "predicted_ratio_to_off": None if name == "off" or predicted is None else 1 - predicted / off})
    return rows, runs["off"]["per_clip_bodies"]


def diversity(args, cfg, bodies_per_clip: list[int]):
    rng = np.random.default_rng([cfg.seed, 0xD1, 0])
    counts = rng.choice(np.array(bodies_per_clip), size=args.clips)
    total = int(counts.sum())
    out = {"clips": args.clips, "body_draws": total, "pools": {}}
    ref = [fields_of(people.sample_phenotype(np.random.default_rng([cfg.seed, 0xD2, i])))
           for i in range(args.clips)]
    ref_arr = {f: np.array([r[f] for r in ref]) for f in FIELDS}
    out["not_pooled"] = {"distinct_bodies": total,
                         "quantiles": {f: np.quantile(ref_arr[f], QUANTILES).tolist() for f in FIELDS}}
    crit = 1.36 * math.sqrt(2.0 / args.clips)
    out["ks_critical_5pct"] = crit
    for size in args.pools:
        gens = collections.defaultdict(set)
        main = []
        cache = {}
        for i in range(args.clips):
            g = i // args.refresh
            slots = np.random.default_rng([cfg.seed, 0xD3, i]).integers(size, size=max(int(counts[i]), 1))
            gens[g].update(int(s) for s in slots[: counts[i]])
            key = (g, int(slots[0]))  # the main person's body (a clip's first draw)
            if key not in cache:
                cache[key] = fields_of(slot_phenotype(cfg.seed, 0, g, key[1]))
            main.append(cache[key])
        distinct = sum(len(s) for s in gens.values())
        m = total / args.clips * args.refresh  # body draws per generation
        full, rest = divmod(args.clips, args.refresh)
        analytic = full * size * (1 - (1 - 1 / size) ** m)
        if rest:
            analytic += size * (1 - (1 - 1 / size) ** (total / args.clips * rest))
        arr = {f: np.array([r[f] for r in main]) for f in FIELDS}
        out["pools"][str(size)] = {
            "distinct_bodies": distinct, "distinct_bodies_analytic": analytic,
            "quantiles": {f: np.quantile(arr[f], QUANTILES).tolist() for f in FIELDS},
            "ks": {f: ks_statistic(arr[f], ref_arr[f]) for f in FIELDS},
            # a pool is an i.i.d. sample of len(cache) phenotypes: KS of that many draws against the reference
            "atoms": len(cache), "ks_critical_5pct_atoms": 1.36 * math.sqrt(1 / len(cache) + 1 / args.clips)}
    return out


def _q3(values) -> str:
    return " ".join(f"{v:.2f}" for v in values[1:4])


def print_tables(args, rows, div) -> None:
    print(f"{args.n} clips per variant of {Path(args.config).name}, refresh {args.refresh}, interleaved")
    print(f"{'variant':>10s} {'ms/clip':>8s} {'ratio':>6s} {'median':>7s} {'bodies':>7s} {'builds':>7s} "
          f"{'hit rate':>8s} {'measures':>8s} {'gen. cost ms/clip':>17s} {'predicted ratio':>15s}")
    for r in rows:
        gc = r["generation_cost"]
        cost = "" if gc is None else "<= {:.2f}".format(gc["upper_bound_ms_per_clip"])
        pred = "" if r["predicted_ratio_to_off"] is None else "{:.3f}".format(r["predicted_ratio_to_off"])
        print(f"{r['variant']:>10s} {r['ms_per_clip']:8.1f} {r['ratio_to_off']:6.3f} {r['median_ratio_to_off']:7.3f} "
              f"{r['bodies_per_clip']:7.2f} {r['rest_builds_per_clip']:7.2f} {r['rest_hit_rate']:8.3f} "
              f"{r['measures_per_clip']:8.2f} {cost:>17s} {pred:>15s}")
    print(f"\ndiversity over {div['clips']} clips ({div['body_draws']} body draws); main person's quantiles "
          f"25/50/75 % (json: 5-95 %), KS vs not pooled (5 % critical value {div['ks_critical_5pct']:.3f})")
    print(f"{'':>10s} {'distinct':>9s} {'analytic':>9s}  " + "  ".join(f"{f:>25s}" for f in FIELDS))
    q = div["not_pooled"]["quantiles"]
    print(f"{'off':>10s} {div['not_pooled']['distinct_bodies']:9d} {'':>9s}  "
          + "  ".join(f"{_q3(q[f]):>25s}" for f in FIELDS))
    for size, d in div["pools"].items():
        cells = [_q3(d["quantiles"][f]) + " KS {:.3f}".format(d["ks"][f]) for f in FIELDS]
        print(f"{'pool ' + size:>10s} {d['distinct_bodies']:9d} {d['distinct_bodies_analytic']:9.0f}  "
              + "  ".join(f"{c:>25s}" for c in cells)
              + f"  ({d['atoms']} bodies: KS 5 % critical value {d['ks_critical_5pct_atoms']:.3f})")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("-n", type=int, default=100, help="timed clips per variant")
    ap.add_argument("--pools", type=int, nargs="+", default=[32, 128])
    ap.add_argument("--refresh", type=int, default=2000)
    ap.add_argument("--clips", type=int, default=10000, help="clips of the diversity statistics")
    ap.add_argument("--config", default=str(ROOT / "configs" / "default.yaml"))
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    rows, per_clip = timing(args, args.overrides)
    print(f"timing done in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    div = diversity(args, load_config(args.config, args.overrides), per_clip)

    print_tables(args, rows, div)
    print(f"total {time.perf_counter() - t0:.0f} s")
    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / "body_pool.json").write_text(json.dumps(
        {"meta": {"n": args.n, "pools": args.pools, "refresh": args.refresh, "config": Path(args.config).name,
                  "overrides": args.overrides, "quantiles": QUANTILES, "torch": torch.__version__},
         "timing": rows, "bodies_per_clip_seen": per_clip, "diversity": div}, indent=1))


if __name__ == "__main__":
    main()
