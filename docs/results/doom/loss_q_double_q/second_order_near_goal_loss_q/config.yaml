env:
  name: doom
  variant: hard
  goals: train
  num_envs: 4
  max_steps: 300
  parallel: false
  random_region: null
  random_prob: 0.5
  observation: contextual
  arena_scale: 2.0
  max_restarts: 100
  step_timeout: null
  scenario: four_rooms
  map_name: MAP01
  goal: exit
  goal_reward: fixed
  agent_spawn: null
  goal_spawn: null
  spawn_regions: null
  goal_item: SOSFGoal
  goal_item_radius: 20.0
  goal_distance_start: 192.0
  goal_distance_frames: 1000000000
  min_goal_distance: 128.0
  remove_map_pickups: false
  terminal_frame: black
  action_repeat: 1
  action_scale: 0.01
  observation_norm: none
  observe_mocap: false
model:
  name: second_order
  beta: 1.0
  feature_dim: 32
  z_factor: 2
  num_hidden: 2
  rank: null
  observation_key: observation
  num_policies: null
  encoder_activation: relu
  encoder_hidden_factor: 0
  reconstruction: true
  conv_strides: dqn
  reconstruct: newest
  channels_last: false
loss:
  gamma: 0.99
  loss_function: l2
  terminal: stop
  td_trains_encoder: false
  q_td_weight: 1.0
optim:
  lr: 0.00025
  adam_eps: 1.0e-08
  fused: true
  batch_size: 32
  updates_per_batch: 12
  update_scheme: joint
  max_grad_norm: 10.0
  compile: false
target:
  kind: hard
  period_frames: 5000
  tau: 0.01
collector:
  total_frames: 60000
  frames_per_batch: 64
  init_random_frames: 5000
  backend: single
  num_workers: 2
  ray_address: null
exploration:
  kind: egreedy
  eps_init: 1.0
  eps_end: 0.05
  annealing_frames: 30000
  alpha_init: 2.0
  alpha_end: 0.1
  kappa_init: 1.0
  kappa_end: 0.0
buffer:
  size: 15000
  terminal_fraction: 0.125
eval:
  interval_frames: 20000
  num_envs: 4
  steps: 600
logger:
  backend: csv
  project: torchrl-sosf
  wandb_mode: offline
transfer:
  checkpoint: null
  init_value: 0.1
  init_noise: 0.1
  lr_factor: 2.0
  gpi: true
mode: train
seed: 0
device: cpu
output_dir: /work/probes/s8/qtd1
metric_window: 5000
progress: false
progress_position: 0
checkpoint_interval_frames: 20000
resume: false
on_nonfinite: stop
