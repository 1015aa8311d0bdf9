# @package _global_
# Same pipeline at a small size (CI smoke test): not a result.
output_dir: runs/exploration_transfer_fast
seeds: [0, 1]
kinds: [egreedy, lambda_uniform, variance_bonus]
train_frames: 4096
train_annealing_frames: 2048
transfer_frames: 3072
transfer_annealing_frames: 2048
workers: 1
overrides:
  collector.init_random_frames: 1024
  optim.updates_per_batch: 2
  eval.interval_frames: 1024
  eval.steps: 10
transfer_overrides:
  transfer.init_noise: 0.1
