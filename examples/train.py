"""Train a successor-feature model (second-order or linear) with stock TorchRL pieces.

    python examples/train.py                      # second-order SF on Axes-hard
    python examples/train.py model=linear         # linear SF baseline (beta=0, z=24)
    python examples/train.py env.variant=easy seed=3 collector.total_frames=100000

Configs: examples/configs/train.yaml (schema: torchrl_sosf/experiments/config.py).
The loop itself (Collector -> replay buffer -> SecondOrderSFLoss -> Adam -> target
update, with epsilon-greedy and greedy evaluation) is torchrl_sosf.experiments.run.
"""

import hydra
from omegaconf import DictConfig

from torchrl_sosf.experiments.cli import run_from_cli
from torchrl_sosf.experiments.config import register_configs

register_configs()


@hydra.main(config_path="configs", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> float:
    return run_from_cli(cfg, label="score")


if __name__ == "__main__":
    main()
