# Figure 6: epsilon-greedy vs Lambda-guided exploration during transfer (Section 4.6).
#   python examples/exploration_transfer.py               # full: docs/results/lambda
#   python examples/exploration_transfer.py preset=fast   # a small smoke run
#   python examples/exploration_transfer.py env=reacher output_dir=runs/lambda_reacher
defaults:
  - exploration_transfer_schema
  - preset: full
  - override hydra/job_logging: disabled  # no .log file among the results
  - _self_

hydra:
  run:
    dir: ${runs_dir}
  output_subdir: null
  job:
    chdir: false
