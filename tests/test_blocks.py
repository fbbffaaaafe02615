"""Clips generated together (thermalsynth_torch.blocks): the same samples as one at a time,
bodies skinned in one call per LOD, errors and time shares of the rounds."""
import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from thermalsynth_torch import load_config
from thermalsynth_torch import people as P
from thermalsynth_torch.blocks import SkinRequest, run_in_order, run_now, run_together
from thermalsynth_torch.dataset import ThermalSynthDataset

from conftest import REPO

META_KEYS = ("label", "kind", "tries", "visible_px", "visible_contrast", "phase", "background_id", "n_bystanders",
             "mannequin")


def test_samples_together_are_the_samples_one_at_a_time():
    # the stand-in default with more of what skins bodies: falls (redrawn often), bystanders, mannequins
    cfg = load_config(REPO / "configs" / "default.yaml", ["motion.fall_ratio=0.7", "people.bystander_ratio=0.6",
                                                          "people.mannequin_ratio=0.3"])
    ds = ThermalSynthDataset(cfg, num_samples=40, return_meta=True)
    idx = list(range(3, 13))
    one = [ds.sample(i) for i in idx]
    together = ds.samples(idx)
    assert sum(int(m["tries"]) for _, _, m in one) > len(idx)  # some redraws: rounds with fewer clips
    assert any(m["n_bystanders"] for _, _, m in one) and any(int(y) for _, y, _ in one)
    for (x1, y1, m1), (x2, y2, m2) in zip(one, together, strict=True):
        assert torch.equal(x1, x2) and int(y1) == int(y2)
        assert all(np.array_equal(m1[k], m2[k]) for k in META_KEYS), [k for k in META_KEYS if m1[k] != m2[k]]
        assert m1["events"] == m2["events"] and np.array_equal(m1["mask"], m2["mask"])


def test_loader_batches_do_not_depend_on_the_generation_batch():
    batches = {}
    for gb in (1, 3):
        cfg = load_config(None, ["background.n_clips=4", f"dataset.generation_batch={gb}"])
        ds = ThermalSynthDataset(cfg, num_samples=12, block=2)
        batches[gb] = list(DataLoader(ds, batch_size=2, num_workers=2))
    assert len(batches[1]) == 6
    for (x1, y1), (x3, y3) in zip(batches[1], batches[3], strict=True):
        assert torch.equal(x1, x3) and torch.equal(y1, y3)


@pytest.fixture(scope="module")
def body():
    return P.BodyModel()


def test_posed_meshes_many_skins_a_coarse_lod_in_one_call_with_the_same_vertices(body, monkeypatch):
    rng = np.random.default_rng(4)
    phens = [P.sample_phenotype(rng, body) for _ in range(3)]
    poses = [[{"l_knee": P.knee_bend(float(a)), "r_hip": P.hip_flex(float(b))} for a, b in rng.uniform(0, 1.5, (n, 2))]
             for n in (1, 3, 2)]
    for lod, calls_wanted in (("notoes_collapse3pc", 1), ("default", 3)):
        single = [body.posed_meshes(ph, q, lod) for ph, q in zip(phens, poses, strict=True)]
        calls = []

        def counted(self, rests, rotvecs, calls=calls, real=P._LodModel.skin_many):
            calls.append(len(rests))
            return real(self, rests, rotvecs)

        monkeypatch.setattr(P._LodModel, "skin_many", counted)
        many = body.posed_meshes_many([(ph, q, lod) for ph, q in zip(phens, poses, strict=True)])
        monkeypatch.undo()
        assert len(calls) == calls_wanted  # one call for the coarse LOD; one per body on the full mesh
        for s, m in zip(single, many, strict=True):
            assert len(s) == len(m)
            for a, b in zip(s, m, strict=True):
                assert np.array_equal(a.vertices, b.vertices) and a.height_m == b.height_m
                assert a.faces is b.faces and not b.vertices.flags.writeable
    # two LODs in one request list: each body gets its own LOD's mesh
    mixed = body.posed_meshes_many([(phens[0], poses[0], "notoes_collapse3pc"), (phens[1], poses[1], "default")])
    assert mixed[0][0].faces.shape != mixed[1][0].faces.shape
    with pytest.raises(ValueError, match="non-empty list"):
        body.posed_meshes_many([(phens[0], [], "default")])


class _FakeBody:
    """Serves a request with its phenotype's name, once per pose; counts the calls."""

    def __init__(self):
        self.calls = []

    def posed_meshes_many(self, requests):
        self.calls.append(len(requests))
        return [[phen] * len(poses) for phen, poses, _ in requests]


def _clip(name, rounds):
    got = []
    for r in range(rounds):
        meshes, ms = yield SkinRequest(f"{name}{r}", [{}] * 2, None)
        assert ms >= 0.0
        got += meshes
    return got


def test_run_together_serves_each_round_in_one_call_and_returns_in_order():
    fake = _FakeBody()
    out = run_together(fake, [_clip("a", 2), _clip("b", 0), _clip("c", 3)])
    assert out == [["a0", "a0", "a1", "a1"], [], ["c0", "c0", "c1", "c1", "c2", "c2"]]
    assert fake.calls == [2, 2, 1]  # rounds of 2, 2 and 1 requests
    fake = _FakeBody()
    assert run_now(fake, _clip("d", 2)) == ["d0", "d0", "d1", "d1"] and fake.calls == [1, 1]


def test_run_in_order_keeps_the_window_full_behind_a_slow_clip():
    # a clip of many tries does not leave the rounds to itself: later clips join as earlier ones finish
    fake = _FakeBody()
    steps = [_clip("a", 5), *(_clip(n, 1) for n in "bcde")]
    out = list(run_in_order(fake, iter(steps), window=2))
    assert out == [["a0", "a0", "a1", "a1", "a2", "a2", "a3", "a3", "a4", "a4"], *([f"{n}0"] * 2 for n in "bcde")]
    assert fake.calls == [2, 2, 2, 2, 1]
    with pytest.raises(ValueError, match="window"):
        list(run_in_order(fake, [], window=0))
    assert list(run_in_order(fake, [], window=4)) == []


def test_run_together_raises_what_a_clip_raises():
    def broken():
        yield SkinRequest("x", [{}], None)
        raise RuntimeError("no visible fall after 200 draws")

    with pytest.raises(RuntimeError, match="no visible fall"):
        run_together(_FakeBody(), [_clip("a", 3), broken()])
