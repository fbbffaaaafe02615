"""The checkpoint format: what the trainer writes is what evaluate and
``--resume`` read (one layout, one reader); old model paths still load."""
from __future__ import annotations

import os

import pytest
import torch

from thermalsynth_torch import load_config
from thermalsynth_torch.checkpoint import (
    CHECKPOINT_FORMAT,
    REQUIRED_KEYS,
    CheckpointError,
    atomic_save,
    checkpoint_dict,
    load_detector,
    read_checkpoint,
    read_resumable,
    rng_state,
    set_rng_state,
)
from thermalsynth_torch.models import small_cnn


def test_a_checkpoint_of_the_old_small_cnn_path_loads(tmp_path):
    # Checkpoints written before small_cnn moved to models.py name it thermalsynth_torch.train:small_cnn.
    torch.manual_seed(1)
    net = small_cnn(2, 3).eval()
    cfg = load_config(None, ["train.model=thermalsynth_torch.train:small_cnn"])
    ck = checkpoint_dict("best", net, cfg.train.model, 2, 3, cfg, epoch=0)
    assert ck["format"] == CHECKPOINT_FORMAT and set(REQUIRED_KEYS) <= set(ck)
    atomic_save(ck, tmp_path / "best.pt")
    assert os.listdir(tmp_path) == ["best.pt"]  # no temporary file left behind
    loaded = load_detector(tmp_path / "best.pt", ["eval.stride=2"], device="cpu")
    assert loaded.model_name == "thermalsynth_torch.train:small_cnn" and loaded.config.eval.stride == 2
    x = torch.rand(3, 3, 185, 115)
    with torch.no_grad():  # the detector normalises (x - 0.5) / 0.25 before the backbone
        assert torch.equal(loaded.model(x), net((x - 0.5) / 0.25))


def test_resume_needs_this_trainers_last_checkpoint(tmp_path):
    cfg = load_config()
    net = small_cnn(2, 3)
    torch.save(checkpoint_dict("last", net, "alexnet", 2, 3, cfg), tmp_path / "last.pt")
    assert read_resumable(tmp_path / "last.pt")["kind"] == "last"
    torch.save(checkpoint_dict("best", net, "alexnet", 2, 3, cfg), tmp_path / "best.pt")
    with pytest.raises(CheckpointError, match="resume from last.pt"):
        read_resumable(tmp_path / "best.pt")
    foreign = {k: v for k, v in checkpoint_dict("last", net, "alexnet", 2, 3, cfg).items() if k != "format"}
    torch.save(foreign, tmp_path / "foreign.pt")
    assert read_checkpoint(tmp_path / "foreign.pt")["model_name"] == "alexnet"  # evaluates ...
    with pytest.raises(CheckpointError, match=f"not a {CHECKPOINT_FORMAT} checkpoint"):
        read_resumable(tmp_path / "foreign.pt")  # ... but does not resume
    with pytest.raises(CheckpointError, match="does not exist"):
        read_checkpoint(tmp_path / "none.pt")


def test_rng_state_round_trip():
    st = rng_state(torch.device("cpu"))
    a = torch.rand(5)
    torch.rand(3)
    set_rng_state(st, torch.device("cpu"))
    assert torch.equal(torch.rand(5), a)


class UnsafeObject:
    """A class a weights-only load does not allow (module level: pickle must find it)."""


def test_a_file_that_is_no_checkpoint_is_named_so_and_an_unsafe_one_is_offered_trust(tmp_path):
    for name, data in (("garbage.pt", b"garbage\n"), ("random.pt", bytes(range(7, 107))), ("empty.pt", b""),
                       ("config.pt", b"train:\n  lr: 0.003\n")):
        (tmp_path / name).write_bytes(data)
        for trust in (False, True):
            with pytest.raises(CheckpointError, match="not a torch checkpoint") as e:
                read_checkpoint(tmp_path / name, trust=trust)
            assert "--trust-checkpoint" not in str(e.value) and name in str(e.value)

    cfg = load_config()
    ck = checkpoint_dict("last", small_cnn(2, 3), "alexnet", 2, 3, cfg)
    ck["extra"] = UnsafeObject()  # an object a weights-only load refuses, in a real torch.save archive
    torch.save(ck, tmp_path / "unsafe.pt")
    with pytest.raises(CheckpointError, match="pass --trust-checkpoint"):
        read_checkpoint(tmp_path / "unsafe.pt")
    assert isinstance(read_checkpoint(tmp_path / "unsafe.pt", trust=True)["extra"], UnsafeObject)
