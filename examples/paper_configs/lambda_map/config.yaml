# Figure 5: Lambda over the state space of half-random Axes, with a deterministic control.
#   python examples/lambda_map.py                # full: docs/results/lambda
#   python examples/lambda_map.py preset=fast    # a small smoke run
defaults:
  - lambda_map_schema
  - preset: full
  - override hydra/job_logging: disabled  # no .log file among the results
  - _self_

hydra:
  run:
    dir: ${runs_dir}
  output_subdir: null
  job:
    chdir: false
