"""Structured (dataclass) configs of the training and transfer runs, and their validation.

Hydra merges the YAML files of ``examples/configs`` into these dataclasses, so an
unknown key or a value of the wrong type fails before any work starts;
:func:`validate` then checks ranges and choices and names the offending field.
Defaults follow Appendix D of the paper.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any, Optional

__all__ = [
    "ConfigError",
    "EnvConfig",
    "ModelConfig",
    "LossConfig",
    "OptimConfig",
    "TargetConfig",
    "CollectorConfig",
    "ExplorationConfig",
    "BufferConfig",
    "EvalConfig",
    "LoggerConfig",
    "TransferConfig",
    "TrainConfig",
    "validate",
    "register_configs",
]


class ConfigError(ValueError):
    """A config value outside its allowed range; the message names the field.

    A ``ValueError``, so callers that catch bad arguments in general catch it too.

    Examples:
        >>> try:
        ...     validate(TrainConfig(env=EnvConfig(name="atari")))
        ... except ValueError as err:
        ...     print(type(err).__name__, err)
        ConfigError env.name must be one of ('axes', 'reacher', 'doom'), got 'atari'
    """


@dataclass
class EnvConfig:
    """Which environment, and how many copies run side by side.

    Examples:
        >>> cfg = EnvConfig(variant="easy", num_envs=8)
        >>> cfg.name, cfg.goals, cfg.max_steps
        ('axes', 'train', 25)
        >>> validate(TrainConfig(env=EnvConfig(name="reacher", random_region="x>0")))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: env.random_region must be null unless
        env.name is 'axes' (half-random Axes), got 'x>0'
    """

    name: str = "axes"  # axes | reacher | doom
    variant: str = "hard"  # easy | hard (Axes, Reacher)
    goals: str = "train"  # train | test (transfer uses the test goals)
    num_envs: int = 64  # batch size of the (natively batched) env
    max_steps: int = 25  # episode time limit (Axes: 25, Reacher: 150)
    parallel: bool = (
        False  # doom with num_envs > 1: ParallelEnv (one process each) instead of SerialEnv
    )
    random_region: Optional[str] = None  # Axes only: null | "x>0" (half-random Axes, Section 4.5)
    random_prob: float = 0.5  # probability that an action in the random region is replaced
    # fault tolerance (torchrl_sosf.envs.RestartingEnv): rebuild a crashed / hung simulator
    max_restarts: int = 100  # give up (re-raise) after this many restarts; 0: no wrapper
    step_timeout: Optional[float] = None  # seconds before a step/reset counts as hung (None: never)
    # Reacher only (ReacherEnv; defaults: the paper-literal env, env=reacher sets 3 / centred / true)
    action_repeat: int = 1  # Metaworld steps per env step
    action_scale: float = 0.01  # mocap metres per step and unit of action
    observation_norm: str = "none"  # none | centred
    observe_mocap: bool = False  # append the hidden mocap target's offset from the hand


@dataclass
class ModelConfig:
    """The SF model (``make_sf_mlp``); ``beta=0`` is the linear SF baseline.

    Examples:
        >>> linear = ModelConfig(name="linear", beta=0.0)
        >>> linear.feature_dim, linear.reconstruction
        (8, True)
        >>> validate(TrainConfig(model=ModelConfig(beta=-1.0)))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: model.beta must be a number >= 0
        (0: linear SF, 1: second-order), got -1.0
    """

    name: str = "second_order"
    beta: float = 1.0
    feature_dim: int = 8  # z
    z_factor: int = (
        1  # psi / Lambda hidden width = z_factor * z (1: the paper's 2,100 params on Axes)
    )
    num_hidden: int = 2  # hidden layers of the psi / Lambda pathways
    rank: Optional[int] = None  # inner dim f of A = L R^T (None: f = z)
    encoder_activation: str = "relu"  # relu | tanh | elu | none
    # 0: one-layer encoder Linear(obs, z) (Section 4's weak encoder); k > 0: one ReLU
    # hidden layer of k x the observation size before it (Appendix D: "double the raw state size")
    encoder_hidden_factor: int = 0
    reconstruction: bool = True  # decoder + reconstruction loss
    # pixel (Doom) model only: "dqn" strides (4, 2, 1) or "one" (stride 1 everywhere,
    # the reading of Appendix D.3 that matches the paper's 343M parameters)
    conv_strides: str = "dqn"


@dataclass
class LossConfig:
    """Discount and TD loss of :class:`~torchrl_sosf.objectives.SecondOrderSFLoss`.

    Examples:
        >>> LossConfig()
        LossConfig(gamma=0.99, loss_function='l2')
        >>> validate(TrainConfig(loss=LossConfig(loss_function="huber")))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: loss.loss_function must be one of
        ('l2', 'l1', 'smooth_l1'), got 'huber'
    """

    gamma: float = 0.99
    loss_function: str = "l2"  # l2 | l1 | smooth_l1


@dataclass
class OptimConfig:
    """Adam, the batch size and how many gradient steps each collected batch gets.

    Examples:
        >>> cfg = OptimConfig()
        >>> cfg.lr, cfg.batch_size, cfg.update_scheme
        (0.001, 256, 'joint')
        >>> validate(TrainConfig(optim=OptimConfig(lr=0.0)))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: optim.lr must be a number > 0, got 0.0
    """

    # Appendix D.1 uses 2.5e-4 (with far more frames); 1e-3 reaches the same scores
    # within this default budget of 300k frames (docs/concepts.md#hyper-parameters).
    lr: float = 1e-3
    adam_eps: float = 1e-8
    fused: bool = True  # fused Adam kernel: many small parameter tensors, less Python per step
    batch_size: int = 256
    updates_per_batch: int = 32  # gradient steps per collected batch (1 per 32 frames)
    # "joint": one optimiser on the sum of the four losses (the gradient routing
    # keeps psi/Lambda losses off the encoder either way);
    # "alternating": (psi, Lambda) and (encoder, decoder, o, A) take turns (Section 3.2).
    update_scheme: str = "joint"
    max_grad_norm: Optional[float] = 10.0


@dataclass
class TargetConfig:
    """Target network: Polyak averaging (``soft``) or a periodic copy (``hard``).

    Examples:
        >>> TargetConfig(kind="hard").period_frames
        25000
        >>> validate(TrainConfig(target=TargetConfig(tau=1.0)))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: target.tau must be in (0, 1), got 1.0
    """

    kind: str = "soft"  # soft | hard
    period_frames: int = 25_000  # hard: copy online -> target every this many frames
    tau: float = 0.01  # soft: target <- (1 - tau) * target + tau * online, every update


@dataclass
class CollectorConfig:
    """How many frames, in batches of how many, collected by which backend.

    Examples:
        >>> cfg = CollectorConfig(total_frames=20_000)
        >>> cfg.frames_per_batch, cfg.backend
        (1024, 'single')
        >>> validate(TrainConfig(collector=CollectorConfig(frames_per_batch=1000)))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: collector.frames_per_batch must be a
        multiple of env.num_envs (64), got 1000
    """

    total_frames: int = 300_000
    frames_per_batch: int = 1_024  # = num_envs x steps per env per batch
    init_random_frames: int = 5_000  # frames collected before the first update (eps is ~1 then)
    # single: one in-process Collector; multi_sync / multi_async: Collector(num_collectors=N)
    # worker processes; ray: Collector(backend="ray") (needs the `ray` extra)
    backend: str = "single"
    num_workers: int = 2  # collector processes of the multi_* / ray backends
    ray_address: Optional[str] = (
        None  # ray: None starts a local cluster, else ray.init(address=...)
    )


@dataclass
class ExplorationConfig:
    """The exploration module and the schedule its strength is annealed on.

    Examples:
        >>> cfg = ExplorationConfig(kind="lambda_gaussian")
        >>> cfg.alpha_init, cfg.alpha_end, cfg.annealing_frames
        (2.0, 0.1, 250000)
        >>> validate(TrainConfig(exploration=ExplorationConfig(eps_init=0.05)))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: exploration.eps_end must be <=
        exploration.eps_init (epsilon only decays), got 0.1
    """

    # egreedy | lambda_uniform | lambda_gaussian | lambda_per_entry (LambdaNoiseExploration,
    # Section 4.6) | variance_bonus (VarianceBonusExploration, docs/exploration.md)
    kind: str = "egreedy"
    eps_init: float = 1.0
    eps_end: float = 0.1  # Appendix D.1 (Axes); 0.05 on Reacher
    annealing_frames: int = 250_000  # Appendix D (all kinds anneal over this many frames)
    alpha_init: float = 2.0  # lambda_*: noise scale of eps in Lambda_hat = (1 + eps) Lambda
    alpha_end: float = 0.1
    kappa_init: float = 1.0  # variance_bonus: weight of the reward-std bonus
    kappa_end: float = 0.0


@dataclass
class BufferConfig:
    """Capacity (transitions) of the replay buffer.

    Examples:
        >>> BufferConfig().size
        100000
        >>> validate(TrainConfig(buffer=BufferConfig(size=0)))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: buffer.size must be a positive integer,
        got 0
    """

    size: int = 100_000  # uniform sampling: PrioritizedSampler is unavailable with torch 2.13


@dataclass
class EvalConfig:
    """Periodic greedy evaluation on a separate copy of the env.

    Examples:
        >>> EvalConfig(interval_frames=0).steps  # 0: only the final evaluation
        100
        >>> validate(TrainConfig(eval=EvalConfig(interval_frames=-1)))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: eval.interval_frames must be an
        integer >= 0, got -1
    """

    interval_frames: int = 25_000  # greedy evaluation every this many frames (0: off)
    num_envs: int = 64
    steps: int = 100  # steps per env of each evaluation rollout


@dataclass
class LoggerConfig:
    """The TorchRL logger the scalars go to (``metrics.csv`` is always written).

    Examples:
        >>> LoggerConfig(backend="none").project
        'torchrl-sosf'
        >>> validate(TrainConfig(logger=LoggerConfig(backend="mlflow")))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: logger.backend must be one of
        ('csv', 'tensorboard', 'wandb', 'none'), got 'mlflow'
    """

    backend: str = "csv"  # csv | tensorboard | wandb | none
    project: str = "torchrl-sosf"
    wandb_mode: str = "offline"


@dataclass
class TransferConfig:
    """Transfer (Appendix E): re-learn only ``o`` and ``A`` on the test goals.

    Examples:
        >>> cfg = TrainConfig(mode="transfer")
        >>> cfg.transfer = TransferConfig(checkpoint="runs/train/checkpoint.pt")
        >>> validate(cfg)
        >>> cfg.transfer.init_value, cfg.transfer.lr_factor
        (0.1, 2.0)
        >>> validate(TrainConfig(mode="transfer"))
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: transfer.checkpoint must be the path of
        a training checkpoint when mode=transfer, got None
    """

    checkpoint: Optional[str] = None  # path to a training run's checkpoint.pt
    init_value: float = 0.1  # o, L, R re-initialised to this constant
    init_noise: float = 0.0  # optional noise that breaks the L/R symmetry
    lr_factor: float = 2.0


@dataclass
class TrainConfig:
    """A whole run: one sub-config per concern plus the run-control fields.

    Fields can be set by construction or by assignment (Hydra merges YAML into it the
    same way); :func:`validate` checks the result as a whole.

    Examples:
        >>> cfg = TrainConfig(seed=3, logger=LoggerConfig(backend="none"))
        >>> cfg.env.num_envs = 8
        >>> cfg.collector.frames_per_batch = 256
        >>> validate(cfg)
        >>> cfg.mode, cfg.seed, cfg.model.beta
        ('train', 3, 1.0)
        >>> cfg.env.num_envs = 100
        >>> validate(cfg)
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: collector.frames_per_batch must be a
        multiple of env.num_envs (100), got 256
    """

    env: EnvConfig = field(default_factory=EnvConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    target: TargetConfig = field(default_factory=TargetConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    exploration: ExplorationConfig = field(default_factory=ExplorationConfig)
    buffer: BufferConfig = field(default_factory=BufferConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    transfer: TransferConfig = field(default_factory=TransferConfig)
    mode: str = "train"  # train | transfer
    seed: int = 0
    device: str = "cpu"  # cpu | cuda | cuda:N | auto
    output_dir: Optional[str] = None  # None: Hydra's run dir, else runs/<time>
    metric_window: int = (
        1_000  # "mean reward per step over the last N steps" (episode returns: N steps per env)
    )
    progress: bool = True  # tqdm progress bar
    progress_position: int = 0  # tqdm row, when several runs share a terminal
    checkpoint_interval_frames: int = 50_000
    resume: bool = False  # continue the run in output_dir from its checkpoint (fresh start if none)
    on_nonfinite: str = (
        "stop"  # non-finite loss / gradient: stop (keep the last good checkpoint) | skip the batch
    )


_CHOICES: dict[str, tuple[Any, ...]] = {
    "env.name": ("axes", "reacher", "doom"),
    "env.variant": ("easy", "hard"),
    "env.goals": ("train", "test"),
    "model.encoder_activation": ("relu", "tanh", "elu", "none"),
    "model.conv_strides": ("dqn", "one"),
    "loss.loss_function": ("l2", "l1", "smooth_l1"),
    "optim.update_scheme": ("alternating", "joint"),
    "target.kind": ("hard", "soft"),
    "logger.backend": ("csv", "tensorboard", "wandb", "none"),
    "logger.wandb_mode": ("offline", "online", "disabled"),
    "mode": ("train", "transfer"),
    "env.random_region": (None, "x>0"),
    "env.observation_norm": ("none", "centred"),
    "exploration.kind": (
        "egreedy",
        "lambda_uniform",
        "lambda_gaussian",
        "lambda_per_entry",
        "variance_bonus",
    ),
}

_POSITIVE_INTS = (
    "env.num_envs",
    "env.max_steps",
    "env.action_repeat",
    "model.feature_dim",
    "model.z_factor",
    "optim.batch_size",
    "optim.updates_per_batch",
    "target.period_frames",
    "collector.total_frames",
    "collector.frames_per_batch",
    "exploration.annealing_frames",
    "buffer.size",
    "eval.num_envs",
    "eval.steps",
    "metric_window",
    "checkpoint_interval_frames",
)
_NON_NEGATIVE_INTS = (
    "model.num_hidden",
    "model.encoder_hidden_factor",
    "collector.init_random_frames",
    "eval.interval_frames",
)
_UNIT_INTERVAL = ("exploration.eps_init", "exploration.eps_end", "env.random_prob")
# run control: resume, numerical guards, collector backends, env restarts
_RUN_CHOICES: dict[str, tuple[Any, ...]] = {
    "collector.backend": ("single", "multi_sync", "multi_async", "ray"),
    "on_nonfinite": ("stop", "skip"),
}
_BOOLS = ("resume", "env.parallel", "env.observe_mocap")


def _get(cfg: Any, path: str) -> Any:
    value = cfg
    for part in path.split("."):
        value = value[part] if isinstance(value, dict) else getattr(value, part)
    return value


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def validate(cfg: Any) -> None:
    """Checks ranges and choices of a :class:`TrainConfig` (or an equivalent DictConfig).

    Raises:
        ConfigError: naming the first bad field, its allowed values and the value got.

    Examples:
        >>> validate(TrainConfig())
        >>> bad = TrainConfig()
        >>> bad.loss.gamma = 1.0
        >>> validate(bad)
        Traceback (most recent call last):
        ...
        torchrl_sosf.experiments.config.ConfigError: loss.gamma must be in [0, 1), got 1.0
    """

    def fail(path: str, allowed: str) -> None:
        raise ConfigError(f"{path} must be {allowed}, got {_get(cfg, path)!r}")

    for path, choices in _CHOICES.items():
        if _get(cfg, path) not in choices:
            fail(path, f"one of {choices}")
    for path in _POSITIVE_INTS:
        value = _get(cfg, path)
        if not _is_int(value) or value <= 0:
            fail(path, "a positive integer")
    for path in _NON_NEGATIVE_INTS:
        value = _get(cfg, path)
        if not _is_int(value) or value < 0:
            fail(path, "an integer >= 0")
    for path in _UNIT_INTERVAL:
        value = _get(cfg, path)
        if not _is_number(value) or not 0.0 <= value <= 1.0:
            fail(path, "in [0, 1]")
    gamma = _get(cfg, "loss.gamma")
    if not _is_number(gamma) or not 0.0 <= gamma < 1.0:
        fail("loss.gamma", "in [0, 1)")
    beta = _get(cfg, "model.beta")
    if not _is_number(beta) or beta < 0:
        fail("model.beta", "a number >= 0 (0: linear SF, 1: second-order)")
    rank = _get(cfg, "model.rank")
    if rank is not None and (not _is_int(rank) or rank <= 0):
        fail("model.rank", "a positive integer or null")
    for path in ("optim.lr", "optim.adam_eps", "transfer.lr_factor", "env.action_scale"):
        value = _get(cfg, path)
        if not _is_number(value) or value <= 0:
            fail(path, "a number > 0")
    grad = _get(cfg, "optim.max_grad_norm")
    if grad is not None and (not _is_number(grad) or grad <= 0):
        fail("optim.max_grad_norm", "a number > 0 or null")
    tau = _get(cfg, "target.tau")
    if not _is_number(tau) or not 0.0 < tau < 1.0:
        fail("target.tau", "in (0, 1)")
    if _get(cfg, "exploration.eps_end") > _get(cfg, "exploration.eps_init"):
        fail("exploration.eps_end", "<= exploration.eps_init (epsilon only decays)")
    for name in ("alpha", "kappa"):
        for end in ("init", "end"):
            value = _get(cfg, f"exploration.{name}_{end}")
            if not _is_number(value) or value < 0:
                fail(f"exploration.{name}_{end}", "a number >= 0")
        if _get(cfg, f"exploration.{name}_end") > _get(cfg, f"exploration.{name}_init"):
            fail(f"exploration.{name}_end", f"<= exploration.{name}_init (it only decays)")
    if _get(cfg, "env.random_region") is not None and _get(cfg, "env.name") != "axes":
        fail("env.random_region", "null unless env.name is 'axes' (half-random Axes)")
    if _get(cfg, "env.name") != "reacher":
        for path, default in (
            ("env.action_repeat", 1),
            ("env.action_scale", 0.01),
            ("env.observation_norm", "none"),
            ("env.observe_mocap", False),
        ):
            if _get(cfg, path) != default:
                fail(path, f"{default!r} unless env.name is 'reacher'")
    if _get(cfg, "collector.frames_per_batch") % _get(cfg, "env.num_envs"):
        fail(
            "collector.frames_per_batch",
            f"a multiple of env.num_envs ({_get(cfg, 'env.num_envs')})",
        )
    device = _get(cfg, "device")
    if not isinstance(device, str) or not (
        device in ("cpu", "cuda", "auto") or device.startswith("cuda:")
    ):
        fail("device", "one of 'cpu', 'cuda', 'cuda:N', 'auto'")
    for path, choices in _RUN_CHOICES.items():
        if _get(cfg, path) not in choices:
            fail(path, f"one of {choices}")
    for path in _BOOLS:
        if not isinstance(_get(cfg, path), bool):
            fail(path, "true or false")
    workers = _get(cfg, "collector.num_workers")
    if not _is_int(workers) or workers <= 0:
        fail("collector.num_workers", "a positive integer")
    restarts = _get(cfg, "env.max_restarts")
    if not _is_int(restarts) or restarts < 0:
        fail("env.max_restarts", "an integer >= 0 (0: no restarts)")
    timeout = _get(cfg, "env.step_timeout")
    if timeout is not None and (not _is_number(timeout) or timeout <= 0):
        fail("env.step_timeout", "a number of seconds > 0 or null")
    backend = _get(cfg, "collector.backend")
    if backend != "single":
        if _get(cfg, "env.num_envs") % workers:
            fail(
                "env.num_envs",
                f"a multiple of collector.num_workers ({workers}) with backend={backend}",
            )
        if _get(cfg, "collector.frames_per_batch") % workers:
            fail("collector.frames_per_batch", f"a multiple of collector.num_workers ({workers})")
    if backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            fail(
                "collector.backend",
                "'single', 'multi_sync' or 'multi_async' where ray is not installed "
                "(pip install 'torchrl-sosf[ray]')",
            )
    if _get(cfg, "mode") == "transfer" and not _get(cfg, "transfer.checkpoint"):
        fail("transfer.checkpoint", "the path of a training checkpoint when mode=transfer")


def as_dict(cfg: Any) -> dict:
    """Plain nested dict of a dataclass config (for saving next to the results).

    Examples:
        >>> as_dict(LossConfig())
        {'gamma': 0.99, 'loss_function': 'l2'}
        >>> d = as_dict(TrainConfig())
        >>> d["env"]["num_envs"], d["optim"]["lr"]
        (64, 0.001)
    """
    if is_dataclass(cfg):
        return {f.name: as_dict(getattr(cfg, f.name)) for f in fields(cfg)}
    return cfg


def register_configs() -> None:
    """Registers :class:`TrainConfig` with Hydra's ConfigStore as ``train_schema``.

    Examples:
        >>> from hydra.core.config_store import ConfigStore
        >>> register_configs()
        >>> "train_schema.yaml" in ConfigStore.instance().list("")
        True
        >>> sorted(ConfigStore.instance().list("model"))
        ['model_schema.yaml']
    """
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    cs.store(group="model", name="model_schema", node=ModelConfig)
    cs.store(group="env", name="env_schema", node=EnvConfig)
