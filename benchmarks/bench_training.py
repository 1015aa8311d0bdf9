"""Training-loop throughput: SecondOrderSFLoss vs TorchRL's DQNLoss, side by side.

The same loop (Collector on a batched AxesEnv -> TensorDictReplayBuffer ->
loss -> Adam -> target update, with the default config's optimiser, gradient clipping
and target updater) runs with

* ``DQNLoss`` + ``QValueActor`` over an MLP of the SF model's width
  (obs -> z -> z_factor*z -> z_factor*z -> actions), in the stock TorchRL loop
  (``EGreedyModule.step``, ``SoftUpdate.step``, the whole batch stored): the reference;
* the same DQN with this package's loop plumbing (exact one-pass ``anneal`` and
  ``target_update`` from ``torchrl_sosf._compat``, policy outputs left out of the buffer);
* ``SecondOrderSFLoss`` (z=8, beta=1) with joint updates, through the training loop's own
  :class:`~torchrl_sosf.experiments.update.Updater` (clipping and non-finite guards
  included) and plumbing;
* ``SecondOrderSFLoss`` with the paper's alternating updates,
* ``SecondOrderSFLoss`` with ``loss=sf_dqn`` (examples/train.py's default: L2 features,
  ``loss_q`` with Double DQN targets),
* ``SecondOrderSFLoss`` with beta=0 (linear SF, z=24),
* with ``--variants ... joint_compiled``: the joint loop with ``optim.compile=true``
  (the compilation, in the first, untimed batch, takes minutes),

and prints the median frames/s and the ratio to the stock DQN loop (target: second-order
>= 0.9x): the loops run in interleaved rounds, the ratio is taken within each round and
its median and range over the rounds are printed.

    python benchmarks/bench_training.py [--frames 60000] [--repeats 3] [--threads 1]
        [--variants joint alternating]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import torch
from tensordict.nn import TensorDictSequential
from torchrl.modules import MLP, EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss

from torchrl_sosf._compat import anneal, target_update
from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.config import LOSS_SETUPS, TrainConfig

# benchmarks/ is no package: _common is found there, also when this file is loaded by path
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import add_repeats  # noqa: E402


def _dqn(cfg: TrainConfig, env):
    z, width = cfg.model.feature_dim, cfg.model.feature_dim * cfg.model.z_factor
    obs_dim = env.observation_spec["observation"].shape[-1]
    n_act = env.full_action_spec["action"].shape[-1]
    mlp = MLP(in_features=obs_dim, out_features=n_act, num_cells=[z, width, width])
    model = QValueActor(mlp, in_keys=["observation"], spec=env.full_action_spec["action"])
    loss = DQNLoss(model, action_space=env.full_action_spec["action"])
    loss.make_value_estimator(gamma=cfg.loss.gamma)
    optim = torch.optim.Adam(
        loss.parameters(), lr=cfg.optim.lr, eps=cfg.optim.adam_eps, fused=cfg.optim.fused or None
    )
    return model, loss, optim, env.full_action_spec["action"]


def run_loop(cfg: TrainConfig, kind: str, frames: int) -> float:
    """Frames per second of ``frames`` frames of training (the first batch not timed).

    ``kind``: ``"dqn"`` (stock TorchRL loop), ``"dqn_plumbing"`` (DQN in this package's
    loop plumbing), ``"sf"`` (the SF training loop's Updater and plumbing) or
    ``"sf_stock"`` (the same Updater in the stock plumbing: the loop before the shims).
    """
    torch.manual_seed(0)
    env = builders.make_env(cfg.env, seed=0)
    stock = kind in ("dqn", "sf_stock")
    if kind.startswith("dqn"):
        model, loss, optim, action_spec = _dqn(cfg, env)
        params = list(loss.parameters())
        updater = builders.make_target_updater(cfg, loss)

        def update(batch, step):
            out = loss(batch)
            optim.zero_grad(set_to_none=True)
            out["loss"].backward()
            torch.nn.utils.clip_grad_norm_(params, cfg.optim.max_grad_norm)
            optim.step()
            updater.step() if stock else target_update(updater)

    else:
        model = builders.make_model(cfg, env)
        loss = builders.make_loss(cfg, model)
        sf_update = builders.make_updater(cfg, loss, model=model)  # the loop's own update
        target_updater = sf_update.target_updater
        if stock:  # the stock plumbing steps the target itself (SoftUpdate.step)
            sf_update.target_updater = None
        action_spec = model.action_spec
        n = cfg.optim.updates_per_batch

        def update(batch, step):  # as in the training loop: diagnostics for the logged update
            sf_update(batch, step=step, diagnostics=step % n == n - 1)
            if stock:
                target_updater.step()

    explore = EGreedyModule(action_spec, eps_init=1.0, eps_end=0.1, annealing_num_steps=frames)
    policy = TensorDictSequential(model, explore)
    collector = builders.make_collector(cfg, env, policy, total_frames=frames)
    buffer = builders.make_replay_buffer(cfg)
    recomputed = [] if stock else [k for k in model.out_keys if k != "action"]
    updates = 0
    start = None
    counted = 0
    for i, data in enumerate(collector):
        if i == 1:  # skip the first batch (allocation, warm-up)
            start, counted = time.perf_counter(), 0
        counted += data.numel()
        explore.step(data.numel()) if stock else anneal(explore, data.numel())
        buffer.extend(data.exclude(*recomputed).reshape(-1))
        for _ in range(cfg.optim.updates_per_batch):
            update(buffer.sample(), updates)
            updates += 1
        collector.update_policy_weights_()
    collector.shutdown()
    return counted / (time.perf_counter() - start)


def _variants() -> dict[str, tuple[TrainConfig, str]]:
    variants = {}
    base = TrainConfig()
    variants["dqn"] = ("DQNLoss (MLP, same width)", base, "dqn")
    variants["dqn_plumbing"] = ("DQNLoss, this loop's plumbing", base, "dqn_plumbing")
    variants["sf_stock"] = ("SecondOrderSFLoss z=8 joint, stock plumbing", base, "sf_stock")
    joint = TrainConfig()
    joint.optim.update_scheme = "joint"
    variants["joint"] = ("SecondOrderSFLoss z=8 joint", joint, "sf")
    alternating = TrainConfig()
    alternating.optim.update_scheme = "alternating"
    variants["alternating"] = ("SecondOrderSFLoss z=8 alternating", alternating, "sf")
    compiled = TrainConfig()
    compiled.optim.compile = True
    variants["joint_compiled"] = ("SecondOrderSFLoss z=8 joint, torch.compile", compiled, "sf")
    sf_dqn = TrainConfig()  # examples/train.py's default set-up
    for dotted, value in LOSS_SETUPS["sf_dqn"].items():
        section, field = dotted.split(".")
        setattr(getattr(sf_dqn, section), field, value)
    variants["sf_dqn"] = ("SecondOrderSFLoss z=8 joint, loss=sf_dqn", sf_dqn, "sf")
    lin = TrainConfig()
    lin.model.beta, lin.model.feature_dim, lin.model.name = 0.0, 24, "linear"
    variants["linear"] = ("SecondOrderSFLoss beta=0 z=24 (linear)", lin, "sf")
    return variants  # type: ignore[return-value]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--frames", type=int, default=60_000)
    add_repeats(parser, 3)
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads (1: small nets gain nothing from more, and a shared machine "
        "makes multi-threaded timings erratic)",
    )
    variants = _variants()
    parser.add_argument(
        "--variants",
        nargs="+",
        choices=list(variants),
        default=[v for v in variants if v != "joint_compiled"],
        help="loops to time (dqn, the reference, is always included; joint_compiled, "
        "optim.compile=true, only when named: it compiles for minutes)",
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    chosen = ["dqn"] + [v for v in args.variants if v != "dqn"]

    cfg0 = TrainConfig()
    print(
        f"AxesEnv-hard x{cfg0.env.num_envs}, frames_per_batch={cfg0.collector.frames_per_batch}, "
        f"updates_per_batch={cfg0.optim.updates_per_batch}, batch_size={cfg0.optim.batch_size}, "
        f"frames={args.frames}, {args.repeats} interleaved rounds, "
        f"torch threads={torch.get_num_threads()}"
    )
    # interleaved rounds: a burst of load on shared cores hits the variants of a round
    # alike; the ratio is taken within each round, then its median and range reported
    fps: dict[str, list[float]] = {v: [] for v in chosen}
    for _ in range(args.repeats):
        for v in chosen:
            _, cfg, kind = variants[v]
            fps[v].append(run_loop(cfg, kind, args.frames))
    print(f"{'loop':42s} {'frames/s':>10s} {'vs DQN':>8s} {'range of rounds':>17s}")
    for v in chosen:
        ratios = sorted(f / d for f, d in zip(fps[v], fps["dqn"]))
        print(
            f"{variants[v][0]:42s} {statistics.median(fps[v]):10.0f} "
            f"{statistics.median(ratios):8.2f}x {ratios[0]:8.2f}-{ratios[-1]:.2f}x"
        )


if __name__ == "__main__":
    main()
