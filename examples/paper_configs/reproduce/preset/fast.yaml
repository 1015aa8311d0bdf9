# @package _global_
# Same pipeline at a small size (CI smoke test): not the paper's numbers.
output_dir: runs/reproduce_fast
seeds: [0, 1]
train_frames: 8192
transfer_frames: 4096
train_annealing_frames: 4096
transfer_annealing_frames: 2048
random_steps: 100
overrides:
  collector.init_random_frames: 1024
  optim.updates_per_batch: 4
  eval.interval_frames: 4096
  eval.steps: 30
  env.observation: paper  # as preset=full
variant_overrides:
  easy:
    model.num_policies: 4  # as preset=full
