# @package _global_
# Reacher (Appendix C.2, D.2): Sawyer end-effector to a 3-D goal, 9 discrete actions,
# 150 steps or within 7 cm. Needs the `reacher` extra. variant: easy | hard.
#   python examples/train.py env=reacher env.variant=hard
env:
  name: reacher
  variant: hard
  goals: train
  num_envs: 8
  max_steps: 150
optim:
  lr: 0.0005  # Appendix D.2
exploration:
  eps_end: 0.05  # Appendix D.2
