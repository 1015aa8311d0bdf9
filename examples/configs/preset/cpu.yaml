# @package _global_
# examples/train_doom.py preset=cpu (the default): designed for a 2-core laptop CPU, ~90 min
# (docs/envs/doom.md, "The cpu preset"). Our numbers, not the paper's; what differs from the
# paper and why is listed there.
defaults:
  - override /model: doom_cpu_second_order
  - _self_

device: cpu
# 4 games in one DoomBatchEnv; 300-step episodes (more restarts, more spawns seen)
env:
  num_envs: 4
  max_steps: 300
  # spawn curriculum: the goal within 192 units of the agent at first, anywhere
  # on the map from 120k frames on (the last 80k frames: the paper's spawns)
  goal_distance_start: 192.0
  goal_distance_frames: 120_000
  # the goal step ends on a black frame, not a copy of the frame before it:
  # the reward r(s') of reaching the goal is then learnable (docs/envs/doom.md)
  terminal_frame: black
# the decoder reconstructs the newest frame (3 channels, as the paper's): 1.3x updates/s
model:
  reconstruct: newest
collector:
  total_frames: 200_000
  frames_per_batch: 64
  init_random_frames: 5_000
optim:
  lr: 2.5e-4
  batch_size: 32
  updates_per_batch: 12
  update_scheme: joint
target:
  kind: hard
  period_frames: 5_000
# loss_q: the TD loss of the implied Q also trains the encoder and the heads (o, A
# fixed in it). Not the paper's routing: without it phi never encodes the goal in
# view and the near-goal task is not learned (7 % vs 87 %, docs/results/doom).
# double_q (Double DQN targets) and gamma 0.95: with gamma 0.99 the greedy policy
# locked into USE (it leaves the state as it is: a self-loop whose action gap is
# (1 - gamma) V); near-goal greedy, seed 1: 0 of 16 episodes, with 0.95: 63 of 69
loss:
  q_td_weight: 1.0
  double_q: true
  gamma: 0.95
exploration:
  eps_init: 1.0
  eps_end: 0.05
  annealing_frames: 100_000
# 4 of each 32 replayed transitions are goal steps (RareEventSampler): with uniform
# replay the goal's +50 is seen once per ~30-70 updates and never learned.
# frame_once: each frame stored once, the stacks rebuilt when sampled (the same
# batches; ~0.36 GB instead of ~2.5 GB)
buffer:
  size: 15_000
  terminal_fraction: 0.125
  frame_once: true
# greedy evaluation on the full task (no curriculum): 4 games x 600 steps
eval:
  interval_frames: 20_000
  num_envs: 4
  steps: 600
metric_window: 5_000
checkpoint_interval_frames: 20_000
# checkpoints without the replay buffer: a few MB, not up to ~0.36 GB; a resume
# refills it (checkpoint_buffer=true for a resume with the same replay)
checkpoint_buffer: false
