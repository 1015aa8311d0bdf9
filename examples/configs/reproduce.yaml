# Reproduce the paper's Axes table (Figure 3): 3 seeds x {linear, second-order} x
# {easy, hard}, train then transfer, plus the random baseline.
#   python examples/reproduce_axes.py                 # full: docs/results/axes
#   python examples/reproduce_axes.py preset=fast     # a few minutes, for CI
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
