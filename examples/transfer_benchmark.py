"""Transfer benchmark: how many frames each transfer mode needs to reach the test goals,
beside training from scratch on them (the SF model and a stock TorchRL DQN).

    python examples/transfer_benchmark.py                    # Axes, 3 seeds -> runs/transfer_benchmark_axes
    python examples/transfer_benchmark.py preset=axes_fast   # a small smoke run
    python examples/transfer_benchmark.py preset=reacher     # Reacher (no DQN control)
    python examples/transfer_benchmark.py preset=reacher_utd4   # 4x updates per frame, transfer and scratch
    python examples/transfer_benchmark.py preset=reacher +transfer_overrides.exploration.eps_init=0.2
    python examples/transfer_benchmark.py variants=[hard] seeds=[0] modes=[sf,finetune]
    python examples/transfer_benchmark.py output_dir=docs/results/transfer/axes   # the committed table

For each variant, model and seed: train on the train goals (the reproduction's cell), then
transfer with ``transfer.mode`` = reward / sf / finetune, and train from scratch on the test
goals; every run is evaluated greedily on the test goals every ``eval_interval`` frames.
Writes results.md (frames to 80 %, the ratio to from scratch, final rates), cells.csv,
curves.csv, curves_<variant>.png and every run's folder under ``output_dir`` (runs/, not
committed, unless given). ``runs=reuse`` (default) reads finished runs back. Configs:
examples/paper_configs/transfer_benchmark/ (the presets are this script's only). See
docs/transfer.md.
"""

from pathlib import Path

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from torchrl_sosf.experiments.cli import check_overrides, table_from_cli
from torchrl_sosf.paper.transfer_benchmark import TransferBenchmarkConfig, transfer_benchmark

ConfigStore.instance().store(name="transfer_benchmark_schema", node=TransferBenchmarkConfig)


@hydra.main(
    config_path="paper_configs/transfer_benchmark", config_name="config", version_base="1.3"
)
def main(cfg: DictConfig) -> None:
    table_from_cli(transfer_benchmark, OmegaConf.to_object(cfg))


if __name__ == "__main__":
    # a key that is no field, a value of the wrong type: one error line, before Hydra
    check_overrides(
        TransferBenchmarkConfig, Path(__file__).parent / "paper_configs" / "transfer_benchmark"
    )
    main()
