# @package _global_
# Reacher: the reproduction's learnable setting (examples/paper_configs/reproduce/preset/
# reacher.yaml, loss=paper as env=reacher); no DQN control here (Reacher's is
# benchmarks/reacher_dqn_control.py).
environment: reacher
loss: paper
output_dir: runs/transfer_benchmark_reacher
seeds: [0, 1, 2]
train_frames: 200000
train_annealing_frames: 75000
transfer_frames: 100000
scratch_frames: 200000
annealing_frames: 50000
eval_interval: 10000
dqn_control: false
overrides:
  env.num_envs: 16
  env.max_steps: 150
  env.action_repeat: 3
  env.action_scale: 0.01
  env.observation_norm: centred
  env.observe_mocap: true
  collector.frames_per_batch: 512
  optim.lr: 0.0005  # Appendix D.2
  optim.updates_per_batch: 64  # 1 update per 8 frames
  target.tau: 0.005
  exploration.eps_end: 0.05  # Appendix D.2 and E
  model.z_factor: 4
  model.num_hidden: 2
  model.reconstruction: false
  eval.num_envs: 16
  eval.steps: 300  # two full episodes per env
  transfer.init_noise: 0.1  # as on Axes: breaks the rank-one constant init of A
variant_overrides:
  # as on Axes: one psi / Lambda head and reward row per train goal (the "task_id" entry).
  # With one head the easy features collapse onto the reward: the reward is the active
  # goal's distance (an input), so phi need not say where the hand is, and the greedy
  # policy cannot tell which way to go (docs/results/reacher/README.md)
  easy:
    model.num_policies: 4
scratch_overrides:
  easy:
    model.num_policies: 8
