"""Transfer a trained SF model to the test goals (docs/transfer.md).

    python examples/transfer.py transfer.checkpoint=runs/<train run>/checkpoint.pt
    python examples/transfer.py transfer.checkpoint=... transfer.mode=reward   # Appendix E
    python examples/transfer.py transfer.checkpoint=... transfer.mode=sf

``transfer.mode``: ``finetune`` (the default here: every parameter keeps learning from the
checkpoint, with the ``loss`` set-up, ``loss=sf_dqn`` by default), ``reward`` (Appendix E:
o, L, R are reset to 0.1 (+ ``transfer.init_noise``) and re-learned, everything else
frozen) or ``sf`` (o, A and psi / Lambda re-learned, encoder frozen). The learning rate is
doubled and epsilon re-anneals from 1 to 0.1 over 200k frames
(examples/configs/transfer.yaml). The architecture is read from the checkpoint.
"""

from pathlib import Path

import hydra
from omegaconf import DictConfig

from torchrl_sosf.experiments.cli import check_overrides, run_from_cli
from torchrl_sosf.experiments.config import TrainConfig, register_configs, register_loss_setups

register_configs()
register_loss_setups()  # loss=sf_dqn (default) | paper: the set-up of transfer.mode=sf / finetune


@hydra.main(config_path="configs", config_name="transfer", version_base="1.3")
def main(cfg: DictConfig) -> float:
    return run_from_cli(cfg, label="transfer score")


if __name__ == "__main__":
    # a key that is no field, a value of the wrong type: one error line, before Hydra
    check_overrides(TrainConfig, Path(__file__).parent / "configs")
    main()
