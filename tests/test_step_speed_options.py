"""The training step's speed options: ``train.torch_threads`` (how many
intra-op threads the training process takes beside its DataLoader workers)
and ``train.channels_last`` (the model's memory format), and what the second
costs in exactness: torch's CPU batch norm in channels_last computes the
batch variance with more rounding than in the default layout."""
from __future__ import annotations

import copy
import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
from test_train import tiny  # noqa: E402
from torch import nn  # noqa: E402

from thermalsynth_torch import load_config  # noqa: E402
from thermalsynth_torch import train as T  # noqa: E402
from thermalsynth_torch.checkpoint import load_detector  # noqa: E402
from thermalsynth_torch.config import ConfigError  # noqa: E402
from thermalsynth_torch.models import build_model  # noqa: E402
from thermalsynth_torch.trainer import training_threads  # noqa: E402
from thermalsynth_torch.warp import water_warp_opencv  # noqa: E402

CPU = torch.device("cpu")


def train_cfg(*overrides: str):
    return load_config(None, list(overrides)).train


@pytest.mark.parametrize("cores,world,workers,expected", [
    (2, 1, 2, 1),    # the development machine with the quick run's two workers: one thread, not two
    (2, 1, 0, 2),    # no workers: every core to the step
    (16, 1, 2, 14),
    (16, 2, 2, 6),   # two ranks of one node share its cores
    (4, 1, 8, 1),    # more workers than cores: still one
])
def test_auto_threads_are_the_cores_the_workers_leave(cores, world, workers, expected):
    tc = train_cfg(f"train.num_workers={workers}")
    assert training_threads(tc, CPU, cores=cores, local_world=world) == expected


def test_auto_threads_read_the_affinity_and_torchrun(monkeypatch):
    tc = train_cfg("train.num_workers=1")
    monkeypatch.setattr(os, "sched_getaffinity", lambda _pid: {0, 1, 2, 3, 4, 5}, raising=False)
    monkeypatch.setenv("LOCAL_WORLD_SIZE", "2")
    assert training_threads(tc, CPU) == 2


def test_threads_set_by_hand_and_left_alone_on_cuda():
    assert training_threads(train_cfg("train.torch_threads=3"), CPU, cores=2) == 3
    assert training_threads(train_cfg(), torch.device("cuda", 0), cores=64) is None
    assert training_threads(train_cfg("train.torch_threads=5"), torch.device("cuda", 0)) == 5


@pytest.mark.parametrize("value", ["0", "many", "2.5"])
def test_bad_thread_counts_name_the_field(value):
    with pytest.raises(ConfigError, match="train.torch_threads"):
        load_config(None, [f"train.torch_threads={value}"])


def test_a_run_uses_its_threads_and_gives_them_back(tmp_path, capsys):
    before = torch.get_num_threads()
    other = 1 if before > 1 else 2
    assert T.main(tiny(tmp_path / "run", "train.epochs=1", f"train.torch_threads={other}")) == 0
    out = capsys.readouterr().out
    assert f"({other} intra-op thread" in out
    assert torch.get_num_threads() == before


def test_a_channels_last_run_saves_a_model_that_scores_like_a_contiguous_one(tmp_path):
    out = tmp_path / "run"
    assert T.main(tiny(out, "train.epochs=1", "train.channels_last=true", "train.model=thermalsynth_torch.models"
                       ":small_cnn", "train.fall_map_weight=1")) == 0
    loaded = load_detector(out / "last.pt", device="cpu").model.eval()
    cl = copy.deepcopy(loaded).to(memory_format=torch.channels_last)
    x = torch.rand(4, 3, 185, 115, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        a, b = loaded(x), cl(x.contiguous(memory_format=torch.channels_last))
    # eval-mode batch norm uses the stored statistics: only the convolutions' rounding differs
    assert torch.allclose(a, b, atol=1e-4, rtol=0), (a - b).abs().max()


def _ltd_clips(ltd_frames) -> torch.Tensor:
    """Each shared LTD frame's water crop, repeated as a three-frame clip, in [0, 1]."""
    poly = load_config(None).warp.polygon
    crops = [water_warp_opencv(np.repeat(f[None].astype(np.float32), 3, 0), poly) for f in ltd_frames]
    return torch.from_numpy(np.stack(crops)).float().div(255).repeat(8, 1, 1, 1)  # a batch of 32


def _train_mode_logits(model: nn.Module, x: torch.Tensor) -> torch.Tensor:
    model.train()
    with torch.no_grad():
        return model(x).double()


def test_channels_last_batch_norm_rounding_on_real_clips_is_small(ltd_frames):
    """In training mode (batch statistics) the channels_last small CNN's logits
    on real water crops stay within 2e-4 of a float64 reference, the default
    layout's within 1e-5: torch's CPU batch norm sums a channel's batch mean
    and variance with more rounding in channels_last (in torch 2.14 about 40x
    the default layout's error on a batch of 32 x 46 x 29 values: 2e-5 of
    the normalised values where a channel's mean is near 0, 5e-4 where it is
    100 times its spread)."""
    x = _ltd_clips(ltd_frames)
    torch.manual_seed(0)
    model = build_model("thermalsynth_torch.models:small_cnn", 2, 3)
    ref = _train_mode_logits(copy.deepcopy(model).double(), x.double())
    contiguous = _train_mode_logits(copy.deepcopy(model), x)
    cl = _train_mode_logits(copy.deepcopy(model).to(memory_format=torch.channels_last),
                            x.contiguous(memory_format=torch.channels_last))
    assert torch.isfinite(cl).all()
    assert (contiguous - ref).abs().max() < 1e-5
    assert (cl - ref).abs().max() < 2e-4


def test_a_resume_may_change_the_threads_and_the_layout(tmp_path, capsys):
    """Neither changes the sample stream, so ``--resume`` takes them without the warning
    that other changed keys get (like ``train.num_workers``)."""
    assert T.main(tiny(tmp_path / "part") + ["--stop-after-steps", "2"]) == 0
    capsys.readouterr()
    assert T.main(["--resume", str(tmp_path / "part" / "last.pt"), f"train.out_dir={tmp_path / 'resumed'}",
                   "train.torch_threads=1", "train.channels_last=true"]) == 0
    out, err = capsys.readouterr()
    assert "(1 intra-op thread)" in out
    assert "changed since the checkpoint" not in err, err
    assert torch.load(tmp_path / "resumed" / "last.pt", weights_only=True)["config"]["train"]["torch_threads"] == 1
