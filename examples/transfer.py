"""Transfer a trained SF model to the test goals: only o and A are re-learned.

    python examples/transfer.py transfer.checkpoint=runs/<train run>/checkpoint.pt

Appendix E: o, L, R are reset to 0.1, every other parameter is frozen, the learning
rate is doubled and epsilon re-anneals from 1 to 0.1 over 200k frames
(examples/configs/transfer.yaml). The architecture is read from the checkpoint.
"""

import sys

import hydra
from omegaconf import DictConfig

from torchrl_sosf.experiments import ConfigError, run
from torchrl_sosf.experiments.config import register_configs

register_configs()


@hydra.main(config_path="configs", config_name="transfer", version_base="1.3")
def main(cfg: DictConfig) -> float:
    try:
        result = run(cfg)
    except (ConfigError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    print(
        f"transfer score: {result.score:.3f} mean reward per step over the last "
        f"{cfg.metric_window} steps (greedy eval: {result.eval_score:.3f})\n"
        f"results written to {result.output_dir}"
    )
    return result.score


if __name__ == "__main__":
    main()
