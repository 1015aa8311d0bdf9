# Axes (Appendix C.1), natively batched. variant: easy | hard; goals: train | test.
name: axes
variant: hard
goals: train
num_envs: 64
max_steps: 25
