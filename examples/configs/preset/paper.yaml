# @package _global_
# examples/train_doom.py preset=paper: the paper's sizes (z = 256 / 512, Appendix D.3), meant
# for a GPU. The paper gives no frame budget, batch size or buffer size for Doom; those below
# are our choices.
defaults:
  - override /model: doom_second_order
  - _self_

device: auto
env:
  num_envs: 8
  max_steps: 500
  parallel: true
collector:
  total_frames: 3_000_000
  frames_per_batch: 256
  init_random_frames: 50_000
optim:
  lr: 2.5e-4
  batch_size: 32
  updates_per_batch: 64
  update_scheme: joint
target:
  kind: hard
  period_frames: 25_000  # Appendix D: every 25k steps
exploration:  # Appendix D
  eps_init: 1.0
  eps_end: 0.1
  annealing_frames: 250_000
buffer:
  size: 50_000
  frame_once: true  # ~1.2 GB instead of ~8.5 GB
eval:
  interval_frames: 100_000
  num_envs: 4
  steps: 500
metric_window: 50_000
checkpoint_interval_frames: 250_000
checkpoint_buffer: false  # as in cpu: checkpoint_buffer=true keeps the 1.2 GB buffer
