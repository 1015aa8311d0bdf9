# @package _global_
# The paper's schedule: epsilon annealed over 250k frames (train) / 200k (transfer).
# runs/ is not committed; the committed table: output_dir=docs/results/axes
output_dir: runs/reproduce_axes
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
variant_overrides:
  easy:
    # The paper's easy R^8 (the 8 goal distances) does not say which goal is active, so a
    # single-head model cannot solve it. One psi / Lambda head and one reward row per train
    # goal, selected by task_id (= goal_id), tells the agent its task without changing the
    # observation; transfer then adds rows for the test goals and acts with GPI. Both models
    # get it, so the budget rule (second-order <= linear) still holds: 7,312 vs 15,920.
    # See docs/results/axes/README.md.
    model.num_policies: 4
