# @package _global_
# Axes: the reproduction's settings (examples/paper_configs/reproduce/preset/full.yaml):
# the paper's observation, the task-id model on easy, the transfer init noise.
environment: axes
output_dir: runs/transfer_benchmark_axes
seeds: [0, 1, 2]
train_frames: 300000
train_annealing_frames: 250000
transfer_frames: 60000
scratch_frames: 150000
annealing_frames: 50000
eval_interval: 5000
overrides:
  env.observation: paper
  transfer.init_noise: 0.1
variant_overrides:
  easy:
    model.num_policies: 4
scratch_overrides:
  # the test goals' task ids are 4..7: one head per goal id
  easy:
    model.num_policies: 8
