"""A render that repeats the last one's camera and mesh buffer only redraws
(:meth:`thermalsynth_torch.gl_context.GLContext._redraw`): its cost per frame
against a full pyrender pass, in one process, alternating (the machine is
shared: only the ratios of one run mean anything). The meshes are people of
the quick config's own clips, three frames each, rendered in their ROIs as
:func:`thermalsynth_torch.sample.person_layers` does; the layers of both ways
are checked equal. Prints a table and writes benchmarks/results/render_redraw.json.

    python benchmarks/render_redraw.py [--people 6] [--repeats 40] [--rounds 4]

The full pass here also looks up the program once more (the redraw keeps the
one it found): a few per cent of a full pass.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from thermalsynth_torch import load_config, sample  # noqa: E402
from thermalsynth_torch.dataset import ThermalSynthDataset  # noqa: E402
from thermalsynth_torch.render import RenderMesh, get_worker_renderer  # noqa: E402

LAYERS = ("albedo", "part", "mask", "depth")


def people_of_clips(n_people: int):
    """(worker state, person) of the first people the quick config's clips render."""
    cfg = load_config(str(ROOT / "configs" / "quick.yaml"), ["motion.fall_ratio=1.0"])
    ds = ThermalSynthDataset(cfg, num_samples=4 * n_people)
    got = []
    person_layers = sample.person_layers

    def grab(cfg_, st, person, *args, **kw):
        if len(got) < n_people and sample.person_render_box(st, person) is not None:
            got.append((st, person))
        return person_layers(cfg_, st, person, *args, **kw)

    sample.person_layers = grab
    try:
        for _ in ds.generate(range(4 * n_people)):
            if len(got) == n_people:
                break
    finally:
        sample.person_layers = person_layers
    return got


def frames_of(st, person):
    box = sample.person_render_box(st, person)
    albedo = np.full((len(person.faces), 3), 0.5, np.float32)
    parts = person.face_part.astype(np.int16)
    return [RenderMesh(v, person.faces, albedo, parts) for v in person.vertices_world], box


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--people", type=int, default=6)
    ap.add_argument("--repeats", type=int, default=40)
    ap.add_argument("--rounds", type=int, default=4)
    args = ap.parse_args()
    torch.set_num_threads(1)
    people = people_of_clips(args.people)
    rend = get_worker_renderer()
    jobs = [(st, *frames_of(st, p)) for st, p in people]
    st0 = jobs[0][0]
    ctx = rend._context(st0.scene.camera.width, st0.scene.camera.height)

    def run(full: bool):
        out = []
        for st, meshes, box in jobs:
            for m in meshes:
                if full:
                    ctx._drawn = None  # forget the last render: a full pyrender pass
                out.append(rend.render_layers(st.scene.camera, [m], st.occluders, roi=box))
        return out

    a, b = run(True), run(False)
    b = run(False)
    same = all(np.array_equal(getattr(x, k), getattr(y, k)) for x, y in zip(a, b, strict=True) for k in LAYERS)
    if not same:
        raise SystemExit("a redraw differs from a full pass")
    n_frames = sum(len(m) for _, m, _ in jobs)
    times = {"full": [], "redraw": []}
    for r in range(args.rounds):
        for mode in (("full", "redraw") if r % 2 == 0 else ("redraw", "full")):
            t0 = time.perf_counter()
            for _ in range(args.repeats):
                run(mode == "full")
            times[mode].append((time.perf_counter() - t0) / (args.repeats * n_frames) * 1e3)
    ratios = [x / y for x, y in zip(times["redraw"], times["full"], strict=True)]
    faces = [len(m[0].faces) for _, m, _ in jobs]
    print(f"{len(jobs)} people of the quick config's falls ({min(faces)}-{max(faces)} faces), "
          f"{n_frames} frames a round; renderer: {ctx.renderer_string()}")
    print(f"{'render':8s} {'ms per frame':>12s}")
    for mode, ts in times.items():
        print(f"{mode:8s} {statistics.median(ts):12.3f}   (rounds: {', '.join(f'{t:.3f}' for t in ts)})")
    print(f"redraw / full: {min(ratios):.2f}-{max(ratios):.2f}; layers identical")
    out = ROOT / "benchmarks" / "results" / "render_redraw.json"
    out.write_text(json.dumps({"people": len(jobs), "faces": faces, "frames": n_frames, "ms_per_frame": times,
                               "ratio_redraw_full": ratios, "identical": same,
                               "renderer": ctx.renderer_string()}, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
