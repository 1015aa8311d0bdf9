"""Turn a run's metrics.csv into PNG plots: learning curve, losses, diagnostics.

    python examples/rendering/plot_run.py runs/<run>            # -> runs/<run>/plots/*.png
    python examples/rendering/plot_run.py runs/<run> --out figs

The same command is installed as ``sosf-plot``.
"""

from torchrl_sosf.experiments.plots import main

if __name__ == "__main__":
    raise SystemExit(main())
