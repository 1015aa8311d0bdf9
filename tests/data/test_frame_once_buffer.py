"""FrameOnceReplayBuffer: the same transitions and samples as a TensorDictReplayBuffer that
stores the stacks, with one frame per transition.

The unit part runs a small frame env through TorchRL's own ``CatFrames`` (the stacking
the Doom envs reproduce: oldest first along dim -3, the first frame repeated at reset)
and a TorchRL collector; the last tests run the real ViZDoom env of the training builder.
"""

from __future__ import annotations

import logging

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.collectors import Collector
from torchrl.data import (
    Bounded,
    Categorical,
    Composite,
    LazyTensorStorage,
    TensorDictReplayBuffer,
    Unbounded,
)
from torchrl.data.postprocs import MultiStep
from torchrl.envs import CatFrames, Compose, EnvBase, StepCounter, TransformedEnv
from torchrl.modules import RandomPolicy

from torchrl_sosf.data import FrameOnceReplayBuffer, NStepReturns, RareEventSampler
from torchrl_sosf.data.frame_once import bytes_per_transition, replay_nbytes

logging.getLogger("torchrl").setLevel(logging.WARNING)

N_STEP = {("n_step", "pixels"): ("n_step", "steps")}


class FrameEnv(EnvBase):
    """``num_envs`` lanes of random ``uint8 (3, 5, 5)`` frames; an episode ends with
    probability ``p_end`` per step (terminated), or at ``max_steps`` (StepCounter)."""

    def __init__(self, num_envs: int, seed: int, p_end: float = 0.08):
        super().__init__(batch_size=torch.Size([num_envs]))
        shape = (num_envs, 3, 5, 5)
        self.observation_spec = Composite(
            pixels=Bounded(0, 255, shape, dtype=torch.uint8, domain="discrete"),
            shape=(num_envs,),
        )
        self.action_spec = Categorical(3, shape=(num_envs, 1))
        self.reward_spec = Unbounded(shape=(num_envs, 1))
        self.p_end = p_end
        self.gen = torch.Generator().manual_seed(seed)

    def _frames(self) -> torch.Tensor:
        return torch.randint(0, 256, self.observation_spec["pixels"].shape, generator=self.gen).to(
            torch.uint8
        )

    def _reset(self, tensordict=None, **kwargs) -> TensorDictBase:
        false = torch.zeros(*self.batch_size, 1, dtype=torch.bool)
        return TensorDict(
            {"pixels": self._frames(), "done": false, "terminated": false.clone()},
            self.batch_size,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        end = torch.rand(*self.batch_size, 1, generator=self.gen) < self.p_end
        reward = torch.randn(*self.batch_size, 1, generator=self.gen)
        return TensorDict(
            {"pixels": self._frames(), "reward": reward, "done": end, "terminated": end.clone()},
            self.batch_size,
        )

    def _set_seed(self, seed):
        return seed


def frame_env(num_envs: int = 3, seed: int = 0, max_steps: int = 9) -> TransformedEnv:
    stack = CatFrames(N=4, dim=-3, in_keys=["pixels"])
    return TransformedEnv(FrameEnv(num_envs, seed), Compose(stack, StepCounter(max_steps)))


def batches(env, frames_per_batch: int, total: int, postproc=None):
    torch.manual_seed(0)
    collector = Collector(
        env,
        RandomPolicy(env.action_spec),
        frames_per_batch=frames_per_batch,
        total_frames=total,
        postproc=postproc,
    )
    try:
        yield from collector
    finally:
        collector.shutdown()


def pair(size: int, fraction: float = 0.25, shifted=None, **kwargs):
    """Today's buffer and the frame-once one, with the same storage size and sampler."""

    def sampler():
        return RareEventSampler(fraction=fraction) if fraction else None

    stacks = TensorDictReplayBuffer(storage=LazyTensorStorage(size), sampler=sampler(), **kwargs)
    once = FrameOnceReplayBuffer(
        storage=LazyTensorStorage(size), sampler=sampler(), shifted_keys=shifted, **kwargs
    )
    return stacks, once


def assert_same(stacks, once, draws: int = 3, batch_size: int = 16) -> None:
    """Every stored transition, and seeded samples, are equal."""
    assert len(stacks) == len(once)
    # (an index tensor, not [:]: TorchRL gives the transforms a full storage's own
    # TensorDict for [:], and PixelReplayTransform would convert it in place)
    every = torch.arange(len(once))
    assert (stacks[every] == once[every]).all()
    for seed in range(draws):
        torch.manual_seed(seed)
        a = stacks.sample(batch_size)
        torch.manual_seed(seed)
        b = once.sample(batch_size)
        assert set(a.keys(True, True)) == set(b.keys(True, True))
        assert (a == b).all()


def test_same_transitions_and_samples_across_the_wrap_around():
    """3 lanes x 8 steps per batch, 9-step episodes and random terminations, 15 batches
    into 100 transitions: episode starts and ends, lanes continued across batches, the
    ring wrapping 3.6 times, n-step stacks; RareEventSampler draws the terminated ones."""
    env = frame_env()
    stacks, once = pair(100, shifted=N_STEP)
    seen_starts = seen_ends = 0
    for data in batches(env, 24, 360, postproc=NStepReturns(3, 0.9, observation_keys=["pixels"])):
        stacks.extend(data.reshape(-1))
        once.extend(data.reshape(-1))
        seen_starts += int((data["step_count"] == 0).sum())
        seen_ends += int(data["next", "done"].sum())
        assert_same(stacks, once)
    assert len(once) == 100 and seen_starts > 10 and seen_ends > 10
    assert once.sample(64)["next", "terminated"].sum() >= 16  # 1/4 of each batch
    # one frame per transition, plus the first of each episode, plus at most a batch of
    # frames written before the oldest stored transition (its lane's earlier frames)
    stored = once.storage[:]
    starts = int((stored["step_count"] == 0).sum())
    assert len(once) + starts <= once.frames_stored <= len(once) + starts + 24 + 3


def test_one_frame_per_transition_and_per_episode_start():
    """Before the ring wraps: exactly one frame per transition and one per episode (the
    stack of a reset repeats its frame), lanes continued across 5 batches by checksum."""
    env = frame_env(num_envs=4, seed=1)
    _, once = pair(1000)
    total = starts = 0
    for data in batches(env, 20, 100):
        once.extend(data.reshape(-1))
        total += data.numel()
        starts += int((data["step_count"] == 0).sum())
    assert once.frames_stored == total + starts
    # the bytes: the other entries, 8 int64 ids and 1.125 frames of 75 bytes, not 8 frames
    example = once[0]
    rest = bytes_per_transition(example.exclude("pixels", ("next", "pixels")), frame_once=False)
    assert bytes_per_transition(example, frame_once=False) == rest + 2 * 4 * 75
    assert bytes_per_transition(example) == rest + 8 * 8 + 85


def test_dropped_transitions_and_shuffled_lanes_stay_exact():
    """What the loop drops (env restarts: ``data[keep]``) and a batch that is not
    ``[envs, time]`` at all: the stacks are still the stored ones (continuity is checked
    on the bytes, never assumed)."""
    env = frame_env(num_envs=2, seed=2)
    stacks, once = pair(64, fraction=0)
    gen = torch.Generator().manual_seed(0)
    for i, data in enumerate(batches(env, 16, 160)):
        flat = data.reshape(-1)
        if i % 3 == 1:
            flat = flat[torch.rand(flat.shape[0], generator=gen) > 0.2]
        if i % 3 == 2:
            flat = flat[torch.randperm(flat.shape[0], generator=gen)]
        stacks.extend(flat)
        once.extend(flat)
        assert_same(stacks, once)
    once.extend(flat[:0])  # all of a batch dropped
    stacks.extend(flat[:0])
    assert_same(stacks, once)


def test_multistep_next_stack_is_rebuilt():
    """TorchRL's MultiStep moves ("next", "pixels") to s_{t+k} (the DQN control): with the
    one-step s' under another key, ("next", "pixels") is a shifted stack of that one."""
    env = frame_env(num_envs=2, seed=3)
    one_step = "pixels_one_step_next"
    stacks = TensorDictReplayBuffer(storage=LazyTensorStorage(80))
    once = FrameOnceReplayBuffer(
        storage=LazyTensorStorage(80),
        next_key=one_step,
        shifted_keys={("next", "pixels"): "steps_to_next_obs"},
    )
    total = starts = 0
    for data in batches(env, 20, 120):
        data = data.clone(False).set(one_step, data["next", "pixels"])
        data = MultiStep(0.9, 3)(data)
        stacks.extend(data.reshape(-1))
        once.extend(data.reshape(-1))
        total += data.numel()
        starts += int((data["step_count"] == 0).sum())
        assert_same(stacks, once)
    assert once.frames_stored <= 80 + starts + 12  # no stack stored whole


def test_windowed_shifted_stacks():
    """A stack with a window dimension ([n, W, C, H, W']), entry j = s' of t + min(j, k-1)
    (NStepReturns' path of observations, if present)."""
    env = frame_env(num_envs=2, seed=4)
    n_step = NStepReturns(3, 0.9, observation_keys=["pixels"])
    shifted = {("n_step", "pixels"): ("n_step", "steps"), ("n_step", "window"): ("n_step", "steps")}
    stacks, once = pair(60, fraction=0, shifted=shifted)
    for data in batches(env, 16, 96, postproc=n_step):
        k = data["n_step", "steps"]  # [E, T, 1]
        T = data.shape[-1]
        t = torch.arange(T).view(1, T, 1)
        j = torch.minimum(t + torch.arange(3).view(1, 1, 3), t + k - 1)  # [E, T, 3]
        lanes = torch.arange(data.shape[0]).view(-1, 1, 1)
        data["n_step", "window"] = data["next", "pixels"][lanes, j]
        stacks.extend(data.reshape(-1))
        once.extend(data.reshape(-1))
        assert_same(stacks, once)
    assert once.frames_stored < 60 * 1.5


def test_dumps_and_loads_resume_the_same_buffer(tmp_path):
    """A dump loaded into a new buffer goes on exactly as the original: the same stored
    transitions and samples, and the same frames (the lanes left off in the dump are
    continued, not stored again)."""
    env = frame_env(num_envs=3, seed=5)
    stacks, once = pair(90, shifted=N_STEP)
    restored = None
    n_step = NStepReturns(2, 0.9, observation_keys=["pixels"])
    for i, data in enumerate(batches(env, 24, 240, postproc=n_step)):
        for buffer in (stacks, once, restored):
            if buffer is not None:
                buffer.extend(data.reshape(-1))
        if i == 4:
            once.dumps(tmp_path / "buffer")
            restored = pair(90, shifted=N_STEP)[1]
            restored.loads(tmp_path / "buffer")
        if restored is not None:
            assert_same(stacks, restored)
            assert restored._store.next_id == once._store.next_id
            assert restored.frames_stored == once.frames_stored
    assert restored._store.next_id > 130  # 5 batches after the load


def test_run_checkpoint_of_a_partly_filled_buffer(tmp_path):
    """The run checkpoint (filled rows only, atomic folder) restores it too."""
    from torchrl_sosf.experiments.checkpoint import load_run_checkpoint, save_run_checkpoint

    env = frame_env(num_envs=2, seed=6)
    stacks, once = pair(500)
    for data in batches(env, 16, 48):
        stacks.extend(data.reshape(-1))
        once.extend(data.reshape(-1))
    save_run_checkpoint(tmp_path, {"frames": 48}, once)
    fresh = pair(500)[1]
    load_run_checkpoint(tmp_path, fresh)
    assert len(fresh) == 48
    assert_same(stacks, fresh)
    assert fresh.frames_stored == once.frames_stored


def test_state_dict_round_trip():
    env = frame_env(num_envs=2, seed=7)
    stacks, once = pair(40)
    for data in batches(env, 16, 64):
        stacks.extend(data.reshape(-1))
        once.extend(data.reshape(-1))
    fresh = pair(40)[1]
    fresh.load_state_dict(once.state_dict())
    assert_same(stacks, fresh)


def test_the_ring_grows_when_episodes_are_short():
    """One-step episodes (two frames per transition) outgrow the first allocation: the
    ring grows and the stacks stay exact."""
    env = TransformedEnv(
        FrameEnv(2, seed=8, p_end=1.0), Compose(CatFrames(N=4, dim=-3, in_keys=["pixels"]))
    )
    stacks, once = pair(40, fraction=0)
    first = None
    for data in batches(env, 8, 160):
        stacks.extend(data.reshape(-1))
        once.extend(data.reshape(-1))
        first = first or once._store.capacity
        assert_same(stacks, once)
    assert once._store.capacity > first and once.frames_stored >= 2 * 40


def test_bad_inputs_name_the_problem():
    with pytest.raises(TypeError, match="one-dimensional TensorStorage"):
        FrameOnceReplayBuffer(storage=LazyTensorStorage(10, ndim=2))
    with pytest.raises(ValueError, match="frame_stack must be a positive int, got 0"):
        FrameOnceReplayBuffer(storage=LazyTensorStorage(10), frame_stack=0)
    with pytest.raises(ValueError, match="shifted_keys: 'pixels' is the buffer's pixels_key"):
        FrameOnceReplayBuffer(storage=LazyTensorStorage(10), shifted_keys={"pixels": "steps"})
    buffer = FrameOnceReplayBuffer(storage=LazyTensorStorage(10))
    pixels = torch.zeros(2, 10, 5, 5, dtype=torch.uint8)  # 10 channels: not 4 frames
    data = TensorDict({"pixels": pixels, ("next", "pixels"): pixels}, [2])
    with pytest.raises(ValueError, match=r"stacks of frame_stack=4 frames .* got shape \(2, 10"):
        buffer.extend(data)
    with pytest.raises(KeyError, match="no 'pixels' entry"):
        buffer.extend(TensorDict({"observation": torch.zeros(2, 3)}, [2]))
    with pytest.raises(FileNotFoundError, match="not written by a FrameOnceReplayBuffer"):
        stacks = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
        stacks.extend(TensorDict({"pixels": torch.zeros(2, 12, 5, 5)}, [2]))
        stacks.dumps("/tmp/_frame_once_not_a_dump")
        buffer.loads("/tmp/_frame_once_not_a_dump")


def test_config_refuses_frame_once_off_doom():
    from torchrl_sosf.experiments.config import ConfigError, TrainConfig, validate

    cfg = TrainConfig()
    cfg.buffer.frame_once = True
    with pytest.raises(ConfigError, match="buffer.frame_once must be False unless env.name is"):
        validate(cfg)


def test_replay_nbytes_counts_the_frame_ring():
    env = frame_env(num_envs=2, seed=9)
    stacks, once = pair(64, fraction=0)
    for data in batches(env, 16, 64):
        stacks.extend(data.reshape(-1))
        once.extend(data.reshape(-1))
    per_stored = bytes_per_transition(stacks.storage[0], frame_once=False)
    assert replay_nbytes(stacks) == 64 * per_stored
    per_ids = bytes_per_transition(once.storage[0], frame_once=False)  # ids, not stacks
    assert replay_nbytes(once) == 64 * per_ids + once.frames_nbytes
    assert once.frames_nbytes == once._store.capacity * 75 > 0


# -- the real env: ViZDoom games from the training builder ---------------------------------


@pytest.fixture
def doom_cache(monkeypatch, tmp_path):
    pytest.importorskip("vizdoom", reason="needs the doom extra")
    monkeypatch.setenv("TORCHRL_SOSF_DOOM_CACHE", str(tmp_path / "doom_cache"))


def _doom_cfg(frame_once: bool, size: int, sf_n_step: bool = False):
    from torchrl_sosf.experiments.config import BufferConfig, DoomEnvConfig, TrainConfig

    cfg = TrainConfig(
        env=DoomEnvConfig(num_envs=2, max_steps=60, terminal_frame="black"),
        buffer=BufferConfig(size=size, terminal_fraction=0.125, frame_once=frame_once),
    )
    cfg.model.reconstruct = "newest"
    cfg.loss.n_steps = 3
    cfg.loss.sf_n_step = sf_n_step
    cfg.optim.batch_size = 32
    return cfg


def test_doom_builder_buffers_sample_the_same(doom_cache):
    """2 games x 300 steps of the real Doom env (60-step episodes) into the two buffers
    ``make_replay_buffer`` builds, with and without ``buffer.frame_once`` (250
    transitions: the ring wraps): the same stored transitions and sampled batches
    (float pixels, the newest-frame target, the n-step stacks), and <= 1/4 the memory."""
    from torchrl_sosf.experiments import builders

    stacks = builders.make_replay_buffer(_doom_cfg(False, 250))
    once = builders.make_replay_buffer(_doom_cfg(True, 250))
    assert type(once) is FrameOnceReplayBuffer and isinstance(once.sampler, RareEventSampler)
    env = builders.make_env(_doom_cfg(True, 250).env, seed=0)
    try:
        n_step = NStepReturns(3, 0.99, observation_keys=["pixels"])
        for data in batches(env, 100, 600, postproc=n_step):
            stacks.extend(data.reshape(-1))
            once.extend(data.reshape(-1))
            assert_same(stacks, once, draws=2, batch_size=32)
    finally:
        env.close()
    batch = once.sample()
    assert batch["pixels"].dtype == torch.float32 and batch["pixels"].shape == (32, 12, 84, 84)
    assert batch["pixels_newest"].shape == (32, 3, 84, 84)
    assert batch["n_step", "pixels"].shape == (32, 12, 84, 84)
    assert replay_nbytes(once) * 4 <= replay_nbytes(stacks)
    # every frame once: one per stored transition, one per episode (60 steps), and at
    # most a batch (100) written before the oldest stored transition that it still needs
    assert once.frames_stored <= 250 + 250 // 60 + 2 + 100


def test_doom_builder_buffers_sample_the_same_sf_n_step_window(doom_cache):
    """``loss.sf_n_step`` on Doom: the window's stacks ``s_{t+1..t+n}`` of
    ``NStepReturns(path=True)`` are frame ids in the frame-once buffer and come back as
    the plain buffer's stacks (float, ``[batch, n, 12, 84, 84]``), with no frame more."""
    from torchrl_sosf.experiments import builders
    from torchrl_sosf.experiments.config import ConfigError, validate

    validate(_doom_cfg(True, 250, sf_n_step=True))
    with pytest.raises(ConfigError, match="loss.sf_n_step must be false on Doom unless buffer"):
        validate(_doom_cfg(False, 250, sf_n_step=True))
    stacks = builders.make_replay_buffer(_doom_cfg(False, 250, sf_n_step=True))
    once = builders.make_replay_buffer(_doom_cfg(True, 250, sf_n_step=True))
    plain = builders.make_replay_buffer(_doom_cfg(True, 250))  # no window
    env = builders.make_env(_doom_cfg(True, 250).env, seed=0)
    try:
        n_step = NStepReturns(3, 0.99, observation_keys=["pixels"], path=True)
        for data in batches(env, 100, 400, postproc=n_step):
            stacks.extend(data.reshape(-1))
            once.extend(data.reshape(-1))
            plain.extend(data.exclude(("n_step", "path")).reshape(-1))
            assert_same(stacks, once, draws=2, batch_size=32)
    finally:
        env.close()
    batch = once.sample()
    path = batch["n_step", "path", "pixels"]
    assert path.dtype == torch.float32 and path.shape == (32, 3, 12, 84, 84)
    # the window's last stack that the return reaches is s_{t+k}: the n-step stack itself
    k = batch["n_step", "steps"].reshape(-1)
    last = path[torch.arange(32), k - 1]
    assert torch.equal(last, batch["n_step", "pixels"])
    assert once.frames_stored == plain.frames_stored  # the window adds ids, not frames


@pytest.mark.slow
def test_bench_replay_memory_runs(doom_cache, repo_root, capsys):
    """The memory benchmark: both buffers hold the same transitions; frame once <= 1/4."""
    import sys

    sys.path.insert(0, str(repo_root / "benchmarks"))
    import bench_replay_memory

    result = bench_replay_memory.main(["--size", "200", "--frames", "384", "--samples", "2"])
    out = capsys.readouterr().out
    assert "both buffers hold the same 200 transitions" in out
    assert "| frame once (FrameOnceReplayBuffer) |" in out and "preset=paper: 50,000" in out
    assert result["ratio"] <= 0.25 and result["frames_per_transition"] < 1.5
