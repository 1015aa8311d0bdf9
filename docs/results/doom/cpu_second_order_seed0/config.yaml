env:
  name: doom
  variant: hard
  goals: train
  num_envs: 1
  max_steps: 500
  parallel: false
  random_region: null
  random_prob: 0.5
model:
  name: second_order
  beta: 1.0
  feature_dim: 32
  z_factor: 2
  num_hidden: 2
  rank: null
  encoder_activation: relu
  encoder_hidden_factor: 0
  reconstruction: true
  conv_strides: dqn
loss:
  gamma: 0.99
  loss_function: l2
optim:
  lr: 0.00025
  adam_eps: 1.0e-08
  fused: true
  batch_size: 32
  updates_per_batch: 8
  update_scheme: joint
  max_grad_norm: 10.0
target:
  kind: hard
  period_frames: 10000
  tau: 0.01
collector:
  total_frames: 150000
  frames_per_batch: 64
  init_random_frames: 5000
exploration:
  kind: egreedy
  eps_init: 1.0
  eps_end: 0.1
  annealing_frames: 75000
  alpha_init: 2.0
  alpha_end: 0.1
  kappa_init: 1.0
  kappa_end: 0.0
buffer:
  size: 10000
eval:
  interval_frames: 25000
  num_envs: 1
  steps: 500
logger:
  backend: none
  project: torchrl-sosf
  wandb_mode: offline
transfer:
  checkpoint: null
  init_value: 0.1
  init_noise: 0.0
  lr_factor: 2.0
mode: train
seed: 0
device: cpu
output_dir: null
metric_window: 5000
progress: false
progress_position: 0
checkpoint_interval_frames: 25000
