# @package _global_
# Shorter than the paper (Appendix D/E: 300k + 250k frames, annealed over 250k / 200k)
# to fit the 2-core machine: 200k training frames (epsilon annealed over 150k), 150k transfer
# frames (exploration annealed over 120k); 3 seeds.
output_dir: docs/results/lambda
seeds: [0, 1, 2]
kinds: [egreedy, lambda_uniform, lambda_gaussian, lambda_per_entry, variance_bonus]
train_frames: 200000
train_annealing_frames: 150000
transfer_frames: 150000
transfer_annealing_frames: 120000
overrides: {}
transfer_overrides:
  # as docs/results/axes (preset/full.yaml): noise on the constant 0.1 init of o, L, R
  # breaks the rank-one symmetry of A = L R^T
  transfer.init_noise: 0.1
