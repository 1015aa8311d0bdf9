"""Transfer a trained SF model to the test goals: only o and A are re-learned.

    python examples/transfer.py transfer.checkpoint=runs/<train run>/checkpoint.pt

Appendix E: o, L, R are reset to 0.1, every other parameter is frozen, the learning
rate is doubled and epsilon re-anneals from 1 to 0.1 over 200k frames
(examples/configs/transfer.yaml). The architecture is read from the checkpoint.
"""

from pathlib import Path

import hydra
from omegaconf import DictConfig

from torchrl_sosf.experiments.cli import check_overrides, run_from_cli
from torchrl_sosf.experiments.config import TrainConfig, register_configs

register_configs()


@hydra.main(config_path="configs", config_name="transfer", version_base="1.3")
def main(cfg: DictConfig) -> float:
    return run_from_cli(cfg, label="transfer score")


if __name__ == "__main__":
    # a key that is no field, a value of the wrong type: one error line, before Hydra
    check_overrides(TrainConfig, Path(__file__).parent / "configs")
    main()
