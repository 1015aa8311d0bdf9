# @package _global_
# Same pipeline at a small size (CI smoke test): not a result.
output_dir: runs/lambda_map_fast
train_frames: 4096
annealing_frames: 2048
grid_cells: 3
workers: 1
overrides:
  collector.init_random_frames: 1024
  optim.updates_per_batch: 2
  eval.interval_frames: 2048
  eval.steps: 10
seeds: [0]
inner_cells: 2
