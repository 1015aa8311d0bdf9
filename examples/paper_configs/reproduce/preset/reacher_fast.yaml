# @package _global_
# The Reacher pipeline at a small size (CI smoke test): not the paper's numbers. The
# settings of preset=reacher (the learnable env=reacher setting), with 8 envs and few frames.
environment: reacher
# the paper's losses, as env=reacher (loss=sf_dqn is not measured on Reacher yet)
loss: paper
output_dir: runs/reproduce_reacher_fast
seeds: [0, 1]
train_frames: 4096
transfer_frames: 2048
train_annealing_frames: 2048
transfer_annealing_frames: 1024
random_steps: 200
overrides:
  env.num_envs: 8
  env.max_steps: 150
  env.action_repeat: 3
  env.observation_norm: centred
  env.observe_mocap: true
  optim.lr: 0.0005
  exploration.eps_end: 0.05
  model.z_factor: 4
  model.num_hidden: 2
  model.reconstruction: false
  collector.init_random_frames: 1024
  optim.updates_per_batch: 4
  eval.interval_frames: 2048
  eval.num_envs: 4
  eval.steps: 160
