# Transfer benchmark: frames to reach the test goals, per transfer.mode, beside training
# from scratch (the SF model and a stock DQN).
#   python examples/transfer_benchmark.py                    # Axes (preset=axes)
#   python examples/transfer_benchmark.py preset=axes_fast   # a small smoke run (CI)
#   python examples/transfer_benchmark.py preset=reacher     # Reacher
#   python examples/transfer_benchmark.py output_dir=docs/results/transfer/axes  # the committed table
defaults:
  - transfer_benchmark_schema
  - preset: axes
  - override hydra/job_logging: disabled  # no .log file among the results
  - _self_

hydra:
  run:
    dir: ${output_dir}
  output_subdir: null
  job:
    chdir: false
