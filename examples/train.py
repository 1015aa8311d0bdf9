"""Train a successor-feature model (second-order or linear) with stock TorchRL pieces.

    python examples/train.py                      # second-order SF on Axes-hard
    python examples/train.py model=linear         # linear SF baseline (beta=0, z=24)
    python examples/train.py env.variant=easy seed=3 collector.total_frames=100000

Configs: examples/configs/train.yaml (schema: torchrl_sosf/experiments/config.py).
The loop itself (Collector -> replay buffer -> SecondOrderSFLoss -> Adam -> target
update, with epsilon-greedy and greedy evaluation) is torchrl_sosf.experiments.run.
"""

import sys

import hydra
from omegaconf import DictConfig

from torchrl_sosf.experiments import ConfigError, run
from torchrl_sosf.experiments.config import register_configs

register_configs()


@hydra.main(config_path="configs", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> float:
    try:
        result = run(cfg)
    except (ConfigError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    print(
        f"score: {result.score:.3f} mean reward per step over the last "
        f"{cfg.metric_window} training steps (greedy eval: {result.eval_score:.3f})\n"
        f"results written to {result.output_dir} (metrics.csv, summary.json, "
        f"checkpoint.pt, config.yaml, logs/)"
    )
    return result.score


if __name__ == "__main__":
    main()
