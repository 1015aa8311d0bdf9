# Axes (Appendix C.1), natively batched. variant: easy | hard; goals: train | test.
defaults:
  - axes_schema  # the axes section's fields (torchrl_sosf.experiments.config.AxesEnvConfig)
  - _self_
name: axes
variant: hard
goals: train
num_envs: 64
max_steps: 25
# observation: contextual (easy R^13: distances + active goal) | paper (easy R^8, Section 4.1); hard is R^4
observation: contextual
# arena half-width in units of goal_radius (walls, like Metaworld's hand limits); null: no walls
arena_scale: 2.0
