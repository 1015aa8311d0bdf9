"""The training / transfer loop, on stock TorchRL pieces.

``Collector`` -> ``TensorDictReplayBuffer(LazyTensorStorage)`` -> ``SecondOrderSFLoss``
-> Adam -> ``HardUpdate``/``SoftUpdate``, with an ``EGreedyModule`` annealed per
frame, periodic greedy evaluation, a TorchRL logger, a tqdm bar, a metrics CSV and
atomic checkpoints. ``examples/train.py`` and ``examples/transfer.py`` call
:func:`run`; so does the reproduction command.
"""

from __future__ import annotations

import collections
import csv
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from tqdm.auto import tqdm

from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.config import ModelConfig, TrainConfig, as_dict, validate
from torchrl_sosf.experiments.episodes import EpisodeReturns
from torchrl_sosf.modules import count_parameters

__all__ = [
    "RunResult", "run", "save_checkpoint", "load_checkpoint", "evaluate", "evaluate_episodes",
]

# columns of metrics.csv besides the per-batch ones (absent before learning starts)
_LOGGED_LOSS_KEYS = (
    "loss_psi", "loss_lambda", "loss_reward", "loss_reconstruction",
    "td_error", "td_error_psi", "td_error_lambda", "lambda_trace", "reward_error", "psi_norm",
)


@dataclass
class RunResult:
    """What a run produced: its score and where it wrote its files."""

    output_dir: Path
    score: float  # mean reward per step over the last `metric_window` training steps
    eval_score: float  # greedy evaluation, mean reward per step (nan if never evaluated)
    frames: int
    num_parameters: int
    checkpoint: Path
    metrics: Path
    # mean return of the episodes that ended in the last `metric_window` steps of each env,
    # and of the greedy evaluation's finished episodes (nan if none finished)
    episode_return: float = math.nan
    eval_episode_return: float = math.nan


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """Writes ``state`` atomically: a crash mid-write leaves the old file intact."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        torch.save(state, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"transfer.checkpoint: no checkpoint at {str(path)!r}")
    return torch.load(path, map_location="cpu", weights_only=False)


@torch.no_grad()
def evaluate_episodes(model, env, steps: int) -> tuple[float, float]:
    """Greedy rollout of ``steps`` steps of each env: (mean reward per step, mean return
    of the episodes that finished in it; nan if none did).

    Examples:
        >>> import math
        >>> from torchrl_sosf.envs import AxesEnv
        >>> from torchrl_sosf.modules import make_sf_mlp
        >>> env = AxesEnv(batch_size=(4,), variant="hard", seed=0)
        >>> model = make_sf_mlp(4, 4, feature_dim=8, beta=1.0)
        >>> per_step, episode_return = evaluate_episodes(model, env, steps=60)
        >>> per_step < 0 and (math.isnan(episode_return) or episode_return < 0)
        True
    """
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(steps, policy=model, break_when_any_done=False)
    returns = EpisodeReturns(window=rollout.numel())
    returns.update(rollout if rollout.dim() > 1 else rollout.unsqueeze(0))
    return rollout["next", "reward"].mean().item(), returns.mean()


def evaluate(model, env, steps: int) -> float:
    """Mean reward per step of the greedy policy over ``steps`` steps of each env."""
    return evaluate_episodes(model, env, steps)[0]


def _default_output_dir(cfg: TrainConfig) -> Path:
    try:
        from hydra.core.hydra_config import HydraConfig

        return Path(HydraConfig.get().runtime.output_dir)
    except (ImportError, ValueError):
        stamp = time.strftime("%Y%m%d-%H%M%S")
        return Path("runs") / f"{stamp}_{cfg.mode}_{cfg.env.name}-{cfg.env.variant}_{cfg.model.name}"


def _to_config(cfg: Any) -> TrainConfig:
    if isinstance(cfg, TrainConfig):
        return cfg
    return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(TrainConfig), cfg))


def _check_finite(out: TensorDictBase, step: int) -> None:
    for key, value in out.items():
        if key.startswith("loss_") and not torch.isfinite(value).all():
            raise FloatingPointError(
                f"{key} became non-finite ({value.item()}) at update {step}; the run "
                "stopped and the last checkpoint was kept. Try a lower optim.lr or "
                "optim.max_grad_norm."
            )


def run(cfg: TrainConfig | Any) -> RunResult:
    """Trains (``cfg.mode == "train"``) or transfers (``"transfer"``) one model."""
    cfg = _to_config(cfg)
    validate(cfg)
    transfer = cfg.mode == "transfer"
    checkpoint = None
    if transfer:
        checkpoint = load_checkpoint(cfg.transfer.checkpoint)
        # architecture and observation come from the trained model, whatever the CLI says
        trained = checkpoint["config"]
        cfg.model = ModelConfig(**trained["model"])
        cfg.env.name, cfg.env.variant = trained["env"]["name"], trained["env"]["variant"]
    torch.manual_seed(cfg.seed)
    device = builders.resolve_device(cfg.device)
    output_dir = Path(cfg.output_dir) if cfg.output_dir else _default_output_dir(cfg)
    output_dir.mkdir(parents=True, exist_ok=True)
    (output_dir / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.structured(cfg)))

    # -- environment, model, loss -------------------------------------------------
    env = builders.make_env(cfg.env, seed=cfg.seed, device=device)
    eval_env = builders.make_env(
        cfg.env, num_envs=cfg.eval.num_envs, seed=cfg.seed + 10_000, device=device
    )
    model = builders.make_model(cfg, env).to(device)
    num_parameters = count_parameters(model)
    loss = builders.make_loss(cfg, model)
    lr = cfg.optim.lr
    if transfer:
        model.load_state_dict(checkpoint["model"])
        loss.transfer_mode(init_value=cfg.transfer.init_value, init_noise=cfg.transfer.init_noise)
        lr = lr * cfg.transfer.lr_factor
    target_updater = None if transfer else builders.make_target_updater(cfg, loss)
    optimizers = builders.make_optimizers(cfg, loss, lr)
    group_losses = {name: loss.GROUP_LOSSES.get(name) for name in optimizers}
    groups = loss.parameter_groups()
    clip_groups = {
        name: list(groups.values()) if name == "all" else [groups[name]] for name in optimizers
    }
    policy, explore = builders.make_exploration(cfg, model)
    collector = builders.make_collector(
        cfg, env, policy, total_frames=cfg.collector.total_frames, device=device
    )
    buffer = builders.make_replay_buffer(cfg, device=device)
    run_name = f"{cfg.mode}_{cfg.env.name}-{cfg.env.variant}_{cfg.model.name}_seed{cfg.seed}"
    logger = builders.make_logger(cfg, output_dir, run_name)
    tqdm.write(
        f"[torchrl-sosf] {cfg.mode} {cfg.model.name} (beta={cfg.model.beta}, "
        f"z={cfg.model.feature_dim}) on {cfg.env.name}-{cfg.env.variant}/{cfg.env.goals}: "
        f"{num_parameters:,} parameters; output in {output_dir}"
    )

    # -- loop ---------------------------------------------------------------------
    metrics_path = output_dir / "metrics.csv"
    ckpt_path = output_dir / "checkpoint.pt"
    window: collections.deque[float] = collections.deque(maxlen=cfg.metric_window)
    frames = updates = 0
    next_eval = cfg.eval.interval_frames if cfg.eval.interval_frames else math.inf
    next_ckpt = cfg.checkpoint_interval_frames
    eval_score = eval_return = float("nan")
    # episodes that ended in the last `metric_window` steps of each env: a window of
    # `metric_window` frames would often hold none when the envs truncate in lockstep
    episodes = EpisodeReturns(cfg.metric_window * cfg.env.num_envs)
    start = time.perf_counter()
    pbar = tqdm(
        total=cfg.collector.total_frames, unit="frame", disable=not cfg.progress,
        desc=f"{cfg.mode} {cfg.env.variant} {cfg.model.name} s{cfg.seed}", dynamic_ncols=True,
        position=cfg.progress_position, leave=cfg.progress_position == 0,
    )

    def state() -> dict[str, Any]:
        return {
            "model": model.state_dict(),
            "loss": loss.state_dict(),
            "optimizers": {k: o.state_dict() for k, o in optimizers.items()},
            "exploration": explore.state_dict(),
            "frames": frames,
            "updates": updates,
            "config": as_dict(cfg),
        }

    with open(metrics_path, "w", newline="") as metrics_file:
        writer = None
        for data in collector:
            n = data.numel()
            frames += n
            explore.step(n)
            # time-major so that the window holds the most recent steps
            window.extend(data["next", "reward"].transpose(0, 1).reshape(-1).tolist())
            episodes.update(data)
            buffer.extend(data.reshape(-1))

            sums: dict[str, float] = collections.defaultdict(float)
            last: dict[str, float] = {}
            if frames >= cfg.collector.init_random_frames:
                for step in range(cfg.optim.updates_per_batch):
                    batch = buffer.sample().to(device)
                    # monitoring values only for the update whose values are logged
                    loss.diagnostics = step == cfg.optim.updates_per_batch - 1
                    out = loss(batch)
                    _check_finite(out, updates)
                    name = list(optimizers)[updates % len(optimizers)]
                    keys = group_losses[name] or [k for k in out.keys() if k.startswith("loss_")]
                    total = sum(out[k] for k in keys if k in out.keys())
                    optim = optimizers[name]
                    optim.zero_grad(set_to_none=True)
                    total.backward()
                    if cfg.optim.max_grad_norm is not None:
                        # clip each loss group on its own: with one global norm the
                        # large TD gradients would shrink the reward-model's steps
                        for params in clip_groups[name]:
                            torch.nn.utils.clip_grad_norm_(params, cfg.optim.max_grad_norm)
                    optim.step()
                    if target_updater is not None:
                        target_updater.step()
                    updates += 1
                    for k, v in out.items():
                        if k.startswith("loss_"):
                            sums[k] += v.item()
                        else:  # diagnostics: from the last update of the batch
                            last[k] = v.item()
            collector.update_policy_weights_()

            row: dict[str, Any] = {
                "frames": frames,
                "updates": updates,
                "train/reward_per_step": sum(window) / len(window),
                "train/batch_reward_per_step": data["next", "reward"].mean().item(),
                "train/episode_return": episodes.mean(),
                **{f"train/{k}": v for k, v in builders.annealed_values(explore).items()},
                "train/fps": frames / (time.perf_counter() - start),
            }
            steps_done = cfg.optim.updates_per_batch if sums else 0
            for k, v in sums.items():
                row[f"train/{k}"] = v / steps_done
            for k, v in last.items():
                row[f"train/{k}"] = v
            if frames >= next_eval or frames >= cfg.collector.total_frames:
                eval_score, eval_return = evaluate_episodes(model, eval_env, cfg.eval.steps)
                next_eval += cfg.eval.interval_frames
            row["eval/reward_per_step"] = eval_score
            row["eval/episode_return"] = eval_return
            if writer is None:  # columns fixed by the first row (+ losses absent before learning)
                fields = sorted(
                    set(row) | {f"train/{k}" for k in _LOGGED_LOSS_KEYS},
                    key=lambda k: (k != "frames", k != "updates", k),
                )
                writer = csv.DictWriter(metrics_file, fieldnames=fields, extrasaction="ignore")
                writer.writeheader()
            writer.writerow(row)
            metrics_file.flush()
            if logger is not None:
                for k, v in row.items():
                    if k != "frames" and isinstance(v, float) and math.isfinite(v):
                        logger.log_scalar(k, v, step=frames)
            if frames >= next_ckpt:
                save_checkpoint(ckpt_path, state())
                next_ckpt += cfg.checkpoint_interval_frames
            pbar.update(n)
            pbar.set_postfix(
                r_step=f"{row['train/reward_per_step']:.3f}",
                **{k: f"{v:.2f}" for k, v in builders.annealed_values(explore).items()},
                eval=f"{eval_score:.3f}",
            )
    pbar.close()
    collector.shutdown()
    save_checkpoint(ckpt_path, state())
    score = sum(window) / len(window)
    result = RunResult(
        output_dir=output_dir,
        score=score,
        eval_score=eval_score,
        frames=frames,
        num_parameters=num_parameters,
        checkpoint=ckpt_path,
        metrics=metrics_path,
        episode_return=episodes.mean(),
        eval_episode_return=eval_return,
    )
    summary = {
        "score_reward_per_step_last_window": score,
        "metric_window": cfg.metric_window,
        "eval_reward_per_step": eval_score,
        "episode_return_last_window": episodes.mean(),
        "eval_episode_return": eval_return,
        "frames": frames,
        "updates": updates,
        "num_parameters": num_parameters,
        "wall_time_s": time.perf_counter() - start,
        "seed": cfg.seed,
        "mode": cfg.mode,
        "env": as_dict(cfg.env),
        "model": as_dict(cfg.model),
    }
    (output_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    return result
