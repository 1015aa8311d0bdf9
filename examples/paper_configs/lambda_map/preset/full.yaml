# @package _global_
# Shorter than Appendix D (300k frames, annealed over 250k) to fit the 2-core machine.
output_dir: docs/results/lambda
seeds: [0, 1, 2]
random_prob: 0.5
train_frames: 200000
annealing_frames: 150000
overrides: {}
