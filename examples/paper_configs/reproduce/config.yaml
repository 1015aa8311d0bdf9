# Reproduce the paper's Figure 3 table: 3 seeds x {linear, second-order} x
# {easy, hard}, train then transfer, plus the random baseline.
#   python examples/reproduce.py                  # Axes (preset=full): runs/reproduce_axes
#   python examples/reproduce.py preset=fast      # Axes, a few minutes, for CI
#   python examples/reproduce.py preset=reacher   # Reacher: runs/reproduce_reacher
#   python examples/reproduce.py preset=reacher_fast
#   python examples/reproduce.py output_dir=docs/results/axes  # rewrite the committed results
# The presets (preset/) are this script's only: train.py, train_doom.py and transfer.py
# read examples/configs/.
defaults:
  - reproduce_schema
  - preset: full
  - override hydra/job_logging: disabled  # no .log file among the results
  - _self_

hydra:
  run:
    dir: ${output_dir}
  output_subdir: null
  job:
    chdir: false
