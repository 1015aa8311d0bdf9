"""RareEventSampler: the flagged share of each batch, uniform otherwise, stateless."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, ListStorage, TensorDictReplayBuffer

from torchrl_sosf.data import RareEventSampler
from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.config import ConfigError, TrainConfig, validate


def _transitions(n: int, flagged: list[int], start: int = 0) -> TensorDict:
    terminated = torch.zeros(n, 1, dtype=torch.bool)
    terminated[flagged] = True
    obs = torch.arange(start, start + n)
    return TensorDict({"obs": obs, ("next", "terminated"): terminated}, [n])


def _buffer(capacity: int, fraction: float, batch_size: int = 32, storage=None):
    return TensorDictReplayBuffer(
        storage=storage if storage is not None else LazyTensorStorage(capacity),
        sampler=RareEventSampler(fraction=fraction),
        batch_size=batch_size,
    )


def test_each_batch_holds_the_flagged_share_and_the_rest_is_uniform():
    torch.manual_seed(0)
    buffer = _buffer(1000, fraction=0.25)
    buffer.extend(_transitions(1000, flagged=[10, 500, 900]))
    rare_counts, rest = [], []
    for _ in range(200):
        batch = buffer.sample()
        flags = batch["next", "terminated"].squeeze(-1)
        assert flags[:8].all()  # round(0.25 * 32) = 8 drawn among the flagged
        assert set(batch["obs"][:8].tolist()) <= {10, 500, 900}
        rare_counts.append(int(flags.sum()))
        rest.append(batch["obs"][8:])
    rest = torch.cat(rest)
    # the other 24 are uniform over all 1,000: mean ~499.5, every decile hit
    assert abs(rest.float().mean().item() - 499.5) < 25
    assert torch.histc(rest.float(), bins=10, min=0, max=999).min() > 300
    # the uniform part meets a flagged transition at its own rate (3 in 1,000)
    assert sum(rare_counts) - 8 * 200 < 60


def test_without_flagged_transitions_the_batch_is_uniform():
    torch.manual_seed(0)
    buffer = _buffer(100, fraction=0.5)
    buffer.extend(_transitions(100, flagged=[]))
    obs = torch.cat([buffer.sample()["obs"] for _ in range(100)])
    assert obs.unique().numel() == 100  # all of the storage, none repeated by the share


def test_fraction_zero_is_uniform_and_reads_no_flags():
    torch.manual_seed(0)
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(100),
        sampler=RareEventSampler(key="absent", fraction=0.0),
        batch_size=16,
    )
    buffer.extend(_transitions(100, flagged=[0]))
    assert buffer.sample().shape == torch.Size([16])  # the absent key is never looked up


def test_flags_follow_the_storage_after_it_wraps_around():
    torch.manual_seed(0)
    buffer = _buffer(64, fraction=0.25, batch_size=16)
    buffer.extend(_transitions(64, flagged=[3]))
    assert (buffer.sample()["obs"][:4] == 3).all()
    buffer.extend(_transitions(64, flagged=[], start=64))  # overwrites the flagged one
    for _ in range(20):
        batch = buffer.sample()
        assert not batch["next", "terminated"].any()
        assert (batch["obs"] >= 64).all()


def test_a_saved_and_loaded_buffer_samples_the_same_way(tmp_path):
    buffer = _buffer(200, fraction=0.25, batch_size=8)
    buffer.extend(_transitions(150, flagged=[7, 70]))
    buffer.dumps(tmp_path / "rb")
    restored = _buffer(200, fraction=0.25, batch_size=8)
    restored.loads(tmp_path / "rb")
    torch.manual_seed(3)
    a = buffer.sample()["obs"]
    torch.manual_seed(3)
    b = restored.sample()["obs"]
    assert torch.equal(a, b)
    assert set(a[:2].tolist()) <= {7, 70}


@pytest.mark.parametrize("fraction", [-0.1, 1.0, 1.5])
def test_a_fraction_outside_zero_one_is_refused(fraction):
    with pytest.raises(ValueError, match=r"fraction must be in \[0, 1\)"):
        RareEventSampler(fraction=fraction)


def test_a_missing_key_or_a_storage_without_columns_is_named():
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(10), sampler=RareEventSampler(key="goal"), batch_size=8
    )
    buffer.extend(_transitions(10, flagged=[1]))
    with pytest.raises(KeyError, match="goal.*is not in the stored transitions"):
        buffer.sample()
    listed = TensorDictReplayBuffer(
        storage=ListStorage(10), sampler=RareEventSampler(), batch_size=8
    )
    listed.extend(_transitions(10, flagged=[1]))
    with pytest.raises(TypeError, match="one-dimensional TensorStorage"):
        listed.sample()


def test_memmap_storage_works_too(tmp_path):
    torch.manual_seed(0)
    buffer = _buffer(50, 0.5, 8, storage=LazyMemmapStorage(50, scratch_dir=tmp_path))
    buffer.extend(_transitions(50, flagged=[42]))
    assert (buffer.sample()["obs"][:4] == 42).all()


def test_the_config_picks_the_sampler_and_checks_its_fraction():
    cfg = TrainConfig()
    assert type(builders.make_replay_buffer(cfg)._sampler).__name__ == "RandomSampler"
    cfg.buffer.terminal_fraction = 0.125
    sampler = builders.make_replay_buffer(cfg)._sampler
    assert isinstance(sampler, RareEventSampler)
    assert (sampler.key, sampler.fraction) == (("next", "terminated"), 0.125)
    cfg.buffer.terminal_fraction = 1.0
    with pytest.raises(ConfigError, match="buffer.terminal_fraction"):
        validate(cfg)
