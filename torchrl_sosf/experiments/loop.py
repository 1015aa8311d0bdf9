"""The training / transfer loop, on stock TorchRL pieces.

``Collector`` -> ``TensorDictReplayBuffer(LazyTensorStorage)`` -> ``SecondOrderSFLoss``
-> Adam -> ``HardUpdate``/``SoftUpdate``, with an ``EGreedyModule`` annealed per
frame, periodic greedy evaluation, a TorchRL logger, a tqdm bar, a metrics CSV and
atomic checkpoints. ``examples/train.py`` and ``examples/transfer.py`` call
:func:`run`; so does the reproduction command.

:func:`run` reads like TorchRL's sota scripts: the set-up
(:func:`~torchrl_sosf.experiments.run_setup.prepare_run`: the finished, validated config
and the run folder), then build the parts, restore, and the loop collect -> extend ->
``update(batch)`` -> log. The parts live beside it:
:class:`~torchrl_sosf.experiments.update.Updater` (one gradient update),
:class:`~torchrl_sosf.experiments.run_state.RunState` (counters and score trackers),
:class:`~torchrl_sosf.experiments.metrics.MetricsWriter` (CSV, logger, progress bar) and
:class:`~torchrl_sosf.experiments.checkpoint.RunCheckpoint` (what a checkpoint holds).
"""

from __future__ import annotations

import collections
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import torch
from omegaconf import OmegaConf
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_sosf._compat import anneal
from torchrl_sosf.envs.restart import RESTART_KEY
from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.checkpoint import RunCheckpoint, load_checkpoint, save_checkpoint
from torchrl_sosf.experiments.config import TrainConfig, as_dict
from torchrl_sosf.experiments.episodes import EpisodeReturns
from torchrl_sosf.experiments.guards import (
    DiskEstimate,
    RunInterrupted,
    RunLog,
    StopSignals,
    check_memory,
    estimate_disk,
    remove_if_never_started,
    say,
)
from torchrl_sosf.experiments.metrics import MetricsWriter
from torchrl_sosf.experiments.run_setup import RunSetup, prepare_run, to_config
from torchrl_sosf.experiments.run_state import CollectorState, RNGState, RunState
from torchrl_sosf.experiments.update import NonFiniteUpdate, Updater
from torchrl_sosf.modules import count_parameters

__all__ = [
    "RunResult",
    "NonFiniteError",
    "RunInterrupted",
    "Evaluation",
    "run",
    "to_config",
    "save_checkpoint",
    "load_checkpoint",
    "evaluate_policy",
    "evaluate_episodes",
]


@dataclass
class RunResult:
    """What a run produced: its score and where it wrote its files.

    :func:`run` returns one (its example shows a real run); the episode returns and goal
    rates stay ``nan`` when no episode ended in the window.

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
    # the fraction of those episodes that ended by reaching the goal (``terminated``)
    # rather than by the time limit (nan if none finished)
    goal_reached: float = math.nan
    eval_goal_reached: float = math.nan
    # the steps `score` averages: `metric_window`, or fewer in a run shorter than it
    score_steps: int = 0


class Evaluation(NamedTuple):
    """A greedy evaluation: reward per step, mean episode return, goal-reached rate.

    :func:`evaluate_policy` returns one; it unpacks like a tuple.

    Examples:
        >>> score, episode_return, goal_reached = Evaluation(-0.4, -6.0, 0.25)
        >>> Evaluation(-0.4, -6.0, 0.25).goal_reached == goal_reached
        True
    """

    reward_per_step: float
    episode_return: float
    goal_reached: float


@torch.no_grad()
def evaluate_policy(model, env, steps: int) -> Evaluation:
    """Greedy rollout of ``steps`` steps of each env: the mean reward per step, and the
    mean return and goal-reached rate of the episodes that finished in it (nan if none).

    Examples:
        >>> import math
        >>> from torchrl_sosf.envs import AxesEnv
        >>> from torchrl_sosf.modules import make_sf_mlp
        >>> env = AxesEnv(batch_size=(4,), variant="hard", seed=0)
        >>> model = make_sf_mlp(4, 4, feature_dim=8, beta=1.0)
        >>> result = evaluate_policy(model, env, steps=60)
        >>> result.reward_per_step < 0 and (math.isnan(result.episode_return)
        ...                                 or result.episode_return < 0)
        True
        >>> math.isnan(result.goal_reached) or 0 <= result.goal_reached <= 1
        True
    """
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(steps, policy=model, break_when_any_done=False)
    episodes = EpisodeReturns(window=rollout.numel())
    episodes.update(rollout if rollout.dim() > 1 else rollout.unsqueeze(0))
    return Evaluation(
        rollout["next", "reward"].mean().item(), episodes.mean(), episodes.goal_rate()
    )


def evaluate_episodes(model, env, steps: int) -> tuple[float, float]:
    """The first two values of :func:`evaluate_policy`: (mean reward per step, mean
    return of the episodes that finished; nan if none did).

    Examples:
        >>> from torchrl_sosf.envs import AxesEnv
        >>> from torchrl_sosf.modules import make_sf_mlp
        >>> model = make_sf_mlp(4, 4, feature_dim=8, beta=1.0)
        >>> def make_env():
        ...     return AxesEnv(batch_size=(4,), variant="hard", seed=0)
        >>> per_step, _ = evaluate_episodes(model, make_env(), steps=30)
        >>> per_step == evaluate_policy(model, make_env(), steps=30).reward_per_step
        True
    """
    result = evaluate_policy(model, env, steps)
    return result.reward_per_step, result.episode_return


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


def run(cfg: TrainConfig | Any) -> RunResult:
    """Trains (``cfg.mode == "train"``) or transfers (``"transfer"``) one model.

    With ``cfg.resume`` the run continues from the checkpoint in ``cfg.output_dir`` (see
    docs/scaling.md for what is restored and what is bit-for-bit); without
    ``output_dir``, from the latest run of the same config under ``runs/``. A new run
    never writes into a folder that holds another run, and ``resume`` with nothing to
    resume is an error (:func:`~torchrl_sosf.experiments.run_setup.output_folder`). The
    config is finished and checked first, in one pass
    (:func:`~torchrl_sosf.experiments.run_setup.prepare_run`); then the parts are built
    and the loop runs.
    ``SIGINT`` / ``SIGTERM`` stop the run after its batch with a final checkpoint and
    raise :class:`~torchrl_sosf.experiments.guards.RunInterrupted`.

    Examples:
        A tiny run (2,048 frames, under a second on a CPU):

        >>> import json, tempfile
        >>> from torchrl_sosf.experiments.config import (
        ...     AxesEnvConfig, BufferConfig, CollectorConfig, EvalConfig, LoggerConfig, OptimConfig,
        ... )
        >>> cfg = TrainConfig(
        ...     env=AxesEnvConfig(num_envs=8),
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
        [torchrl-sosf] disk: the run folder will take about 348 kB (replay buffer 291 kB: 2,048
        transitions of 142 bytes; checkpoint.pt 33 kB; ...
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
    setup = prepare_run(cfg)  # the finished config, its folder, what the run starts from
    try:
        with RunLog(setup.output_dir, progress=setup.cfg.progress), StopSignals() as stop:
            return _run(setup, stop)
    except BaseException:  # no folder for a run that never ran
        remove_if_never_started(setup.output_dir, setup.is_new)
        raise


class _Learner(NamedTuple):
    """The learning parts: the model, its loss, the optimisers, the target updater and the
    :class:`~torchrl_sosf.experiments.update.Updater` that steps them."""

    model: Any
    loss: Any
    optimizers: dict[str, torch.optim.Optimizer]
    target_updater: Any
    update: Updater
    # the model's, counted before the loss is built (a multi-task transfer's loss adds the
    # test tasks' reward rows)
    num_parameters: int


@dataclass
class _Parts:
    """Every part of a run that :func:`_build` makes from its :class:`RunSetup`."""

    device: torch.device
    env: Any  # None once the collector's workers build their own
    eval_env: Any
    learner: _Learner
    explore: Any  # the annealed exploration module
    actor: Any  # greedy: the model, or GPI (multi-task transfer)
    recomputed: list[str]  # the policy's outputs, left out of the buffer
    collector: Any  # None: nothing left to collect (a finished run resumed)
    buffer: Any
    logger: Any
    state: RunState
    checkpoint: RunCheckpoint
    disk: DiskEstimate


def _run(setup: RunSetup, stop: StopSignals) -> RunResult:
    """:func:`run` once its folder, log and signal handlers are set up: build the parts,
    restore a resumed run, then the loop."""
    cfg, output_dir = setup.cfg, setup.output_dir
    torch.manual_seed(cfg.seed)
    output_dir.mkdir(parents=True, exist_ok=True)
    (output_dir / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.structured(cfg)))
    parts = _build(setup)
    say(
        f"[torchrl-sosf] {cfg.mode} {cfg.model.name} (beta={cfg.model.beta}, "
        f"z={cfg.model.feature_dim}) on {cfg.env.name}-{cfg.env.variant}/{cfg.env.goals}: "
        f"{parts.learner.num_parameters:,} parameters; output in {output_dir}"
    )
    say(parts.disk.describe())
    learn_from = _restore(setup, parts)
    wall_time = _loop(setup, parts, learn_from, stop)
    if stop.signum is not None:
        stopped = RunInterrupted(stop.signum, parts.state.frames, output_dir)
        say(f"[torchrl-sosf] {stopped}: checkpoint written to {stopped.checkpoint}")
        raise stopped
    return _finish(cfg, output_dir, parts.state, parts.learner.num_parameters, wall_time)


def _build(setup: RunSetup) -> _Parts:
    """The parts, as TorchRL's sota scripts build them: the envs and the learner, the
    memory and disk checks, exploration, collector, buffer, logger, then the counters and
    the checkpoint that names every part."""
    cfg = setup.cfg
    device = builders.resolve_device(cfg.device)
    env, eval_env, learner = _build_envs_and_learner(setup, device)
    per_transition = check_memory(cfg, env, device=device)  # the buffer and a batch fit
    disk = estimate_disk(cfg, per_transition, learner.loss)
    if cfg.collector.backend != "single":
        # the env only gave the model its specs: the workers build their own
        env.close(raise_if_closed=False)
        env = None
    policy, explore = builders.make_exploration(cfg, learner.model)
    actor = builders.make_actor(cfg, learner.model)  # greedy: the model, or GPI (multi-task)
    collector = None
    # Doom spawn curriculum (env.goal_distance_start): the limit at the run's frame count
    builders.apply_spawn_curriculum(cfg.env, env, setup.start_frames)
    if setup.frames_left > 0:  # a resumed run collects only what is left (whole batches)
        collector = builders.make_collector(
            cfg,
            env,  # None: the workers build their own
            policy,
            total_frames=setup.frames_left,
            device=device,
            seed=cfg.seed,
            # loss.n_steps > 1: the n-step returns that loss_q bootstraps from
            postproc=builders.make_n_step_returns(cfg, learner.model),
        )
    buffer = builders.make_replay_buffer(cfg, device=device)
    run_name = f"{cfg.mode}_{cfg.env.name}-{cfg.env.variant}_{cfg.model.name}_seed{cfg.seed}"
    logger = builders.make_logger(cfg, setup.output_dir, run_name)
    state = RunState(
        metric_window=cfg.metric_window,
        num_envs=cfg.env.num_envs,
        eval_interval=cfg.eval.interval_frames,
        checkpoint_interval=cfg.checkpoint_interval_frames,
        max_steps=cfg.env.max_steps,
    )
    checkpoint = RunCheckpoint(
        setup.output_dir,
        buffer,
        save_buffer=cfg.checkpoint_buffer,  # false: a small folder, a resume refills it
        model=learner.model,
        loss=learner.loss,
        optimizers=learner.optimizers,
        exploration=explore,
        target_updater=learner.target_updater,
        frames=lambda: state.frames,
        updates=lambda: state.updates,
        config=as_dict(cfg),
        resume=state,
        collector=CollectorState(collector, env),
        rng=RNGState(env=env, eval_env=eval_env),  # last: restoring it must be the last draw
    )
    return _Parts(
        device=device,
        env=env,
        eval_env=eval_env,
        learner=learner,
        explore=explore,
        actor=actor,
        # what the buffer leaves out: the policy's outputs, which the loss recomputes
        # (the packed Lambda alone is 4 z(z+1)/2 floats per frame)
        recomputed=[k for k in actor.out_keys if k != "action"],
        collector=collector,
        buffer=buffer,
        logger=logger,
        state=state,
        checkpoint=checkpoint,
        disk=disk,
    )


def _build_envs_and_learner(setup: RunSetup, device: torch.device) -> tuple[Any, Any, _Learner]:
    """The training and evaluation envs, and the learner on their specs: the model, its
    loss, optimisers and target updater (a transfer run's model starts from the trained
    weights, at ``transfer.lr_factor`` times the learning rate)."""
    cfg, trained = setup.cfg, setup.trained
    env = builders.make_env(cfg.env, seed=cfg.seed, device=device)
    eval_env = builders.make_env(
        cfg.env, num_envs=cfg.eval.num_envs, seed=cfg.seed + 10_000, device=device
    )
    model = builders.make_model(cfg, env).to(device)
    if trained is not None:  # the trained weights first: the transfer loss then resets o and A
        model.load_state_dict(trained["model"])
    num_parameters = count_parameters(model)
    loss = builders.make_loss(cfg, model, env=env)  # transfer: by transfer.mode
    # a transfer's lr is x transfer.lr_factor; no target network for SFRewardLoss
    update = builders.make_updater(cfg, loss, model=model)
    return (
        env,
        eval_env,
        _Learner(model, loss, update.optimizers, update.target_updater, update, num_parameters),
    )


def _restore(setup: RunSetup, parts: _Parts) -> int:
    """Loads a resumed run's checkpoint into the parts, saying what it restored; returns
    the first frame count that updates."""
    cfg, saved, state, collector = setup.cfg, setup.saved, parts.state, parts.collector
    learn_from = cfg.collector.init_random_frames
    if saved is None:
        return learn_from
    parts.checkpoint.load(saved)
    if collector is not None and cfg.collector.backend != "single":
        collector.update_policy_weights_()  # the workers got the weights before the load
    say(
        f"[torchrl-sosf] resumed from {setup.output_dir / 'checkpoint.pt'} at frame {state.frames:,}"
    )
    if saved.get("replay_buffer_dir") is None and collector is not None:
        # written with checkpoint_buffer=false: collect a warm-up's worth first
        learn_from = saved["frames"] + min(cfg.collector.init_random_frames, cfg.buffer.size)
        say(
            f"[torchrl-sosf] resume: the checkpoint holds no replay buffer (written with "
            f"checkpoint_buffer=false): the buffer refills from scratch with the restored "
            f"policy; updates resume at frame {learn_from:,} (collector.init_random_frames="
            f"{cfg.collector.init_random_frames:,} new transitions); checkpoint_buffer=true "
            "keeps the buffer in the next checkpoints"
        )
    if collector is None:
        say(
            f"[torchrl-sosf] resume: this run is already finished ({state.frames:,} frames, "
            f"collector.total_frames={cfg.collector.total_frames:,}): nothing to train; "
            "its results again (raise collector.total_frames to train it longer)"
        )
    return learn_from


def _loop(setup: RunSetup, parts: _Parts, learn_from: int, stop: StopSignals) -> float:
    """collect -> extend -> update -> log, with the evaluations and checkpoints on their
    intervals, until the collector ends or a signal stops it (a final checkpoint either
    way); returns the loop's wall time."""
    cfg, output_dir, state, collector = setup.cfg, setup.output_dir, parts.state, parts.collector
    explore, checkpoint = parts.explore, parts.checkpoint
    saved_frames = state.frames if setup.saved is not None else -1  # the checkpoint on disk
    start_frames, start = state.frames, time.perf_counter()
    # the collector delivers whole batches: the bar ends at the frames it will reach
    per_batch = cfg.collector.frames_per_batch
    progress = dict(
        total=state.frames + -(-max(setup.frames_left, 0) // per_batch) * per_batch,
        initial=state.frames,
        disable=not cfg.progress,
        desc=f"{cfg.mode} {cfg.env.variant} {cfg.model.name} s{cfg.seed}",
        position=cfg.progress_position,
        leave=cfg.progress_position == 0,
    )
    rows = state.metrics_rows if setup.saved is not None else None
    with MetricsWriter(
        output_dir / "metrics.csv", parts.logger, rows=rows, progress=progress
    ) as metrics:
        try:
            for data in collector if collector is not None else ():
                if data.batch_dims > 2:  # ray: [workers, envs, time]
                    data = data.reshape(-1, data.shape[-1])
                n = data.numel()
                state.frames += n
                builders.apply_spawn_curriculum(cfg.env, parts.env, state.frames)
                anneal(explore, n)
                _extend(parts.buffer, data.exclude(*parts.recomputed), state)
                logged: dict[str, float] = {}
                if state.frames >= learn_from:
                    logged = _learn(
                        parts.learner.update,
                        parts.buffer,
                        state,
                        cfg,
                        parts.device,
                        saved_frames,
                        output_dir,
                    )
                collector.update_policy_weights_()

                fps = (state.frames - start_frames) / (time.perf_counter() - start)
                if state.frames >= state.next_eval or state.frames >= cfg.collector.total_frames:
                    state.eval_score, state.eval_return, state.eval_goal = evaluate_policy(
                        parts.actor, parts.eval_env, cfg.eval.steps
                    )
                    state.eval_frames = state.frames
                    state.next_eval += cfg.eval.interval_frames
                row, postfix = _row(state, data, builders.annealed_values(explore), logged, fps)
                metrics.write(row, n, postfix)
                state.metrics_rows += 1
                if state.frames >= state.next_ckpt:
                    while state.next_ckpt <= state.frames:
                        state.next_ckpt += cfg.checkpoint_interval_frames
                    metrics.sync()  # the CSV rows the checkpoint covers
                    checkpoint.save()
                    saved_frames = state.frames
                if stop.signum is not None:  # SIGINT / SIGTERM: the final checkpoint below
                    break
            if saved_frames != state.frames:
                # before the collector's shutdown, which drops its mid-episode state (the
                # carrier): a checkpoint written after it would restart every episode
                metrics.sync()
                checkpoint.save()
        finally:
            if collector is not None:
                collector.shutdown()
    return time.perf_counter() - start


def _row(state: RunState, data, annealed: dict, logged: dict, fps: float) -> tuple[dict, dict]:
    """The ``metrics.csv`` row of a batch, and the progress bar's postfix."""
    row: dict[str, Any] = {
        "frames": state.frames,
        "updates": state.updates,
        "train/reward_per_step": state.score(),
        "train/batch_reward_per_step": data["next", "reward"].mean().item(),
        "train/episode_return": state.episodes.mean(),
        "train/goal_reached": state.episodes.goal_rate(),
        **{f"train/{k}": v for k, v in annealed.items()},
        "train/fps": fps,
        "train/nonfinite_skipped": state.skipped,
        "train/env_restarted_transitions": state.restarted,
        **logged,
        "eval/reward_per_step": state.eval_score,
        "eval/episode_return": state.eval_return,
        "eval/goal_reached": state.eval_goal,
        "eval/frames": state.eval_frames,  # which evaluation the eval/ columns repeat
    }
    postfix = {
        "r_step": f"{row['train/reward_per_step']:.3f}",
        "goal": f"{row['train/goal_reached']:.2f}",
        **{k: f"{v:.2f}" for k, v in annealed.items()},
        "eval": f"{state.eval_score:.3f}",
        "eval_goal": f"{state.eval_goal:.2f}",
    }
    return row, postfix


def _time_major(x: torch.Tensor, batch_dims: int) -> torch.Tensor:
    # collector batches are [envs, time]: the window must hold the most recent steps last
    return x.transpose(0, 1) if batch_dims == 2 else x


def _extend(buffer, data: TensorDictBase, state: RunState) -> None:
    """Adds a collected batch to the buffer, the score window and the episode trackers."""
    rewards = _time_major(data["next", "reward"], data.batch_dims)
    flags = data.get(("next", RESTART_KEY), None)
    if flags is not None and flags.any():
        # transitions cut by a simulator restart: their next state is the new episode's
        # first one, so they stay out of the buffer and the score
        keep = ~flags.squeeze(-1)
        state.restarted += int(flags.sum())
        say(
            f"[torchrl-sosf] {int(flags.sum())} transition(s) interrupted by an env restart "
            f"dropped at frame {state.frames:,} ({state.restarted} so far)"
        )
        state.window.extend(rewards[_time_major(keep, data.batch_dims)].reshape(-1).tolist())
        buffer.extend(data[keep].reshape(-1))
    else:
        state.window.extend(rewards.reshape(-1).tolist())
        buffer.extend(data.reshape(-1))
    state.episodes.update(data)


def _learn(update, buffer, state: RunState, cfg, device, saved_frames, output_dir) -> dict:
    """``optim.updates_per_batch`` updates; the logged losses (mean over the applied
    updates) and diagnostics (from the last one)."""
    sums: dict[str, float] = collections.defaultdict(float)
    last: dict[str, float] = {}
    applied = 0
    n = cfg.optim.updates_per_batch
    for step in range(n):
        batch = buffer.sample().to(device)
        try:
            # monitoring values only for the update whose values are logged
            out = update(batch, step=state.updates, diagnostics=step == n - 1)
        except NonFiniteUpdate as err:
            _stop_or_skip(err, cfg, state, saved_frames, output_dir)
            state.skipped += 1
            continue
        state.updates += 1
        applied += 1
        for k, v in out.items():
            if k.startswith("loss_"):
                sums[k] += v.item()
            else:  # diagnostics: from the last update of the batch
                last[k] = v.item()
    logged = {f"train/{k}": v / applied for k, v in sums.items()}
    logged.update({f"train/{k}": v for k, v in last.items()})
    return logged


def _stop_or_skip(err: NonFiniteUpdate, cfg, state: RunState, saved_frames: int, output_dir):
    """Raises :class:`NonFiniteError` (``on_nonfinite=stop``, or parameters already bad),
    or says that the batch is skipped."""
    msg = f"{err.what} at update {state.updates} (frame {state.frames:,})"
    if err.fatal or cfg.on_nonfinite == "stop":
        kept = (
            f"its last good checkpoint ({saved_frames:,} frames, "
            f"{output_dir / 'checkpoint.pt'}) is intact"
            if saved_frames >= 0
            else "no checkpoint had been written yet"
        )
        raise NonFiniteError(
            f"{msg}; the run stopped, {kept}. Try a lower optim.lr or "
            "optim.max_grad_norm, or on_nonfinite=skip."
        ) from None
    say(f"[torchrl-sosf] {msg}: batch skipped (on_nonfinite=skip)")


def _finish(cfg, output_dir: Path, state: RunState, num_parameters: int, wall_time: float):
    """Writes ``summary.json``; the :class:`RunResult`."""
    result = RunResult(
        output_dir=output_dir,
        score=state.score(),
        eval_score=state.eval_score,
        frames=state.frames,
        num_parameters=num_parameters,
        checkpoint=output_dir / "checkpoint.pt",
        metrics=output_dir / "metrics.csv",
        episode_return=state.episodes.mean(),
        eval_episode_return=state.eval_return,
        goal_reached=state.episodes.goal_rate(),
        eval_goal_reached=state.eval_goal,
        score_steps=len(state.window),
    )
    summary = {
        "score_reward_per_step_last_window": result.score,
        "metric_window": cfg.metric_window,
        "score_steps": result.score_steps,
        "eval_reward_per_step": result.eval_score,
        "episode_return_last_window": result.episode_return,
        "eval_episode_return": result.eval_episode_return,
        "goal_reached_last_window": result.goal_reached,
        "eval_goal_reached": result.eval_goal_reached,
        "frames": state.frames,
        "updates": state.updates,
        "nonfinite_skipped": state.skipped,
        "env_restarted_transitions": state.restarted,
        "num_parameters": num_parameters,
        "wall_time_s": wall_time,
        "seed": cfg.seed,
        "mode": cfg.mode,
        "env": as_dict(cfg.env),  # its env's own fields (an Axes run lists no Doom option)
        "model": as_dict(cfg.model),
    }
    (output_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    return result
