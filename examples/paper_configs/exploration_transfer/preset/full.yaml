# @package _global_
# 3 seeds, every exploration kind. Frame budgets are the env's (ENV_BUDGETS in
# examples/exploration_transfer.py): Axes 200k training frames (epsilon annealed over 150k)
# and 150k transfer frames (annealed over 120k), shorter than the paper's (Appendix D/E:
# 300k + 250k, annealed over 250k / 200k) to fit the 2-core machine; Reacher env=reacher's
# 200k (annealed over 75k) and 100k transfer frames (annealed over 50k).
output_dir: docs/results/lambda
seeds: [0, 1, 2]
kinds: [egreedy, lambda_uniform, lambda_gaussian, lambda_per_entry, variance_bonus]
overrides: {}
transfer_overrides:
  # as docs/results/axes (examples/paper_configs/reproduce/preset/full.yaml): noise on the constant 0.1 init of o, L, R
  # breaks the rank-one symmetry of A = L R^T
  transfer.init_noise: 0.1
