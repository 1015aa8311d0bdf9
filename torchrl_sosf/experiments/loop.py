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

from torchrl_sosf.envs.restart import RESTART_KEY
from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.checkpoint import (
    load_checkpoint,
    load_run_checkpoint,
    save_checkpoint,
    save_run_checkpoint,
)
from torchrl_sosf.experiments.config import (
    ConfigError,
    ModelConfig,
    TrainConfig,
    as_dict,
    check_resumable,
    validate,
)
from torchrl_sosf.experiments.episodes import EpisodeReturns
from torchrl_sosf.modules import count_parameters

__all__ = [
    "RunResult",
    "NonFiniteError",
    "run",
    "save_checkpoint",
    "load_checkpoint",
    "evaluate",
    "evaluate_episodes",
]

# columns of metrics.csv besides the per-batch ones (absent before learning starts)
_LOGGED_LOSS_KEYS = (
    "loss_psi",
    "loss_lambda",
    "loss_reward",
    "loss_reconstruction",
    "td_error",
    "td_error_psi",
    "td_error_lambda",
    "lambda_trace",
    "reward_error",
    "psi_norm",
)


@dataclass
class RunResult:
    """What a run produced: its score and where it wrote its files.

    :func:`run` returns one (its example shows a real run); the episode returns stay
    ``nan`` when no episode ended in the window.

    Examples:
        >>> out = Path("runs/demo")
        >>> result = RunResult(
        ...     output_dir=out, score=-0.3, eval_score=-0.2, frames=4096, num_parameters=2084,
        ...     checkpoint=out / "checkpoint.pt", metrics=out / "metrics.csv",
        ... )
        >>> result.frames, result.checkpoint.name, math.isnan(result.episode_return)
        (4096, 'checkpoint.pt', True)
    """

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
    """Mean reward per step of the greedy policy over ``steps`` steps of each env.

    The first value of :func:`evaluate_episodes`.

    Examples:
        >>> from torchrl_sosf.envs import AxesEnv
        >>> from torchrl_sosf.modules import make_sf_mlp
        >>> model = make_sf_mlp(4, 4, feature_dim=8, beta=1.0)
        >>> def make_env():
        ...     return AxesEnv(batch_size=(4,), variant="hard", seed=0)
        >>> score = evaluate(model, make_env(), steps=30)
        >>> score == evaluate_episodes(model, make_env(), steps=30)[0]
        True
        >>> score < 0  # the reward is minus the distance to the goal
        True
    """
    return evaluate_episodes(model, env, steps)[0]


def _default_output_dir(cfg: TrainConfig) -> Path:
    try:
        from hydra.core.hydra_config import HydraConfig

        return Path(HydraConfig.get().runtime.output_dir)
    except (ImportError, ValueError):
        stamp = time.strftime("%Y%m%d-%H%M%S")
        return (
            Path("runs") / f"{stamp}_{cfg.mode}_{cfg.env.name}-{cfg.env.variant}_{cfg.model.name}"
        )


def _to_config(cfg: Any) -> TrainConfig:
    if isinstance(cfg, TrainConfig):
        return cfg
    return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(TrainConfig), cfg))


class NonFiniteError(FloatingPointError):
    """A loss, gradient or parameter became NaN/inf; the message names it and the step.

    :func:`run` raises it with ``on_nonfinite="stop"``; being a ``FloatingPointError``,
    it is caught by code that handles numerical errors in general.

    Examples:
        >>> try:
        ...     raise NonFiniteError("non-finite loss: loss_psi (nan) at update 7 (frame 8,192)")
        ... except FloatingPointError as err:
        ...     print(type(err).__name__, err)
        NonFiniteError non-finite loss: loss_psi (nan) at update 7 (frame 8,192)
    """


def _nonfinite_losses(out: TensorDictBase) -> list[str]:
    return [
        f"{k} ({out[k].item()})"
        for k in out.keys()
        if k.startswith("loss_") and not torch.isfinite(out[k]).all()
    ]


def _env_generator(env) -> torch.Generator | None:
    """The torch.Generator of a pure-torch env (Axes), whose state a checkpoint can hold."""
    # the env's own attribute only: batched envs forward getattr to their (maybe closed) workers
    rng = vars(env).get("rng") if env is not None else None
    return rng if isinstance(rng, torch.Generator) else None


def _time_major(x: torch.Tensor, batch_dims: int) -> torch.Tensor:
    # collector batches are [envs, time]: the window must hold the most recent steps last
    return x.transpose(0, 1) if batch_dims == 2 else x


def _restore_metrics(path: Path, num_rows: int) -> list[str] | None:
    """Cuts ``metrics.csv`` back to the checkpoint's first ``num_rows`` rows; returns its columns.

    (Counting rows, not reading their frames: a kill can leave a half-written last line.)
    """
    if not path.is_file():
        return None
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        fields = reader.fieldnames
        rows = [r for _, r in zip(range(num_rows), reader)]
    if not fields:
        return None
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)
    return list(fields)


def run(cfg: TrainConfig | Any) -> RunResult:
    """Trains (``cfg.mode == "train"``) or transfers (``"transfer"``) one model.

    With ``cfg.resume`` and a checkpoint in ``cfg.output_dir`` the run continues from it
    (see docs/scaling.md for what is restored and what is bit-for-bit).

    Examples:
        A tiny run (2,048 frames, under a second on a CPU):

        >>> import json, tempfile
        >>> from torchrl_sosf.experiments.config import (
        ...     BufferConfig, CollectorConfig, EnvConfig, EvalConfig, LoggerConfig, OptimConfig,
        ... )
        >>> cfg = TrainConfig(
        ...     env=EnvConfig(num_envs=8),
        ...     collector=CollectorConfig(
        ...         total_frames=2048, frames_per_batch=256, init_random_frames=512
        ...     ),
        ...     optim=OptimConfig(batch_size=64, updates_per_batch=4),
        ...     buffer=BufferConfig(size=4096),
        ...     eval=EvalConfig(interval_frames=0, num_envs=8, steps=25),
        ...     logger=LoggerConfig(backend="none"),
        ...     metric_window=200,
        ...     progress=False,
        ...     output_dir=tempfile.mkdtemp(),
        ... )
        >>> result = run(cfg)
        [torchrl-sosf] train second_order (beta=1.0, z=8) on axes-hard/train: 2,084 parameters;
        output in ...
        >>> result.frames, result.num_parameters
        (2048, 2084)
        >>> result.score <= 0 and result.eval_score <= 0  # rewards are minus distances
        True
        >>> len(result.metrics.read_text().splitlines())  # header + one row per batch
        9
        >>> load_checkpoint(result.checkpoint)["frames"]
        2048
        >>> summary = json.loads((result.output_dir / "summary.json").read_text())
        >>> summary["updates"]  # 4 per batch from frame 512 on: 7 batches
        28
    """
    cfg = _to_config(cfg)
    validate(cfg)
    transfer = cfg.mode == "transfer"
    output_dir = Path(cfg.output_dir) if cfg.output_dir else _default_output_dir(cfg)
    checkpoint = None
    if transfer:
        checkpoint = load_checkpoint(cfg.transfer.checkpoint)
        # architecture and observation come from the trained model, whatever the CLI says
        trained = checkpoint["config"]
        cfg.model = ModelConfig(**trained["model"])
        cfg.env.name, cfg.env.variant = trained["env"]["name"], trained["env"]["variant"]
    resumed = None
    if cfg.resume:
        resumed = load_run_checkpoint(output_dir)  # state only; the buffer comes later
        if resumed is not None and "resume" not in resumed:
            raise ConfigError(
                f"resume: {output_dir / 'checkpoint.pt'} holds no resume state (written by an "
                "older version?); use another output_dir"
            )
        if resumed is None:
            tqdm.write(f"[torchrl-sosf] resume: no checkpoint in {output_dir}, starting a new run")
        else:
            check_resumable(resumed["config"], cfg, output_dir)
    torch.manual_seed(cfg.seed)
    device = builders.resolve_device(cfg.device)
    output_dir.mkdir(parents=True, exist_ok=True)
    (output_dir / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.structured(cfg)))

    # -- environment, model, loss -------------------------------------------------
    env = builders.make_env(cfg.env, seed=cfg.seed, device=device)
    eval_env = builders.make_env(
        cfg.env, num_envs=cfg.eval.num_envs, seed=cfg.seed + 10_000, device=device
    )
    model = builders.make_model(cfg, env).to(device)
    if transfer:  # the trained weights first: the transfer loss then resets o and A
        model.load_state_dict(checkpoint["model"])
    num_parameters = count_parameters(model)
    loss = builders.make_loss(cfg, model)  # SFRewardLoss in transfer mode
    lr = cfg.optim.lr
    if transfer:
        lr = lr * cfg.transfer.lr_factor
    target_updater = None if transfer else builders.make_target_updater(cfg, loss)
    optimizers = builders.make_optimizers(cfg, loss, lr)
    group_losses = {name: loss.GROUP_LOSSES.get(name) for name in optimizers}
    groups = loss.parameter_groups()
    clip_groups = {
        name: list(groups.values()) if name == "all" else [groups[name]] for name in optimizers
    }
    named_params = {id(p): n for n, p in loss.named_parameters()}
    named_params.update({id(p): n for n, p in model.named_parameters()})  # readable names first
    optim_params = {
        name: [p for g in o.param_groups for p in g["params"]] for name, o in optimizers.items()
    }
    policy, explore = builders.make_exploration(cfg, model)
    frames = updates = skipped = restarted = rows_written = 0
    if resumed is not None:
        model.load_state_dict(resumed["model"])
        loss.load_state_dict(resumed["loss"])
        for name, optim in optimizers.items():
            optim.load_state_dict(resumed["optimizers"][name])
        explore.load_state_dict(resumed["exploration"])
        if target_updater is not None:
            target_updater.load_state_dict(resumed["target_updater"])
        frames, updates = resumed["frames"], resumed["updates"]
    if cfg.collector.backend != "single":
        env.close(
            raise_if_closed=False
        )  # it only gave the model its specs: workers build their own
        env = None
    # a resumed run collects only what is left (rounded up to whole batches)
    remaining = cfg.collector.total_frames - frames
    collector = (
        None
        if remaining <= 0
        else builders.make_collector(
            cfg,
            env,
            policy,
            total_frames=remaining,
            device=device,
            seed=cfg.seed,
        )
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
    window: collections.deque[float] = collections.deque(maxlen=cfg.metric_window)
    next_eval = cfg.eval.interval_frames if cfg.eval.interval_frames else math.inf
    next_ckpt = cfg.checkpoint_interval_frames
    eval_score = eval_return = float("nan")
    # episodes that ended in the last `metric_window` steps of each env: a window of
    # `metric_window` frames would often hold none when the envs truncate in lockstep
    episodes = EpisodeReturns(cfg.metric_window * cfg.env.num_envs)
    fields = None
    if resumed is not None:
        r = resumed["resume"]
        load_run_checkpoint(output_dir, buffer)
        window.extend(r["window"])
        next_eval, next_ckpt, eval_score = r["next_eval"], r["next_ckpt"], r["eval_score"]
        eval_return = r.get("eval_return", float("nan"))
        if r.get("episodes") is not None:
            episodes.load_state_dict(r["episodes"])
        skipped, restarted = r["nonfinite_skipped"], r["restarted_transitions"]
        for e, key in ((env, "env_rng"), (eval_env, "eval_env_rng")):
            rng = _env_generator(e)
            if rng is not None and r.get(key) is not None:
                rng.set_state(r[key])
        if collector is not None and env is not None and r.get("carrier") is not None:
            # mid-episode state of the single collector (private fields: TorchRL's own
            # load_state_dict starts fresh trajectories, which breaks the equivalence)
            collector._carrier = r["carrier"].to(collector._carrier.device)
            collector._traj_pool.load_state_dict(r["traj_pool"])
        rows_written = r["metrics_rows"]
        fields = _restore_metrics(metrics_path, rows_written)
        tqdm.write(
            f"[torchrl-sosf] resumed from {output_dir / 'checkpoint.pt'} at frame {frames:,}"
        )
        torch.set_rng_state(r["torch_rng"])  # last: nothing may draw from it after this
    start_frames, saved_frames = frames, frames if resumed is not None else -1
    start = time.perf_counter()
    pbar = tqdm(
        total=cfg.collector.total_frames,
        initial=frames,
        unit="frame",
        disable=not cfg.progress,
        desc=f"{cfg.mode} {cfg.env.variant} {cfg.model.name} s{cfg.seed}",
        dynamic_ncols=True,
        position=cfg.progress_position,
        leave=cfg.progress_position == 0,
    )

    def state() -> dict[str, Any]:
        # the collector's mid-episode tensordict is the whole env state only for pure-torch
        # envs (Axes: state keys in the tensordict, a torch.Generator); simulators restart
        # their episodes on resume
        exact = env is not None and _env_generator(env) is not None
        carrier = getattr(collector, "_carrier", None) if exact else None
        if carrier is None and resumed is not None:  # finished run resumed: keep what it had
            carrier = resumed["resume"].get("carrier")
        return {
            "model": model.state_dict(),
            "loss": loss.state_dict(),
            "optimizers": {k: o.state_dict() for k, o in optimizers.items()},
            "exploration": explore.state_dict(),
            "target_updater": None if target_updater is None else target_updater.state_dict(),
            "frames": frames,
            "updates": updates,
            "config": as_dict(cfg),
            "resume": {
                "window": list(window),
                "next_eval": next_eval,
                "next_ckpt": next_ckpt,
                "eval_score": eval_score,
                "eval_return": eval_return,
                "episodes": episodes.state_dict(),
                "nonfinite_skipped": skipped,
                "restarted_transitions": restarted,
                "metrics_rows": rows_written,
                "torch_rng": torch.get_rng_state(),
                "env_rng": None if _env_generator(env) is None else _env_generator(env).get_state(),
                "eval_env_rng": None
                if _env_generator(eval_env) is None
                else _env_generator(eval_env).get_state(),
                "carrier": None if carrier is None else carrier.clone(),
                "traj_pool": None
                if carrier is None
                else (
                    collector._traj_pool.state_dict()
                    if collector is not None
                    else resumed["resume"]["traj_pool"]
                ),
            },
        }

    def nonfinite(what: str, stop: bool = False) -> bool:
        """Stops the run (``on_nonfinite=stop``) or tells the caller to skip the batch."""
        msg = f"{what} at update {updates} (frame {frames:,})"
        if stop or cfg.on_nonfinite == "stop":
            kept = (
                f"its last good checkpoint ({saved_frames:,} frames, "
                f"{output_dir / 'checkpoint.pt'}) is intact"
                if saved_frames >= 0
                else "no checkpoint had been written yet"
            )
            raise NonFiniteError(
                f"{msg}; the run stopped, {kept}. Try a lower optim.lr or "
                "optim.max_grad_norm, or on_nonfinite=skip."
            )
        tqdm.write(f"[torchrl-sosf] {msg}: batch skipped (on_nonfinite=skip)")
        return True

    try:
        with open(metrics_path, "a" if fields else "w", newline="") as metrics_file:
            writer = None
            if fields:
                writer = csv.DictWriter(metrics_file, fieldnames=fields, extrasaction="ignore")
            for data in collector if collector is not None else ():
                if data.batch_dims > 2:  # ray: [workers, envs, time]
                    data = data.reshape(-1, data.shape[-1])
                n = data.numel()
                frames += n
                explore.step(n)
                rewards = _time_major(data["next", "reward"], data.batch_dims)
                flags = data.get(("next", RESTART_KEY), None)
                if flags is not None and flags.any():
                    # transitions cut by a simulator restart: their next state is the new
                    # episode's first one, so they stay out of the buffer and the score
                    keep = ~flags.squeeze(-1)
                    restarted += int(flags.sum())
                    tqdm.write(
                        f"[torchrl-sosf] {int(flags.sum())} transition(s) interrupted by an env "
                        f"restart dropped at frame {frames:,} ({restarted} so far)"
                    )
                    window.extend(rewards[_time_major(keep, data.batch_dims)].reshape(-1).tolist())
                    buffer.extend(data[keep].reshape(-1))
                else:
                    window.extend(rewards.reshape(-1).tolist())
                    buffer.extend(data.reshape(-1))
                episodes.update(data)

                sums: dict[str, float] = collections.defaultdict(float)
                last: dict[str, float] = {}
                done_steps = 0
                if frames >= cfg.collector.init_random_frames:
                    for step in range(cfg.optim.updates_per_batch):
                        batch = buffer.sample().to(device)
                        # monitoring values only for the update whose values are logged
                        loss.diagnostics = step == cfg.optim.updates_per_batch - 1
                        out = loss(batch)
                        bad = _nonfinite_losses(out)
                        if bad and nonfinite(f"non-finite loss: {', '.join(bad)}"):
                            skipped += 1
                            continue
                        name = list(optimizers)[updates % len(optimizers)]
                        keys = group_losses[name] or [
                            k for k in out.keys() if k.startswith("loss_")
                        ]
                        total = sum(out[k] for k in keys if k in out.keys())
                        optim = optimizers[name]
                        optim.zero_grad(set_to_none=True)
                        total.backward()
                        # clip each loss group on its own: with one global norm the
                        # large TD gradients would shrink the reward-model's steps
                        norms = [
                            torch.nn.utils.clip_grad_norm_(params, cfg.optim.max_grad_norm)
                            if cfg.optim.max_grad_norm is not None
                            else torch.nn.utils.get_total_norm(
                                [p.grad for p in params if p.grad is not None]
                            )
                            for params in clip_groups[name]
                        ]
                        norm = torch.stack(norms).sum()
                        if not torch.isfinite(norm) and nonfinite(
                            f"non-finite gradient (norm {norm.item()}) of {' + '.join(keys)}"
                        ):
                            optim.zero_grad(set_to_none=True)
                            skipped += 1
                            continue
                        optim.step()
                        params = optim_params[name]
                        if not torch.isfinite(torch.stack(torch._foreach_norm(params)).sum()):
                            names = [
                                named_params.get(id(p), "?")
                                for p in params
                                if not torch.isfinite(p).all()
                            ]
                            # the parameters are already bad: skipping cannot undo it
                            nonfinite(
                                f"parameters {names} became non-finite after the step on "
                                f"{' + '.join(keys)}",
                                stop=True,
                            )
                        if target_updater is not None:
                            target_updater.step()
                        updates += 1
                        done_steps += 1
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
                    "train/fps": (frames - start_frames) / (time.perf_counter() - start),
                    "train/nonfinite_skipped": skipped,
                    "train/env_restarted_transitions": restarted,
                }
                for k, v in sums.items():
                    row[f"train/{k}"] = v / done_steps
                for k, v in last.items():
                    row[f"train/{k}"] = v
                if frames >= next_eval or frames >= cfg.collector.total_frames:
                    eval_score, eval_return = evaluate_episodes(model, eval_env, cfg.eval.steps)
                    next_eval += cfg.eval.interval_frames
                row["eval/reward_per_step"] = eval_score
                row["eval/episode_return"] = eval_return
                if (
                    writer is None
                ):  # columns fixed by the first row (+ losses absent before learning)
                    fields = sorted(
                        set(row) | {f"train/{k}" for k in _LOGGED_LOSS_KEYS},
                        key=lambda k: (k != "frames", k != "updates", k),
                    )
                    writer = csv.DictWriter(metrics_file, fieldnames=fields, extrasaction="ignore")
                    writer.writeheader()
                writer.writerow(row)
                rows_written += 1
                metrics_file.flush()
                if logger is not None:
                    for k, v in row.items():
                        if k != "frames" and isinstance(v, float) and math.isfinite(v):
                            logger.log_scalar(k, v, step=frames)
                if frames >= next_ckpt:
                    while next_ckpt <= frames:
                        next_ckpt += cfg.checkpoint_interval_frames
                    os.fsync(metrics_file.fileno())  # the CSV rows the checkpoint covers
                    save_run_checkpoint(output_dir, state(), buffer)
                    saved_frames = frames
                pbar.update(n)
                pbar.set_postfix(
                    r_step=f"{row['train/reward_per_step']:.3f}",
                    **{k: f"{v:.2f}" for k, v in builders.annealed_values(explore).items()},
                    eval=f"{eval_score:.3f}",
                )
    finally:
        pbar.close()
        if collector is not None:
            collector.shutdown()
    if saved_frames != frames:
        save_run_checkpoint(output_dir, state(), buffer)
    ckpt_path = output_dir / "checkpoint.pt"
    score = sum(window) / len(window) if window else float("nan")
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
        "nonfinite_skipped": skipped,
        "env_restarted_transitions": restarted,
        "num_parameters": num_parameters,
        "wall_time_s": time.perf_counter() - start,
        "seed": cfg.seed,
        "mode": cfg.mode,
        "env": as_dict(cfg.env),
        "model": as_dict(cfg.model),
    }
    (output_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    return result
