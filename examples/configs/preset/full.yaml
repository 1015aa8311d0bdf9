# @package _global_
# The paper's schedule: epsilon annealed over 250k frames (train) / 200k (transfer).
output_dir: docs/results/axes
seeds: [0, 1, 2]
train_frames: 300000
transfer_frames: 250000
train_annealing_frames: 250000
transfer_annealing_frames: 200000
overrides:
  # The paper's observation (Section 4.1: easy R^8, the 8 goal distances; hard R^4) in the
  # bounded arena (AxesEnv's default arena_scale=2: walls at 2 x goal_radius).
  env.observation: paper
  # Transfer init: Appendix E sets o, L, R to the constant 0.1, Section 4.4 says the
  # reward weights are "randomly initialize[d]". With L = R constant, A = L R^T is rank
  # one and gradient descent keeps it so; N(0, 0.1^2) noise on top breaks the symmetry
  # (Second-Order SF hard transfer, seed 0: -3.51 -> -2.11). See docs/results/axes/README.md.
  transfer.init_noise: 0.1
