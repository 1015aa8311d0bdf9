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

* ``cpu``: small enough to learn something on a laptop CPU in about an hour
  (z = 32, 150k frames, one update per 8 frames, a 10k-transition buffer of uint8
  pixels, ~1.7 GB). Its numbers are ours, not the paper's.
* ``paper``: the paper's sizes (z = 256 / 512, Appendix D.3), epsilon annealed over
  250k frames, target update every 25k frames, ``device: auto``; meant for a GPU.
  The paper gives no frame budget, batch size or buffer size for Doom; those below
  are our choices.
"""

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig

from torchrl_sosf.experiments.cli import run_from_cli
from torchrl_sosf.experiments.config import register_configs

PRESETS = {
    "cpu": {
        "defaults": [{"override /model": "doom_cpu_second_order"}, "_self_"],
        "device": "cpu",
        "env": {"num_envs": 1, "max_steps": 500},
        "collector": {"total_frames": 150_000, "frames_per_batch": 64, "init_random_frames": 5_000},
        "optim": {"lr": 2.5e-4, "batch_size": 32, "updates_per_batch": 8, "update_scheme": "joint"},
        "target": {"kind": "hard", "period_frames": 10_000},
        "exploration": {"eps_init": 1.0, "eps_end": 0.1, "annealing_frames": 75_000},
        "buffer": {"size": 10_000},
        "eval": {"interval_frames": 25_000, "num_envs": 1, "steps": 500},
        "metric_window": 5_000,
        "checkpoint_interval_frames": 25_000,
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
        "buffer": {"size": 50_000},
        "eval": {"interval_frames": 100_000, "num_envs": 4, "steps": 500},
        "metric_window": 50_000,
        "checkpoint_interval_frames": 250_000,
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
    main()
