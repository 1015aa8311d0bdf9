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
model/doom_*.yaml; the two presets are examples/configs/preset/cpu.yaml and paper.yaml
(their comments say why each value is what it is). From Python, the resolved config of a
preset: ``compose_config("examples/configs", "train_doom", ["preset=cpu"])``
(torchrl_sosf.experiments.cli).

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
  The paper gives no frame budget, batch size or buffer size for Doom; those in
  preset/paper.yaml are our choices.
"""

from pathlib import Path

import hydra
from omegaconf import DictConfig

from torchrl_sosf.experiments.cli import check_overrides, run_from_cli
from torchrl_sosf.experiments.config import TrainConfig, register_configs

register_configs()


@hydra.main(config_path="configs", config_name="train_doom", version_base="1.3")
def main(cfg: DictConfig) -> float:
    return run_from_cli(cfg, label="score", digits=4)


if __name__ == "__main__":
    # a key that is no field, a value of the wrong type: one error line, before Hydra
    check_overrides(TrainConfig, Path(__file__).parent / "configs")
    main()
