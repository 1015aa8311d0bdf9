"""Helpers shared by the tests that train tiny runs and kill them (not a test module)."""

from __future__ import annotations

import pytest

from torchrl_sosf.experiments import builders


def tiny_config(out, **overrides):
    """A 1,024-frame Axes run into ``out`` (16 envs, 2 updates of 32 per 128-frame batch,
    an evaluation every 512 frames, a checkpoint every 256), then ``overrides``."""
    from torchrl_sosf.experiments.config import TrainConfig

    cfg = TrainConfig()
    cfg.output_dir, cfg.progress, cfg.logger.backend, cfg.seed = str(out), False, "none", 1
    cfg.env.num_envs, cfg.collector.frames_per_batch = 16, 128
    cfg.collector.total_frames, cfg.collector.init_random_frames = 1024, 256
    cfg.optim.updates_per_batch, cfg.optim.batch_size = 2, 32
    cfg.eval.interval_frames, cfg.eval.num_envs, cfg.eval.steps = 512, 4, 5
    cfg.exploration.annealing_frames = 512
    cfg.checkpoint_interval_frames = 256
    set_fields(cfg, overrides)
    return cfg


def set_fields(cfg, overrides: dict) -> None:
    """Sets dotted config fields in place: ``{"collector.total_frames": 512, "resume": True}``."""
    for path, value in overrides.items():
        section, _, name = path.rpartition(".")
        obj = cfg
        for part in section.split(".") if section else ():
            obj = getattr(obj, part)
        setattr(obj, name, value)


def die_at_batch(monkeypatch: pytest.MonkeyPatch, k: int) -> None:
    """Makes the next runs' replay buffers raise ``KeyboardInterrupt`` at their ``k``-th
    ``extend``: the run dies after collecting batch ``k``, before its updates. Calling it
    again replaces the previous ``k`` (the wrapper always wraps the real builder)."""
    make_buffer = getattr(builders.make_replay_buffer, "_real", builders.make_replay_buffer)

    def make(*args, **kwargs):
        rb = make_buffer(*args, **kwargs)
        calls, extend = [0], rb.extend

        def extend_or_die(data):
            calls[0] += 1
            if calls[0] == k:
                raise KeyboardInterrupt
            return extend(data)

        rb.extend = extend_or_die
        return rb

    make._real = make_buffer  # type: ignore[attr-defined]
    monkeypatch.setattr(builders, "make_replay_buffer", make)


def signal_at_batch(monkeypatch: pytest.MonkeyPatch, k: int, signum: int) -> None:
    """Makes the next runs send ``signum`` to this process at their ``k``-th replay-buffer
    ``extend`` (after collecting batch ``k``, before its updates), through the real signal
    machinery: the run's handler sees it as it would a Ctrl-C. Calling it again replaces
    the previous ``k``."""
    import os

    make_buffer = getattr(builders.make_replay_buffer, "_real", builders.make_replay_buffer)

    def make(*args, **kwargs):
        rb = make_buffer(*args, **kwargs)
        calls, extend = [0], rb.extend

        def extend_and_signal(data):
            calls[0] += 1
            if calls[0] == k:
                os.kill(os.getpid(), signum)
            return extend(data)

        rb.extend = extend_and_signal
        return rb

    make._real = make_buffer  # type: ignore[attr-defined]
    monkeypatch.setattr(builders, "make_replay_buffer", make)
