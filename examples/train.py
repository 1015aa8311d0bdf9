"""Train a successor-feature model (second-order or linear) with stock TorchRL pieces.

    python examples/train.py                      # second-order SF on Axes-hard
    python examples/train.py model=linear         # linear SF baseline (beta=0, z=24)
    python examples/train.py env.variant=easy seed=3 collector.total_frames=100000
    python examples/train.py loss=paper           # the paper's routing (default: loss=sf_dqn)

Configs: examples/configs/train.yaml (schema: torchrl_sosf/experiments/config.py).
The loop itself (Collector -> replay buffer -> SecondOrderSFLoss -> Adam -> target
update, with epsilon-greedy and greedy evaluation) is torchrl_sosf.experiments.run.
"""

from pathlib import Path

import hydra
from omegaconf import DictConfig

from torchrl_sosf.experiments.cli import check_overrides, run_from_cli
from torchrl_sosf.experiments.config import TrainConfig, register_configs, register_loss_setups

register_configs()
register_loss_setups()  # loss=sf_dqn (default) | paper: config.LOSS_SETUPS


@hydra.main(config_path="configs", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> float:
    return run_from_cli(cfg, label="score")


if __name__ == "__main__":
    # a key that is no field, a value of the wrong type: one error line, before Hydra
    check_overrides(TrainConfig, Path(__file__).parent / "configs")
    main()
