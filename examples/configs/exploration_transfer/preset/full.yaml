# @package _global_
# The paper's schedule (Appendix D/E): 300k training frames with epsilon annealed over
# 250k, 250k transfer frames with the exploration annealed over 200k; 3 seeds.
output_dir: docs/results/lambda
seeds: [0, 1, 2]
kinds: [egreedy, lambda_uniform, lambda_gaussian, lambda_per_entry, variance_bonus]
train_frames: 300000
train_annealing_frames: 250000
transfer_frames: 250000
transfer_annealing_frames: 200000
overrides: {}
transfer_overrides:
  # as docs/results/axes (preset/full.yaml): noise on the constant 0.1 init of o, L, R
  # breaks the rank-one symmetry of A = L R^T
  transfer.init_noise: 0.1
