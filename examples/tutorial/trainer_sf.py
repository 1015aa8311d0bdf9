"""Second-order SF on Axes-hard with TorchRL's generic `torchrl.trainers.Trainer`.

The trainer owns the loop; stock TorchRL hooks plug the pieces in:
`ReplayBufferTrainer` (extend the buffer with each batch, sample per update),
`TargetNetUpdaterHook` (SoftUpdate after each optimiser step), `UpdateWeights`
(push the policy weights to the collector) and `LogScalar` (training reward on the
progress bar and in the logger). `SecondOrderSFLoss` is an ordinary `LossModule`:
the trainer sums its `loss_*` entries and logs the mean of every entry it returns
(the four losses and the diagnostics: TD errors, tr(Lambda), ||psi||, ...).

    python examples/tutorial/trainer_sf.py --total-frames 300000 --logger csv --log-dir runs/trainer
"""

from __future__ import annotations

import argparse
import collections

import torch
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import EGreedyModule
from torchrl.objectives import SoftUpdate
from torchrl.record.loggers import get_logger
from torchrl.trainers import (
    LogScalar,
    ReplayBufferTrainer,
    TargetNetUpdaterHook,
    Trainer,
    UpdateWeights,
)

from torchrl_sosf.envs import AxesEnv
from torchrl_sosf.experiments.config import LOGGER_BACKENDS
from torchrl_sosf.modules import make_sf_mlp
from torchrl_sosf.objectives import SecondOrderSFLoss


def make_trainer(
    total_frames: int = 300_000,
    *,
    num_envs: int = 64,
    frames_per_batch: int = 1024,
    updates_per_batch: int = 32,
    batch_size: int = 256,
    seed: int = 0,
    logger=None,
    log_interval: int = 10_000,
    progress_bar: bool = True,
) -> Trainer:
    """A `Trainer` for second-order SF on Axes-hard (the defaults of examples/train.py)."""
    torch.manual_seed(seed)
    env = AxesEnv(batch_size=(num_envs,), variant="hard", seed=seed)
    obs_dim = env.observation_spec["observation"].shape[-1]
    model = make_sf_mlp(obs_dim, env.action_spec.shape[-1], feature_dim=8, beta=1.0)
    explore = EGreedyModule(
        env.action_spec, eps_end=0.1, annealing_num_steps=max(1, total_frames * 5 // 6)
    )
    collector = Collector(
        env,
        TensorDictSequential(model, explore),
        frames_per_batch=frames_per_batch,
        total_frames=total_frames,
        auto_register_policy_transforms=False,  # the SF model needs no InitTracker
    )
    loss = SecondOrderSFLoss(model, gamma=0.99)
    trainer = Trainer(
        collector=collector,
        total_frames=total_frames,
        frame_skip=1,
        optim_steps_per_batch=updates_per_batch,
        loss_module=loss,
        optimizer=torch.optim.Adam(loss.parameters(), lr=1e-3),
        logger=logger,
        clip_grad_norm=True,
        clip_norm=10.0,
        progress_bar=progress_bar,
        log_interval=log_interval,
        save_trainer_file=None,
    )
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100_000), batch_size=batch_size)
    ReplayBufferTrainer(buffer, batch_size=batch_size, flatten_tensordicts=True).register(trainer)
    # after every optimiser step (the hook's own .register() would step once per batch)
    trainer.register_op("post_optim", TargetNetUpdaterHook(SoftUpdate(loss, tau=0.01)))
    UpdateWeights(collector, update_weights_interval=1).register(trainer)
    LogScalar(("next", "reward"), "r_training", log_pbar=True).register(trainer)
    # anneal epsilon by the frames of each collected batch
    trainer.register_op("post_steps", lambda: explore.step(frames_per_batch))
    # the Trainer keeps its own count of optimiser steps private: count them here
    optim_steps = collections.Counter()
    trainer.register_op("post_optim", lambda: optim_steps.update(("steps",)))
    trainer.explore, trainer.optimiser_steps = explore, optim_steps  # for inspection (tests)
    return trainer


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--total-frames", type=int, default=300_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--logger", default="csv", choices=LOGGER_BACKENDS)
    parser.add_argument("--log-dir", default="runs/trainer_sf")
    args = parser.parse_args()
    torch.set_num_threads(1)
    logger = None
    if args.logger != "none":
        logger = get_logger(args.logger, logger_name=args.log_dir, experiment_name="trainer_sf")
    trainer = make_trainer(args.total_frames, seed=args.seed, logger=logger)
    trainer.train()
    steps = trainer.optimiser_steps["steps"]
    print(f"trained {trainer.collected_frames} frames, {steps} optimiser steps")
