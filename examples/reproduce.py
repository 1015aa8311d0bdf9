"""Reproduce the paper's Figure 3 table (Axes or Reacher) with one command.

    python examples/reproduce.py                       # Axes, 3 seeds -> runs/reproduce_axes
    python examples/reproduce.py preset=fast           # Axes, reduced size, a few minutes
    python examples/reproduce.py preset=reacher        # Reacher, 3 seeds -> runs/reproduce_reacher
    python examples/reproduce.py preset=reacher_fast   # Reacher, reduced size
    python examples/reproduce.py workers=1 seeds=[0]
    python examples/reproduce.py output_dir=docs/results/axes   # rewrites the committed results

Trains Linear SF (beta=0, z=24) and Second-Order SF (beta=1, z=8) on the easy and
hard variants, transfers each to the test goals (Appendix E), rolls out the random baseline,
and writes results.md (our figure beside the paper's in every cell), learning-curve
PNGs, the per-seed CSVs they come from, and every run's resolved config, under
``output_dir`` (``runs/``, not committed, unless given). Configs:
examples/paper_configs/reproduce/ (the presets are this script's only).
"""

from pathlib import Path

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from torchrl_sosf.experiments.cli import check_overrides, table_from_cli
from torchrl_sosf.paper.reproduce import ReproduceConfig, reproduce

ConfigStore.instance().store(name="reproduce_schema", node=ReproduceConfig)


@hydra.main(config_path="paper_configs/reproduce", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    table_from_cli(reproduce, OmegaConf.to_object(cfg))


if __name__ == "__main__":
    # a key that is no field, a value of the wrong type: one error line, before Hydra
    check_overrides(ReproduceConfig, Path(__file__).parent / "paper_configs" / "reproduce")
    main()
