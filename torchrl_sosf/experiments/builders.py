"""Builders that turn a :class:`TrainConfig` into stock TorchRL pieces."""

from __future__ import annotations

import os
from dataclasses import fields
from pathlib import Path
from typing import Any

import torch
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase
from torchrl.modules import EGreedyModule
from torchrl.objectives import HardUpdate, SoftUpdate
from torchrl.record.loggers import Logger, get_logger

from torchrl_sosf.data import FrameOnceReplayBuffer, NStepReturns, RareEventSampler
from torchrl_sosf.experiments.config import (
    AxesEnvConfig,
    ConfigError,
    DoomEnvConfig,
    EnvConfig,
    ReacherEnvConfig,
    TrainConfig,
    env_section,
)
from torchrl_sosf.experiments.update import Updater
from torchrl_sosf.modules import (
    GPIPolicy,
    PixelReplayTransform,
    SFValueOperator,
    make_sf_conv,
    make_sf_mlp,
)
from torchrl_sosf.objectives import SecondOrderSFLoss, SFRewardLoss

__all__ = [
    "resolve_device",
    "make_env",
    "make_model",
    "make_loss",
    "make_actor",
    "policy_of_task",
    "num_task_ids",
    "make_target_updater",
    "make_exploration",
    "annealed_values",
    "make_collector",
    "make_replay_buffer",
    "make_optimizers",
    "make_updater",
    "make_logger",
]


def resolve_device(name: str) -> torch.device:
    """``"auto"`` picks CUDA when available; other names are passed to torch.

    Examples:
        >>> resolve_device("cpu")
        device(type='cpu')
        >>> resolve_device("auto") == torch.device("cuda" if torch.cuda.is_available() else "cpu")
        True
    """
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
    """The environment named by ``cfg.name``, batched over ``num_envs`` copies.

    Examples:
        >>> env = make_env(AxesEnvConfig(num_envs=4), seed=0)
        >>> type(env).__name__, env.batch_size
        ('AxesEnv', torch.Size([4]))
        >>> env = make_env(AxesEnvConfig(variant="easy"), num_envs=2, seed=0)
        >>> env.rollout(3, break_when_any_done=False).shape  # [envs, time]
        torch.Size([2, 3])
    """
    if type(cfg) is EnvConfig:  # the common fields only: its env's class, with its defaults
        cfg = env_section(cfg)
    num_envs = cfg.num_envs if num_envs is None else num_envs
    if isinstance(cfg, (AxesEnvConfig, ReacherEnvConfig)):
        # natively batched envs, built from their section's fields; Reacher needs its extra
        import functools

        from torchrl_sosf import envs

        env_cls = envs.AxesEnv if isinstance(cfg, AxesEnvConfig) else envs.ReacherEnv
        factory = functools.partial(
            env_cls,
            **constructor_kwargs(cfg, env_cls),
            batch_size=(num_envs,),
            seed=seed,
            device=device,
        )
        # Axes is pure torch and cannot crash; MuJoCo can
        return factory() if cfg.name == "axes" else _restarting(cfg, factory)
    if isinstance(cfg, DoomEnvConfig):
        return _make_doom(cfg, num_envs=num_envs, seed=seed, device=device)
    raise ConfigError(f"env.name must be one of ('axes', 'reacher', 'doom') here, got {cfg.name!r}")


def constructor_kwargs(cfg: EnvConfig, env_cls: type) -> dict[str, Any]:
    """The fields of an env section that ``env_cls.__init__`` takes, by name
    (``variant``, ``max_steps``, an env's own options); the others configure the run
    around the env (``num_envs``, ``max_restarts``, ...).

    Examples:
        >>> from torchrl_sosf.envs import AxesEnv
        >>> sorted(constructor_kwargs(AxesEnvConfig(observation="paper"), AxesEnv))
        ['arena_scale', 'goals', 'max_steps', 'observation', 'random_prob', 'random_region', 'variant']
    """
    import inspect

    # __init__'s: the class's own signature is EnvBase's metaclass's (*args, **kwargs)
    takes = inspect.signature(env_cls.__init__).parameters  # type: ignore[misc]
    return {f.name: getattr(cfg, f.name) for f in fields(cfg) if f.name in takes}


def _restarting(cfg: EnvConfig, factory) -> EnvBase:
    """``factory()`` inside a :class:`RestartingEnv` (unless ``cfg.max_restarts == 0``)."""
    if cfg.max_restarts == 0:
        return factory()
    from torchrl_sosf.envs.restart import RestartingEnv

    return RestartingEnv(factory, max_restarts=cfg.max_restarts, step_timeout=cfg.step_timeout)


def doom_env_kwargs(cfg: DoomEnvConfig) -> dict[str, Any]:
    """The fields of the Doom section that are :class:`~torchrl_sosf.envs.doom.DoomEnv`
    arguments of the same name (the scenario options; docs/envs/doom.md, "Bring your own
    map"), as ``DoomEnv`` takes them. The rest of the section runs the games
    (``parallel``, ``threads``, ``max_steps``), picks the map (``scenario``, and
    ``door_mode`` for a built-in layout) or drives the spawn curriculum.

    Examples:
        >>> kwargs = doom_env_kwargs(DoomEnvConfig(spawn_regions=[[0, 0, 64, 64]]))
        >>> kwargs["spawn_regions"], kwargs["terminal_frame"], "door_mode" in kwargs
        ([(0.0, 0.0, 64.0, 64.0)], 'last', False)
    """
    from torchrl_sosf.envs.doom import DoomEnv

    out = constructor_kwargs(cfg, DoomEnv)
    out.pop("scenario")  # make_doom_env's first argument
    if out.get("spawn_regions") is not None:  # tuples of floats, as DoomEnv checks them
        out["spawn_regions"] = [tuple(map(float, r)) for r in out["spawn_regions"]]
    for key in ("goal_item_radius", "min_goal_distance"):
        out[key] = float(out[key])
    return out


def _make_doom(cfg: DoomEnvConfig, *, num_envs: int, seed: int | None, device) -> EnvBase:
    """``make_doom_env`` (uint8 pixels ``(12, 84, 84)``, ``max_steps`` per episode).

    One env is returned as is; ``num_envs > 1`` games run in one
    :class:`~torchrl_sosf.envs.doom.DoomBatchEnv` (stepped in one ``_step``, ``cfg.threads``
    games at once: the same observations, TorchRL's per-step cost paid once), or in a
    ``ParallelEnv`` (one process per game) with ``cfg.parallel``; game ``i`` is seeded
    ``seed + i``. A crashed game restarts the batch (``RestartingEnv``).
    The pixels stay ``uint8``: the pixel encoder divides by 255 and the replay
    buffer's :class:`PixelReplayTransform` converts sampled batches to float.
    """
    import functools

    from torchrl.envs import ParallelEnv

    from torchrl_sosf.envs.doom import SCENARIOS, DoomBatchEnv, make_doom_env

    scenario = doom_env_kwargs(cfg)
    builtin = SCENARIOS.get(cfg.scenario)
    if builtin is not None:  # a generated map: its layout, with the config's options
        scenario["layout"] = builtin.layout(**{k: getattr(cfg, k) for k in builtin.options})

    def factory(i: int, env_device):
        kwargs = {} if env_device is None else {"device": env_device}
        game = functools.partial(
            make_doom_env,
            cfg.scenario,
            **scenario,
            max_steps=cfg.max_steps,
            pixels_dtype=torch.uint8,
            fast=True,  # DoomStackEnv: the transform stack's observations, 1.6-2x faster
            seed=None if seed is None else seed + i,
            **kwargs,
        )
        # each game restarts on its own when it crashes or hangs (picklable for ParallelEnv)
        return functools.partial(_restarting, cfg, game)

    if num_envs == 1:
        return factory(0, device)()
    if not cfg.parallel:  # the games run on CPU; the env moves their outputs to `device`
        batch = functools.partial(
            DoomBatchEnv,
            num_envs,
            cfg.scenario,
            **scenario,
            max_steps=cfg.max_steps,
            pixels_dtype=torch.uint8,
            seed=seed,
            threads=min(cfg.threads, num_envs) or None,  # 0: DoomBatchEnv's default
            **({} if device is None else {"device": device}),
        )
        return _restarting(cfg, batch)
    return ParallelEnv(num_envs, [factory(i, None) for i in range(num_envs)], device=device)


NEWEST_FRAME_KEY = "pixels_newest"
"""The reconstruction target of ``model.reconstruct=newest`` (written on sampling)."""


def spawn_curriculum_limit(cfg: DoomEnvConfig, frames: int, full: float) -> float | None:
    """The goal's spawn-distance limit at ``frames`` (``None``: no limit).

    ``env.goal_distance_start`` at frame 0, growing linearly to ``full`` (the map's
    largest spawn distance) at ``env.goal_distance_frames``; from there on, and without
    a curriculum, ``None``.

    Examples:
        >>> cfg = DoomEnvConfig(goal_distance_start=200.0, goal_distance_frames=1000)
        >>> [spawn_curriculum_limit(cfg, f, full=1200.0) for f in (0, 500, 1000)]
        [200.0, 700.0, None]
        >>> spawn_curriculum_limit(DoomEnvConfig(), 0, full=1200.0) is None
        True
    """
    start, span = cfg.goal_distance_start, cfg.goal_distance_frames
    if start is None or frames >= span or start >= full:
        return None
    return start + (full - start) * frames / span


def apply_spawn_curriculum(cfg: EnvConfig, env: EnvBase | None, frames: int) -> float | None:
    """Sets the Doom training env's goal spawn limit for ``frames`` (see
    :func:`spawn_curriculum_limit`); a no-op without a curriculum, and where the env
    places no goal (``goal_spawn='map'``, a ``.wad``'s default: the map's own pickups or
    exit are the goal, ``preset=cpu`` then trains as it is). Returns the limit.

    Examples:
        >>> apply_spawn_curriculum(AxesEnvConfig(), None, 0) is None  # Axes: nothing to do
        True
    """
    if not isinstance(cfg, DoomEnvConfig) or cfg.goal_distance_start is None or env is None:
        return None
    game = getattr(env, "base_env", env)  # inside a RestartingEnv (a new one after a restart)
    first = game.games[0] if hasattr(game, "games") else game
    if first.goal_spawn != "random":  # the map's own goal (a .wad's default): nothing to place
        return None
    regions = first.spawn_regions
    corners = [(x, y) for r in regions for x in (r.x0, r.x1) for y in (r.y0, r.y1)]
    # in the env's metric (env.goal_distance_metric: a straight line or a walk through doors)
    full = max(first.goal_distance(a, b) for a in corners for b in corners)
    limit = spawn_curriculum_limit(cfg, frames, full)
    game.set_max_goal_distance(limit)
    return limit


def _observation_dim(env: EnvBase, key: str = "observation") -> int:
    spec = env.observation_spec.get(key, None)
    if spec is None:
        raise ConfigError(
            f"model.observation_key must name an entry of the env's observation_spec "
            f"{sorted(map(str, env.observation_spec.keys()))}, got {key!r}"
        )
    return int(spec.shape[-1])


def _num_actions(env: EnvBase) -> int:
    return int(env.full_action_spec[env.action_key].shape[-1])


def _is_pixel_env(env: EnvBase) -> bool:
    keys = env.observation_spec.keys()
    return "pixels" in keys and "observation" not in keys


def make_model(cfg: TrainConfig, env: EnvBase) -> SFValueOperator:
    """The paper's MLP SF model sized for ``env``'s observation and actions.

    Pixel envs (a ``"pixels"`` and no ``"observation"`` entry, i.e. Doom) get the
    conv model of Appendix D.3 (:func:`make_sf_conv`): its conv stacks follow
    ``model.name`` when it is ``linear`` / ``second_order``, else ``model.beta``.

    Examples:
        >>> from torchrl_sosf.modules import count_parameters
        >>> cfg = TrainConfig()
        >>> env = make_env(cfg.env, num_envs=4, seed=0)
        >>> model = make_model(cfg, env)
        >>> count_parameters(model)
        2084
        >>> model(env.reset())["action_value"].shape  # one value per env and action
        torch.Size([4, 4])
    """
    m = cfg.model
    # settings both factories take from the model config
    shared = dict(
        feature_dim=m.feature_dim,
        beta=m.beta,
        z_factor=m.z_factor,
        num_hidden=m.num_hidden,
        rank=m.rank,
        encoder_activation=m.encoder_activation,
        phi_norm=m.phi_norm,
        reconstruction=m.reconstruction,
    )
    if _is_pixel_env(env):
        if m.observation_key != "observation":
            raise ConfigError(
                "model.observation_key must be 'observation' for a pixel (Doom) model (it "
                f"reads 'pixels'), got {m.observation_key!r}"
            )
        if m.num_policies is not None:
            raise ConfigError(
                f"model.num_policies must be null for a pixel (Doom) model (the multi-task "
                f"heads are built for the MLP model only), got {m.num_policies!r}"
            )
        preset = (
            m.name
            if m.name in ("linear", "second_order")
            else ("linear" if m.beta == 0 else "second_order")
        )
        n_conv = 3 if preset == "linear" else 2
        n_deconv = 5 if preset == "linear" else 2
        strides = (
            {}
            if m.conv_strides == "dqn"
            else {
                "strides": (1,) * n_conv,
                "decoder_strides": (1,) * n_deconv,
                "decoder_padding": 0,
            }
        )
        return make_sf_conv(
            tuple(env.observation_spec["pixels"].shape[-3:]),
            _num_actions(env),
            preset=preset,
            in_keys=("pixels",),
            channels_last=m.channels_last,
            subpixel_decoder=m.subpixel_decoder,
            reconstruct=m.reconstruct,
            encoder_hidden=m.conv_hidden,
            encoder_hidden_activation=m.conv_hidden_activation,
            head_input=m.head_input,
            **shared,
            **strides,
        )
    if m.num_policies is not None:
        num_task_ids(env, at_least=m.num_policies)  # the env must say which task each step is
    obs_dim = _observation_dim(env, m.observation_key)
    return make_sf_mlp(
        obs_dim,
        _num_actions(env),
        encoder_hidden=m.encoder_hidden_factor * obs_dim,
        num_policies=m.num_policies,
        in_keys=(m.observation_key,),
        **shared,
    )


def num_task_ids(env: EnvBase, *, at_least: int = 1) -> int:
    """How many task ids ``env``'s ``"task_id"`` entry can take (its ``Categorical`` spec).

    Examples:
        >>> from torchrl_sosf.envs import AxesEnv
        >>> num_task_ids(AxesEnv(batch_size=(2,)))  # the 8 goals, train and test
        8
    """
    spec = env.observation_spec.get("task_id", None)
    n = getattr(getattr(spec, "space", None), "n", None)
    if n is None:
        raise ConfigError(
            "model.num_policies needs an env that writes a 'task_id' entry (int64, a "
            f"Categorical spec: AxesEnv does), but {type(env).__name__} has "
            f"{'none' if spec is None else type(spec).__name__}; set model.num_policies=null"
        )
    if n < at_least:
        raise ConfigError(f"model.num_policies must be <= the env's {n} task ids, got {at_least}")
    return int(n)


def make_loss(
    cfg: TrainConfig, model: SFValueOperator, *, env: EnvBase | None = None
) -> SecondOrderSFLoss | SFRewardLoss:
    """The loss of ``cfg.mode``, with ``loss.gamma`` and ``loss.loss_function``.

    ``train``: :class:`SecondOrderSFLoss` (the four losses, ``loss.terminal``).
    ``transfer`` (build it after loading the trained weights), by ``transfer.mode``:
    ``reward``: :class:`SFRewardLoss`, which re-initialises ``o``, ``L``, ``R`` to
    ``transfer.init_value`` (+ ``transfer.init_noise``) and freezes the rest of
    ``model``; a multi-task model (``model.num_policies``) instead keeps its trained
    rows and gets one new row per task id of ``env`` it lacks (Axes: rows 4..7 for the
    test goals). ``sf``: the same reset of ``o``, ``L``, ``R``, then
    :class:`SecondOrderSFLoss` with ``freeze_encoder=True``. ``finetune``:
    :class:`SecondOrderSFLoss` on the model as loaded.

    Examples:
        >>> cfg = TrainConfig()
        >>> env = make_env(cfg.env, num_envs=4, seed=0)
        >>> model = make_model(cfg, env)
        >>> loss = make_loss(cfg, model)
        >>> out = loss(env.rollout(5, model).reshape(-1))
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_lambda', 'loss_psi', 'loss_reconstruction', 'loss_reward']
        >>> cfg.mode = "transfer"
        >>> loss = make_loss(cfg, model)
        >>> o = model.reward.o  # 0.1 + N(0, 0.1^2) noise (transfer.init_noise)
        >>> type(loss).__name__, bool((o - 0.1).abs().max() < 0.6), bool((o == 0.1).all())
        ('SFRewardLoss', True, False)
        >>> list(loss(env.rollout(5, model).reshape(-1)).keys())
        ['loss_reward', 'reward_error']
        >>> cfg.transfer.mode = "sf"  # psi and Lambda learn too; the encoder is frozen
        >>> loss = make_loss(cfg, model)
        >>> sorted(k for k in loss(env.rollout(5, model).reshape(-1)).keys() if k[:5] == "loss_")
        ['loss_lambda', 'loss_psi', 'loss_reward']
        >>> any(p.requires_grad for p in model.encoder.parameters())
        False
    """
    if cfg.mode == "transfer" and cfg.transfer.mode != "reward":
        # sf: a fresh reward model, psi / Lambda keep learning on frozen features;
        # finetune: the whole checkpoint keeps learning (o and A included)
        init = {"init_value": cfg.transfer.init_value, "init_noise": cfg.transfer.init_noise}
        table = None
        if model.num_policies is not None:  # new reward rows; task t retrains policy t mod P
            new_rows = _new_task_rows(model, env)
            if new_rows:
                model.reward.add_tasks(new_rows, **init)
            table = policy_of_task(model)
        elif cfg.transfer.mode == "sf":
            model.reward.reinitialise_(**init)
        freeze = cfg.transfer.mode == "sf"
        return _sf_loss(cfg, model, freeze_encoder=freeze, policy_of_task=table)
    if cfg.mode == "transfer":
        # a multi-task model: one new reward row per new task id
        new_rows = _new_task_rows(model, env) if model.num_policies is not None else 0
        return SFRewardLoss(
            model,
            loss_function=cfg.loss.loss_function,
            init_value=cfg.transfer.init_value,
            init_noise=cfg.transfer.init_noise,
            num_new_tasks=new_rows,
        )
    return _sf_loss(cfg, model)


def _new_task_rows(model: SFValueOperator, env: EnvBase | None) -> int:
    """How many task ids of ``env`` a multi-task model's reward has no row for."""
    if env is None:
        raise ValueError("make_loss needs the env of a multi-task transfer (env=...)")
    return max(0, num_task_ids(env) - model.reward.num_tasks)


def policy_of_task(model: SFValueOperator) -> list[int]:
    """The policy each reward row of a multi-task transfer trains or acts with: row
    ``t``, policy ``t mod num_policies`` (Axes: test goal ``4 + k``, train goal ``k``).

    Examples:
        >>> from torchrl_sosf.modules import make_sf_mlp
        >>> model = make_sf_mlp(2, 4, feature_dim=8, num_policies=4)
        >>> _ = model.reward.add_tasks(4)  # rows 4..7 for the test goals
        >>> policy_of_task(model)
        [0, 1, 2, 3, 0, 1, 2, 3]
    """
    assert model.num_policies is not None and model.reward.num_tasks is not None
    return [t % model.num_policies for t in range(model.reward.num_tasks)]


def _sf_loss(
    cfg: TrainConfig,
    model: SFValueOperator,
    *,
    freeze_encoder: bool = False,
    policy_of_task: list[int] | None = None,
) -> SecondOrderSFLoss:
    """:class:`SecondOrderSFLoss` with the ``loss`` section's options."""
    loss = SecondOrderSFLoss(
        model,
        gamma=cfg.loss.gamma,
        loss_function=cfg.loss.loss_function,
        terminal=cfg.loss.terminal,
        td_trains_encoder=cfg.loss.td_trains_encoder,
        q_td_weight=cfg.loss.q_td_weight,
        double_q=cfg.loss.double_q,
        q_n_step=cfg.loss.n_steps > 1 and cfg.loss.q_td_weight > 0,
        sf_n_step=cfg.loss.sf_n_step,
        lagged_reward=cfg.loss.lagged_reward,
        reward_scale=cfg.loss.reward_scale,
        reconstruction_weight=cfg.loss.reconstruction_weight,
        reward_weight=cfg.loss.reward_weight,
        sf_td_weight=cfg.loss.sf_td_weight,
        reconstruction_batch=cfg.loss.reconstruction_batch or None,
        freeze_encoder=freeze_encoder,
        policy_of_task=policy_of_task,
    )
    if cfg.env.name == "doom" and cfg.model.reconstruct == "newest":
        # the decoder outputs the newest frame: PixelReplayTransform writes it
        loss.set_keys(reconstruction_target=NEWEST_FRAME_KEY)
    return loss


def make_actor(cfg: TrainConfig, model: SFValueOperator):
    """The greedy policy of a run: ``model``, or for a multi-task transfer a
    :class:`~torchrl_sosf.modules.GPIPolicy` over the training policies
    (``transfer.gpi=false``: the ablation, new task ``t`` acts with policy
    ``t mod num_policies`` alone; on Axes test goal ``4 + k`` with train goal ``k``).

    Examples:
        >>> from torchrl_sosf.envs import AxesEnv
        >>> cfg = TrainConfig(mode="transfer")
        >>> cfg.model.num_policies = 4
        >>> env = AxesEnv(batch_size=(2,), goals="test")
        >>> model = make_model(cfg, env)
        >>> _ = make_loss(cfg, model, env=env)  # rows 4..7 for the test goals
        >>> actor = make_actor(cfg, model)
        >>> type(actor).__name__, actor.num_tasks, actor(env.reset())["gpi_index"].shape
        ('GPIPolicy', 8, torch.Size([2, 4]))
        >>> cfg.transfer.gpi = False
        >>> make_actor(cfg, model).policy_of_task.tolist()
        [0, 1, 2, 3, 0, 1, 2, 3]
    """
    if cfg.mode != "transfer" or model.num_policies is None:
        return model
    table = None if cfg.transfer.gpi else policy_of_task(model)
    return GPIPolicy(model, policy_of_task=table)


def make_target_updater(cfg: TrainConfig, loss: SecondOrderSFLoss):
    """``HardUpdate`` every ``target.period_frames`` frames, or ``SoftUpdate``.

    Both count calls to ``step()``, i.e. gradient updates, so the frame period is
    converted with the configured updates per frame.

    Examples:
        >>> cfg = TrainConfig()
        >>> loss = make_loss(cfg, make_model(cfg, make_env(cfg.env, num_envs=1)))
        >>> type(make_target_updater(cfg, loss)).__name__
        'SoftUpdate'
        >>> cfg.target.kind = "hard"  # every 25,000 frames = 781 updates of 32 per 1,024 frames
        >>> updater = make_target_updater(cfg, loss)
        >>> type(updater).__name__, updater.value_network_update_interval
        ('HardUpdate', 781)
    """
    if cfg.target.kind == "soft":
        return SoftUpdate(loss, tau=cfg.target.tau)
    updates_per_frame = cfg.optim.updates_per_batch / cfg.collector.frames_per_batch
    interval = max(1, round(cfg.target.period_frames * updates_per_frame))
    return HardUpdate(loss, value_network_update_interval=interval)


def make_exploration(cfg: TrainConfig, model: SFValueOperator, *, frames: int | None = None):
    """``(policy, module)``: the actor (:func:`make_actor`: the operator, or a
    ``GPIPolicy`` in a multi-task transfer) followed by the ``exploration.kind`` module.

    ``egreedy``: TorchRL's ``EGreedyModule``; ``ez_greedy``:
    :class:`~torchrl_sosf.modules.EzGreedyModule` (random actions held for a
    zeta-distributed number of steps); ``lambda_<noise>``:
    :class:`~torchrl_sosf.modules.LambdaNoiseExploration`; ``variance_bonus``:
    :class:`~torchrl_sosf.modules.VarianceBonusExploration`. All anneal over
    ``exploration.annealing_frames`` (or ``frames``).

    Examples:
        >>> cfg = TrainConfig()
        >>> env = make_env(cfg.env, num_envs=4, seed=0)
        >>> model = make_model(cfg, env)
        >>> policy, explore = make_exploration(cfg, model)
        >>> type(explore).__name__, policy(env.reset())["action"].shape
        ('EGreedyModule', torch.Size([4, 4]))
        >>> cfg.exploration.kind = "lambda_gaussian"
        >>> type(make_exploration(cfg, model)[1]).__name__
        'LambdaNoiseExploration'
        >>> cfg.exploration.kind = "ez_greedy"
        >>> explore = make_exploration(cfg, model)[1]
        >>> type(explore).__name__, explore.mu, explore.max_duration
        ('EzGreedyModule', 2.0, 100)
        >>> cfg.exploration.kind = "lambda_gaussian"
        >>> cfg.model.beta = 0.0  # a linear SF model has no Lambda to perturb
        >>> make_exploration(cfg, make_model(cfg, env))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: exploration.kind must be 'egreedy' for a
        linear SF model (beta=0, no Lambda), got 'lambda_gaussian'
    """
    e = cfg.exploration
    actor = make_actor(cfg, model)
    if e.kind not in ("egreedy", "ez_greedy"):
        from torchrl_sosf.modules import LambdaNoiseExploration, VarianceBonusExploration

        if model.beta == 0:
            raise ConfigError(
                f"exploration.kind must be 'egreedy' for a linear SF model (beta=0, no "
                f"Lambda), got {e.kind!r}"
            )
        steps = int(e.annealing_frames if frames is None else frames)
        if e.kind == "variance_bonus":
            explore = VarianceBonusExploration(
                model,
                gamma=cfg.loss.gamma,
                kappa_init=float(e.kappa_init),
                kappa_end=float(e.kappa_end),
                annealing_num_steps=steps,
            )
        else:
            explore = LambdaNoiseExploration(
                actor,
                noise=e.kind.removeprefix("lambda_"),
                alpha_init=float(e.alpha_init),
                alpha_end=float(e.alpha_end),
                annealing_num_steps=steps,
            )
        return TensorDictSequential(actor, explore), explore
    schedule = dict(
        eps_init=float(e.eps_init),
        eps_end=float(e.eps_end),
        annealing_num_steps=int(e.annealing_frames if frames is None else frames),
    )
    if e.kind == "ez_greedy":
        from torchrl_sosf.modules import EzGreedyModule

        explore = EzGreedyModule(
            actor.action_spec, **schedule, mu=float(e.ez_mu), max_duration=int(e.ez_max_duration)
        )
    else:
        explore = EGreedyModule(actor.action_spec, **schedule)
    return TensorDictSequential(actor, explore), explore


def annealed_values(explore) -> dict[str, float]:
    """The exploration module's annealed strength, for logging: ``{"epsilon": ...}``,
    ``{"alpha": ...}`` or ``{"kappa": ...}``.

    Examples:
        >>> cfg = TrainConfig()
        >>> cfg.exploration.annealing_frames = 100  # 1.0 -> 0.1 over 100 frames
        >>> _, explore = make_exploration(cfg, make_model(cfg, make_env(cfg.env, num_envs=1)))
        >>> annealed_values(explore)
        {'epsilon': 1.0}
        >>> explore.step(50)
        >>> round(annealed_values(explore)["epsilon"], 3)
        0.55
    """
    if isinstance(explore, EGreedyModule):
        return {"epsilon": explore.eps.item()}
    return {explore.annealed_name: explore.annealed_value.item()}


def _worker_env(cfg: EnvConfig, num_envs: int, seed: int, device) -> EnvBase:
    # module level, so that ``functools.partial`` of it pickles into worker processes
    return make_env(cfg, num_envs=num_envs, seed=seed, device=device)


def make_n_step_returns(cfg: TrainConfig, model: SFValueOperator) -> NStepReturns | None:
    """The collector ``postproc`` of ``loss.n_steps > 1`` (``None`` for one-step TD):
    :class:`~torchrl_sosf.data.NStepReturns` over the model's observations, with
    ``loss.gamma``, whose entries ``loss_q`` bootstraps from (with ``loss.sf_n_step``,
    also the window's observations for the n-step psi / Lambda targets).

    Examples:
        >>> cfg = TrainConfig()
        >>> model = make_model(cfg, make_env(cfg.env, num_envs=1))
        >>> make_n_step_returns(cfg, model) is None
        True
        >>> cfg.loss.n_steps, cfg.loss.q_td_weight = 5, 1.0
        >>> postproc = make_n_step_returns(cfg, model)
        >>> postproc.n_steps, postproc.gamma, postproc.observation_keys
        (5, 0.99, ['observation'])
    """
    if cfg.loss.n_steps == 1:
        return None
    return NStepReturns(
        cfg.loss.n_steps,
        cfg.loss.gamma,
        observation_keys=list(model.observation_keys),
        path=cfg.loss.sf_n_step,
    )


def make_collector(
    cfg: TrainConfig,
    env: EnvBase | None,
    policy,
    *,
    total_frames: int,
    device=None,
    seed: int = 0,
    postproc=None,
):
    """The collector of ``cfg.collector.backend``; ``total_frames`` is rounded up to whole batches.

    * ``single``: one in-process ``Collector`` on ``env``;
    * ``multi_sync`` / ``multi_async``: ``Collector(num_collectors=N, sync=...)``, N worker
      processes, each with ``env.num_envs / N`` copies of the env (seeds ``seed + 1000 i``);
    * ``ray``: ``Collector(backend="ray")``, the same N workers as Ray actors
      (a local cluster, or ``ray.init(address=collector.ray_address)``).

    The workers build their own envs (``env`` is ignored); ``update_policy_weights_()``
    sends them the policy's parameters *and buffers* (so the annealed epsilon too).
    ``postproc`` (e.g. :func:`make_n_step_returns`'s) runs on each collected batch.

    Examples:
        >>> cfg = TrainConfig(env=AxesEnvConfig(num_envs=4))
        >>> cfg.collector.frames_per_batch = 16  # 4 steps of each of the 4 envs
        >>> env = make_env(cfg.env, seed=0)
        >>> policy, _ = make_exploration(cfg, make_model(cfg, env))
        >>> collector = make_collector(cfg, env, policy, total_frames=40)  # -> 3 batches
        >>> [batch.shape for batch in collector]  # [envs, time]
        [torch.Size([4, 4]), torch.Size([4, 4]), torch.Size([4, 4])]
        >>> collector.shutdown()
    """
    c = cfg.collector
    per_batch = c.frames_per_batch
    total_frames = -(-total_frames // per_batch) * per_batch
    if c.backend == "single":
        return Collector(
            env,
            policy,
            frames_per_batch=per_batch,
            total_frames=total_frames,
            device=device,
            postproc=postproc,
            # the SF policy is feed-forward: it needs no InitTracker / primers
            auto_register_policy_transforms=False,
        )
    import functools

    n = c.num_workers
    env_fns = [
        functools.partial(_worker_env, cfg.env, cfg.env.num_envs // n, seed + 1000 * i, "cpu")
        for i in range(n)
    ]
    kwargs = dict(
        frames_per_batch=per_batch,
        total_frames=total_frames,
        num_collectors=n,
        # sync: one batch = every worker's share, concatenated along the env dim;
        # async: one batch = frames_per_batch frames of one worker, the first ready (same
        # batch size, so the same updates per frame)
        sync=c.backend != "multi_async",
        postproc=postproc,
    )
    if c.backend in ("multi_sync", "multi_async"):
        if c.backend == "multi_sync":
            kwargs["cat_results"] = 0  # [envs, time], as from the single collector
        return Collector(
            env_fns, policy, device=device, auto_register_policy_transforms=False, **kwargs
        )
    ray_init: dict[str, object] = (
        {"address": c.ray_address}
        if c.ray_address
        else {
            "address": "local",
            "num_cpus": n,
            "include_dashboard": False,
        }
    )
    ray_init["ignore_reinit_error"] = True  # a second run in the same process reuses Ray
    collector = Collector(
        env_fns,
        policy,
        backend="ray",
        backend_options={
            "ray_init_config": ray_init,
            "remote_configs": {"num_cpus": 1, "memory": 1024**3},
            "collector_kwargs": {"auto_register_policy_transforms": False},
        },
        **kwargs,
    )
    collector.update_policy_weights_(policy)  # starts the weight sync to the actors
    return collector


def make_replay_buffer(cfg: TrainConfig, device="cpu") -> TensorDictReplayBuffer:
    """Uniform replay of ``buffer.size`` transitions, sampled ``optim.batch_size`` at a time
    (with ``buffer.terminal_fraction > 0``, that share of each batch among the terminated
    transitions: :class:`~torchrl_sosf.data.RareEventSampler`). With ``buffer.frame_once``
    (Doom) a :class:`~torchrl_sosf.data.FrameOnceReplayBuffer`: each frame stored once, the
    stacks of ``s``, ``s'`` and the n-step ``s_{t+k}`` rebuilt when sampled (the same
    batches for the same draws).

    Examples:
        >>> import logging
        >>> logging.getLogger("torchrl").setLevel(logging.WARNING)  # no storage INFO lines
        >>> cfg = TrainConfig()
        >>> cfg.optim.batch_size = 8
        >>> buffer = make_replay_buffer(cfg)
        >>> env = make_env(cfg.env, num_envs=4, seed=0)
        >>> _ = buffer.extend(env.rollout(5, break_when_any_done=False).reshape(-1))
        >>> len(buffer), buffer.sample().shape
        (20, torch.Size([8]))
    """
    # Uniform sampling: torchrl 0.14.1's C++ extension (needed by PrioritizedSampler)
    # does not load next to torch 2.13.
    # Doom: store uint8 pixels without the policy outputs, sample float pixels
    newest = NEWEST_FRAME_KEY if cfg.model.reconstruct == "newest" else None
    # (and the n-step observations of loss.n_steps > 1, the window's with loss.sf_n_step)
    n_step_keys = [("n_step", "pixels")] if cfg.loss.n_steps > 1 else []
    if cfg.loss.n_steps > 1 and cfg.loss.sf_n_step:
        n_step_keys.append(("n_step", "path", "pixels"))
    pixels = ["pixels", *n_step_keys]
    transform = PixelReplayTransform(pixels, newest_key=newest) if cfg.env.name == "doom" else None
    # buffer.terminal_fraction: a share of each batch among the terminated transitions
    # (Doom: the goal), drawn by RareEventSampler; 0 keeps torchrl's uniform sampler
    fraction = cfg.buffer.terminal_fraction
    sampler = RareEventSampler(("next", "terminated"), fraction) if fraction > 0 else None
    parts = dict(
        storage=LazyTensorStorage(cfg.buffer.size, device=device),
        sampler=sampler,
        batch_size=cfg.optim.batch_size,
        transform=transform,
    )
    if cfg.buffer.frame_once:  # the n-step s_{t+k} is s' of transition t + k - 1
        # (the window's s_{t+j+1}: s' of transition t + min(j, k - 1))
        shifted = {key: ("n_step", "steps") for key in n_step_keys}
        return FrameOnceReplayBuffer(**parts, shifted_keys=shifted)
    return TensorDictReplayBuffer(**parts)


def make_optimizers(
    cfg: TrainConfig, loss: SecondOrderSFLoss | SFRewardLoss, lr: float
) -> dict[str, torch.optim.Optimizer]:
    """One Adam per parameter group (alternating) or a single one (joint).

    A loss with one parameter group (:class:`SFRewardLoss`, transfer) always gets
    the single ``"all"`` Adam.

    Examples:
        >>> cfg = TrainConfig()
        >>> model = make_model(cfg, make_env(cfg.env, num_envs=1))
        >>> list(make_optimizers(cfg, make_loss(cfg, model), lr=1e-3))
        ['all']
        >>> cfg.optim.update_scheme = "alternating"
        >>> list(make_optimizers(cfg, make_loss(cfg, model), lr=1e-3))
        ['features', 'successor']
        >>> cfg.mode = "transfer"  # only o, L, R: one group
        >>> list(make_optimizers(cfg, make_loss(cfg, model), lr=1e-3))
        ['all']
    """
    groups = loss.parameter_groups()
    kwargs = {"lr": lr, "eps": cfg.optim.adam_eps, "fused": cfg.optim.fused or None}
    if len(groups) == 1 or cfg.optim.update_scheme == "joint":
        params = [p for group in groups.values() for p in group]
        return {"all": torch.optim.Adam(params, **kwargs)}
    return {name: torch.optim.Adam(params, **kwargs) for name, params in groups.items()}


def make_updater(
    cfg: TrainConfig,
    loss: SecondOrderSFLoss | SFRewardLoss,
    *,
    model: torch.nn.Module | None = None,
) -> Updater:
    """The training loop's one gradient update for ``loss``: its optimisers
    (:func:`make_optimizers` at ``optim.lr``, times ``transfer.lr_factor`` in a transfer
    run), ``optim.max_grad_norm``
    clipping, the target updater (:func:`make_target_updater`; none for an
    :class:`SFRewardLoss`: reward-only transfer bootstraps nothing) and
    ``optim.compile``. ``model``: its parameter names go first in the error messages.

    The optimisers and the target updater are ``updater.optimizers`` and
    ``updater.target_updater`` (what a checkpoint saves).

    Examples:
        >>> cfg = TrainConfig()
        >>> env = make_env(cfg.env, num_envs=4, seed=0)
        >>> model = make_model(cfg, env)
        >>> update = make_updater(cfg, make_loss(cfg, model), model=model)
        >>> list(update.optimizers), type(update.target_updater).__name__, update.max_grad_norm
        (['all'], 'SoftUpdate', 10.0)
        >>> batch = env.rollout(8, model, break_when_any_done=False).reshape(-1)
        >>> sorted(k for k in update(batch, step=0).keys() if k.startswith("loss_"))
        ['loss_lambda', 'loss_psi', 'loss_reconstruction', 'loss_reward']
        >>> cfg.mode = "transfer"  # transfer.mode=reward: SFRewardLoss, no target network
        >>> update = make_updater(cfg, make_loss(cfg, model))  # lr 1e-3 x transfer.lr_factor 2
        >>> update.target_updater is None, update.optimizers["all"].param_groups[0]["lr"]
        (True, 0.002)
    """
    target_updater = None if isinstance(loss, SFRewardLoss) else make_target_updater(cfg, loss)
    lr = cfg.optim.lr * (cfg.transfer.lr_factor if cfg.mode == "transfer" else 1.0)
    optimizers = make_optimizers(cfg, loss, lr)
    param_names = {id(p): n for n, p in loss.named_parameters()}
    if model is not None:  # readable names first
        param_names.update({id(p): n for n, p in model.named_parameters()})
    return Updater(
        loss,
        optimizers,
        max_grad_norm=cfg.optim.max_grad_norm,
        target_updater=target_updater,
        param_names=param_names,
        compile=cfg.optim.compile,
    )


def make_logger(cfg: TrainConfig, output_dir: Path, name: str) -> Logger | None:
    """The TorchRL logger of ``logger.backend``, writing under ``output_dir / "logs"``.

    ``None`` for ``backend="none"`` (``metrics.csv`` is written either way).

    Examples:
        >>> import tempfile
        >>> from torchrl_sosf.experiments.config import LoggerConfig
        >>> logger = make_logger(TrainConfig(), Path(tempfile.mkdtemp()), "demo")
        >>> type(logger).__name__, logger.exp_name
        ('CSVLogger', 'demo')
        >>> make_logger(TrainConfig(logger=LoggerConfig(backend="none")), Path("."), "demo") is None
        True
    """
    backend = cfg.logger.backend
    if backend == "none":
        return None
    kwargs = {}
    if backend == "wandb":
        os.environ.setdefault("WANDB_MODE", cfg.logger.wandb_mode)
        kwargs = {
            "wandb_kwargs": {
                "project": cfg.logger.project,
                "offline": cfg.logger.wandb_mode == "offline",
            }
        }
    return get_logger(backend, logger_name=str(output_dir / "logs"), experiment_name=name, **kwargs)
