"""Train a successor-feature model (second-order or linear) on Doom from pixels.

    python examples/train_doom.py                                   # preset=cpu (second-order, z=32)
    python examples/train_doom.py preset=cpu model=doom_cpu_linear  # small linear baseline (z=64)
    python examples/train_doom.py preset=paper                      # paper sizes (z=256), device=auto
    python examples/train_doom.py preset=paper model=doom_linear    # paper linear SF (z=512)
    python examples/train_doom.py preset=cpu collector.total_frames=20000 seed=1

Same loop as examples/train.py (torchrl_sosf.experiments.run): make_doom_env with
uint8 pixels (12, 84, 84), the conv SF model of Appendix D.3 (make_sf_conv), a replay
buffer that stores uint8 pixels and samples float ones. The parameter count is
printed at start. Configs: examples/configs/train_doom.yaml, env/doom.yaml,
model/doom_*.yaml; the two presets are defined below.

* ``cpu``: designed for a 2-core laptop CPU, about 90 minutes (it learns to reach a goal
  near the agent, not yet the full task: docs/results/doom, "Current result"): z = 32, a
  decoder of the newest frame (the paper's 3 outputs), 4 games in one ``DoomBatchEnv``,
  200k frames, 12 updates per 64 frames, a 15k-transition buffer that stores each uint8
  frame once (``buffer.frame_once``: ~0.36 GB, not the ~2.5 GB of the stacks) of which 4
  in each batch of 32 are goal steps (``buffer.terminal_fraction``),
  a black terminal frame (``env.terminal_frame``), ``loss_q`` (``loss.q_td_weight=1``:
  the TD loss of the implied Q-value also trains the encoder; not the paper's routing),
  Double DQN targets (``loss.double_q``) and ``gamma = 0.95``,
  300-step episodes and a spawn curriculum (the goal near the agent first, anywhere
  from 120k frames on; the greedy evaluation always plays the full task). Its numbers
  are ours, not the paper's (docs/envs/doom.md, "The cpu preset"). Its checkpoints
  leave the replay buffer out (``checkpoint_buffer=false``: a run folder of a few MB; a
  resumed run refills the buffer; ``checkpoint_buffer=true`` keeps it for the resume).
* ``paper``: the paper's sizes (z = 256 / 512, Appendix D.3), epsilon annealed over
  250k frames, target update every 25k frames, ``device: auto``; meant for a GPU. Its
  50k-transition buffer stores each frame once too (~1.2 GB, not ~8.5 GB), and stays out
  of the checkpoints as in ``cpu``.
  The paper gives no frame budget, batch size or buffer size for Doom; those below
  are our choices.
"""

from pathlib import Path

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig

from torchrl_sosf.experiments.cli import check_overrides, run_from_cli
from torchrl_sosf.experiments.config import TrainConfig, register_configs

PRESETS = {
    # Designed for a 2-core laptop CPU, ~90 min (docs/envs/doom.md, "The cpu preset").
    # Our numbers, not the paper's; what differs from the paper and why is listed there.
    "cpu": {
        "defaults": [{"override /model": "doom_cpu_second_order"}, "_self_"],
        "device": "cpu",
        # 4 games in one DoomBatchEnv; 300-step episodes (more restarts, more spawns seen)
        "env": {
            "num_envs": 4,
            "max_steps": 300,
            # spawn curriculum: the goal within 192 units of the agent at first, anywhere
            # on the map from 120k frames on (the last 80k frames: the paper's spawns)
            "goal_distance_start": 192.0,
            "goal_distance_frames": 120_000,
            # the goal step ends on a black frame, not a copy of the frame before it:
            # the reward r(s') of reaching the goal is then learnable (docs/envs/doom.md)
            "terminal_frame": "black",
        },
        # the decoder reconstructs the newest frame (3 channels, as the paper's): 1.3x updates/s
        "model": {"reconstruct": "newest"},
        "collector": {"total_frames": 200_000, "frames_per_batch": 64, "init_random_frames": 5_000},
        "optim": {
            "lr": 2.5e-4,
            "batch_size": 32,
            "updates_per_batch": 12,
            "update_scheme": "joint",
        },
        "target": {"kind": "hard", "period_frames": 5_000},
        # loss_q: the TD loss of the implied Q also trains the encoder and the heads (o, A
        # fixed in it). Not the paper's routing: without it phi never encodes the goal in
        # view and the near-goal task is not learned (7 % vs 87 %, docs/results/doom).
        # double_q (Double DQN targets) and gamma 0.95: with gamma 0.99 the greedy policy
        # locked into USE (it leaves the state as it is: a self-loop whose action gap is
        # (1 - gamma) V); near-goal greedy, seed 1: 0 of 16 episodes, with 0.95: 63 of 69
        "loss": {"q_td_weight": 1.0, "double_q": True, "gamma": 0.95},
        "exploration": {"eps_init": 1.0, "eps_end": 0.05, "annealing_frames": 100_000},
        # 4 of each 32 replayed transitions are goal steps (RareEventSampler): with uniform
        # replay the goal's +50 is seen once per ~30-70 updates and never learned.
        # frame_once: each frame stored once, the stacks rebuilt when sampled (the same
        # batches; ~0.36 GB instead of ~2.5 GB)
        "buffer": {"size": 15_000, "terminal_fraction": 0.125, "frame_once": True},
        # greedy evaluation on the full task (no curriculum): 4 games x 600 steps
        "eval": {"interval_frames": 20_000, "num_envs": 4, "steps": 600},
        "metric_window": 5_000,
        "checkpoint_interval_frames": 20_000,
        # checkpoints without the replay buffer: a few MB, not up to ~0.36 GB; a resume
        # refills it (checkpoint_buffer=true for a resume with the same replay)
        "checkpoint_buffer": False,
    },
    "paper": {
        "defaults": [{"override /model": "doom_second_order"}, "_self_"],
        "device": "auto",
        "env": {"num_envs": 8, "max_steps": 500, "parallel": True},
        "collector": {
            "total_frames": 3_000_000,
            "frames_per_batch": 256,
            "init_random_frames": 50_000,
        },
        "optim": {
            "lr": 2.5e-4,
            "batch_size": 32,
            "updates_per_batch": 64,
            "update_scheme": "joint",
        },
        "target": {"kind": "hard", "period_frames": 25_000},  # Appendix D: every 25k steps
        "exploration": {"eps_init": 1.0, "eps_end": 0.1, "annealing_frames": 250_000},  # Appendix D
        "buffer": {"size": 50_000, "frame_once": True},  # ~1.2 GB instead of ~8.5 GB
        "eval": {"interval_frames": 100_000, "num_envs": 4, "steps": 500},
        "metric_window": 50_000,
        "checkpoint_interval_frames": 250_000,
        "checkpoint_buffer": False,  # as in cpu: checkpoint_buffer=true keeps the 1.2 GB buffer
    },
}

register_configs()
_cs = ConfigStore.instance()
for _name, _node in PRESETS.items():
    _cs.store(group="preset", name=_name, node=_node, package="_global_")


@hydra.main(config_path="configs", config_name="train_doom", version_base="1.3")
def main(cfg: DictConfig) -> float:
    return run_from_cli(cfg, label="score", digits=4)


if __name__ == "__main__":
    # a key that is no field, a value of the wrong type: one error line, before Hydra
    check_overrides(TrainConfig, Path(__file__).parent / "configs")
    main()
