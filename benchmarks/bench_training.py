"""Training-loop throughput: SecondOrderSFLoss vs TorchRL's DQNLoss, side by side.

The same loop (Collector on a batched AxesEnv -> TensorDictReplayBuffer ->
loss -> Adam -> target update, with the default config's optimiser and target
updater) runs with

* ``DQNLoss`` + ``QValueActor`` over an MLP of the SF model's width
  (obs -> z -> z_factor*z -> z_factor*z -> actions),
* ``SecondOrderSFLoss`` (z=8, beta=1) with joint updates,
* ``SecondOrderSFLoss`` with the paper's alternating updates,
* ``SecondOrderSFLoss`` with beta=0 (linear SF, z=24),

and prints frames/s and the ratio to DQN (target: second-order >= 0.75x).

    python benchmarks/bench_training.py [--frames 60000] [--repeats 2] [--threads 1]
"""

from __future__ import annotations

import argparse
import time

import torch
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss

from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.config import TrainConfig


def run_loop(cfg: TrainConfig, kind: str, frames: int) -> float:
    torch.manual_seed(0)
    env = builders.make_env(cfg.env, seed=0)
    if kind == "dqn":
        z, width = cfg.model.feature_dim, cfg.model.feature_dim * cfg.model.z_factor
        obs_dim = env.observation_spec["observation"].shape[-1]
        n_act = env.full_action_spec["action"].shape[-1]
        mlp = MLP(in_features=obs_dim, out_features=n_act, num_cells=[z, width, width])
        model = QValueActor(mlp, in_keys=["observation"], spec=env.full_action_spec["action"])
        loss = DQNLoss(model, action_space=env.full_action_spec["action"])
        loss.make_value_estimator(gamma=cfg.loss.gamma)
        # same target updater and optimiser settings as the SF loop
        updater = builders.make_target_updater(cfg, loss)
        optimizers = {
            "all": torch.optim.Adam(
                loss.parameters(),
                lr=cfg.optim.lr,
                eps=cfg.optim.adam_eps,
                fused=cfg.optim.fused or None,
            )
        }
        group_keys = {"all": None}
        action_spec = env.full_action_spec["action"]
    else:
        model = builders.make_model(cfg, env)
        loss = builders.make_loss(cfg, model)
        updater = builders.make_target_updater(cfg, loss)
        optimizers = builders.make_optimizers(cfg, loss, cfg.optim.lr)
        group_keys = {name: loss.GROUP_LOSSES.get(name) for name in optimizers}
        action_spec = model.action_spec
    from tensordict.nn import TensorDictSequential
    from torchrl.modules import EGreedyModule

    explore = EGreedyModule(action_spec, eps_init=1.0, eps_end=0.1, annealing_num_steps=frames)
    policy = TensorDictSequential(model, explore)
    collector = builders.make_collector(cfg, env, policy, total_frames=frames)
    buffer = builders.make_replay_buffer(cfg)
    names = list(optimizers)
    updates = 0
    start = None
    counted = 0
    for i, data in enumerate(collector):
        if i == 1:  # skip the first batch (allocation, warm-up)
            start, counted = time.perf_counter(), 0
        counted += data.numel()
        explore.step(data.numel())
        buffer.extend(data.reshape(-1))
        for step in range(cfg.optim.updates_per_batch):
            if kind != "dqn":  # as in the training loop: diagnostics for the logged update only
                loss.diagnostics = step == cfg.optim.updates_per_batch - 1
            out = loss(buffer.sample())
            name = names[updates % len(names)]
            keys = group_keys[name] or [k for k in out.keys() if k.startswith("loss")]
            total = sum(out[k] for k in keys if k in out.keys())
            optimizers[name].zero_grad(set_to_none=True)
            total.backward()
            optimizers[name].step()
            updater.step()
            updates += 1
        collector.update_policy_weights_()
    collector.shutdown()
    return counted / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--frames", type=int, default=60_000)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads (1: small nets gain nothing from more, and a shared machine "
        "makes multi-threaded timings erratic)",
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    variants = {}
    base = TrainConfig()
    variants["DQNLoss (MLP, same width)"] = (base, "dqn")
    joint = TrainConfig()
    joint.optim.update_scheme = "joint"
    variants["SecondOrderSFLoss z=8 joint"] = (joint, "sf")
    variants["SecondOrderSFLoss z=8 alternating"] = (TrainConfig(), "sf")
    lin = TrainConfig()
    lin.model.beta, lin.model.feature_dim, lin.model.name = 0.0, 24, "linear"
    variants["SecondOrderSFLoss beta=0 z=24 (linear)"] = (lin, "sf")

    cfg0 = TrainConfig()
    print(
        f"AxesEnv-hard x{cfg0.env.num_envs}, frames_per_batch={cfg0.collector.frames_per_batch}, "
        f"updates_per_batch={cfg0.optim.updates_per_batch}, batch_size={cfg0.optim.batch_size}, "
        f"frames={args.frames}, best of {args.repeats}, torch threads={torch.get_num_threads()}"
    )
    # interleaved rounds, best of each: a burst of load on the shared cores hits
    # every variant alike instead of one
    results = dict.fromkeys(variants, 0.0)
    for _ in range(args.repeats):
        for name, (cfg, kind) in variants.items():
            results[name] = max(results[name], run_loop(cfg, kind, args.frames))
    dqn = results["DQNLoss (MLP, same width)"]
    print(f"{'loop':42s} {'frames/s':>10s} {'vs DQN':>8s}")
    for name, fps in results.items():
        print(f"{name:42s} {fps:10.0f} {fps / dqn:8.2f}x")


if __name__ == "__main__":
    main()
