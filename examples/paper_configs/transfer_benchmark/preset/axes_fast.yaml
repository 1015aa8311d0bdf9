# @package _global_
# The same pipeline at a small size (CI smoke test): not a result.
environment: axes
output_dir: runs/transfer_benchmark_fast
seeds: [0]
variants: [hard]
models: [second_order]
train_frames: 4096
train_annealing_frames: 2048
transfer_frames: 2048
scratch_frames: 2048
annealing_frames: 1024
eval_interval: 1024
workers: 1
overrides:
  env.observation: paper
  collector.init_random_frames: 512
  optim.updates_per_batch: 2
  eval.steps: 30
