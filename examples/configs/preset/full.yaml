# @package _global_
# The paper's schedule: epsilon annealed over 250k frames (train) / 200k (transfer).
output_dir: docs/results/axes
seeds: [0, 1, 2]
train_frames: 300000
transfer_frames: 250000
train_annealing_frames: 250000
transfer_annealing_frames: 200000
