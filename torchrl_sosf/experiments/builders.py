"""Builders that turn a :class:`TrainConfig` into stock TorchRL pieces."""

from __future__ import annotations

import os
from pathlib import Path

import torch
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase
from torchrl.modules import EGreedyModule
from torchrl.objectives import HardUpdate, SoftUpdate
from torchrl.record.loggers import Logger, get_logger

from torchrl_sosf.experiments.config import ConfigError, EnvConfig, TrainConfig
from torchrl_sosf.modules import SFValueOperator, make_sf_mlp
from torchrl_sosf.objectives import SecondOrderSFLoss

__all__ = [
    "resolve_device",
    "make_env",
    "make_model",
    "make_loss",
    "make_target_updater",
    "make_exploration",
    "make_collector",
    "make_replay_buffer",
    "make_optimizers",
    "make_logger",
]


def resolve_device(name: str) -> torch.device:
    """``"auto"`` picks CUDA when available; other names are passed to torch."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device must be 'cpu' or 'auto' on this machine (no CUDA), got {name!r}")
    return device


def make_env(
    cfg: EnvConfig,
    *,
    num_envs: int | None = None,
    seed: int | None = None,
    device: torch.device | str | None = None,
) -> EnvBase:
    """The environment named by ``cfg.name``, batched over ``num_envs`` copies."""
    num_envs = cfg.num_envs if num_envs is None else num_envs
    if cfg.name == "axes":
        from torchrl_sosf.envs import AxesEnv

        return AxesEnv(
            batch_size=(num_envs,),
            variant=cfg.variant,
            goals=cfg.goals,
            max_steps=cfg.max_steps,
            seed=seed,
            device=device,
        )
    if cfg.name == "reacher":
        from torchrl_sosf.envs import ReacherEnv

        return ReacherEnv(
            batch_size=(num_envs,),
            variant=cfg.variant,
            goals=cfg.goals,
            max_steps=cfg.max_steps,
            seed=seed,
            device=device,
        )
    raise ConfigError(f"env.name must be one of ('axes', 'reacher') here, got {cfg.name!r}")


def _observation_dim(env: EnvBase) -> int:
    spec = env.observation_spec["observation"]
    return int(spec.shape[-1])


def _num_actions(env: EnvBase) -> int:
    return int(env.full_action_spec[env.action_key].shape[-1])


def make_model(cfg: TrainConfig, env: EnvBase) -> SFValueOperator:
    """The paper's MLP SF model sized for ``env``'s observation and actions."""
    m = cfg.model
    return make_sf_mlp(
        _observation_dim(env),
        _num_actions(env),
        feature_dim=m.feature_dim,
        beta=m.beta,
        z_factor=m.z_factor,
        num_hidden=m.num_hidden,
        rank=m.rank,
        encoder_activation=m.encoder_activation,
        reconstruction=m.reconstruction,
    )


def make_loss(cfg: TrainConfig, model: SFValueOperator) -> SecondOrderSFLoss:
    return SecondOrderSFLoss(
        model, gamma=cfg.loss.gamma, loss_function=cfg.loss.loss_function
    )


def make_target_updater(cfg: TrainConfig, loss: SecondOrderSFLoss):
    """``HardUpdate`` every ``target.period_frames`` frames, or ``SoftUpdate``.

    Both count calls to ``step()``, i.e. gradient updates, so the frame period is
    converted with the configured updates per frame.
    """
    if cfg.target.kind == "soft":
        return SoftUpdate(loss, tau=cfg.target.tau)
    updates_per_frame = cfg.optim.updates_per_batch / cfg.collector.frames_per_batch
    interval = max(1, round(cfg.target.period_frames * updates_per_frame))
    return HardUpdate(loss, value_network_update_interval=interval)


def make_exploration(
    cfg: TrainConfig, model: SFValueOperator, *, eps_init=None, eps_end=None, frames=None
):
    """``(policy, EGreedyModule)``: the operator followed by epsilon-greedy."""
    e = cfg.exploration
    explore = EGreedyModule(
        model.action_spec,
        eps_init=float(e.eps_init if eps_init is None else eps_init),
        eps_end=float(e.eps_end if eps_end is None else eps_end),
        annealing_num_steps=int(e.annealing_frames if frames is None else frames),
    )
    return TensorDictSequential(model, explore), explore


def make_collector(cfg: TrainConfig, env: EnvBase, policy, *, total_frames: int, device=None):
    """A single-process ``Collector``; ``total_frames`` is rounded up to whole batches."""
    per_batch = cfg.collector.frames_per_batch
    return Collector(
        env,
        policy,
        frames_per_batch=per_batch,
        total_frames=-(-total_frames // per_batch) * per_batch,
        device=device,
        # the SF policy is feed-forward: it needs no InitTracker / primers
        auto_register_policy_transforms=False,
    )


def make_replay_buffer(cfg: TrainConfig, device="cpu") -> TensorDictReplayBuffer:
    # Uniform sampling: torchrl 0.14.1's C++ extension (needed by PrioritizedSampler)
    # does not load next to torch 2.13.
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(cfg.buffer.size, device=device),
        batch_size=cfg.optim.batch_size,
    )


def make_optimizers(
    cfg: TrainConfig, loss: SecondOrderSFLoss, lr: float
) -> dict[str, torch.optim.Optimizer]:
    """One Adam per parameter group (alternating) or a single one (joint)."""
    groups = loss.parameter_groups()
    if loss.transfer or cfg.optim.update_scheme == "joint":
        params = [p for group in groups.values() for p in group]
        return {"all": torch.optim.Adam(params, lr=lr, eps=cfg.optim.adam_eps)}
    return {
        name: torch.optim.Adam(params, lr=lr, eps=cfg.optim.adam_eps)
        for name, params in groups.items()
    }


def make_logger(cfg: TrainConfig, output_dir: Path, name: str) -> Logger | None:
    backend = cfg.logger.backend
    if backend == "none":
        return None
    kwargs = {}
    if backend == "wandb":
        os.environ.setdefault("WANDB_MODE", cfg.logger.wandb_mode)
        kwargs = {"project": cfg.logger.project, "offline": cfg.logger.wandb_mode == "offline"}
    return get_logger(backend, logger_name=str(output_dir / "logs"), experiment_name=name, **kwargs)
