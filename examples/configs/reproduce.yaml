# Reproduce the paper's Figure 3 table: 3 seeds x {linear, second-order} x
# {easy, hard}, train then transfer, plus the random baseline.
#   python examples/reproduce.py                  # Axes (preset=full): docs/results/axes
#   python examples/reproduce.py preset=fast      # Axes, a few minutes, for CI
#   python examples/reproduce.py preset=reacher   # Reacher: docs/results/reacher
#   python examples/reproduce.py preset=reacher_fast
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
