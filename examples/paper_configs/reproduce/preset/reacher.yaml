# @package _global_
# Reacher columns of Figure 3: 3 seeds x {linear, second-order} x {easy, hard}, train
# then transfer, on the learnable Reacher setting of `env=reacher` (examples/configs/env/
# reacher.yaml; a documented deviation, docs/results/reacher/README.md): action repeat 3,
# centred observations with the mocap offset, no reconstruction loss, psi / Lambda pathways
# of two hidden layers of 4z, the stock-DQN control's loop. A test checks that every
# env / loop / model setting below equals env=reacher's.
# The paper-literal run (Appendix D.2 / E: 300k + 250k frames, eps annealed over 250k /
# 200k, 8 envs, one hidden layer of 2z, reconstruction on) is kept as preset=reacher_paper.
environment: reacher
# the paper's losses, as env=reacher (loss=sf_dqn is not measured on Reacher yet)
loss: paper
# runs/ is not committed; the committed table: output_dir=docs/results/reacher
output_dir: runs/reproduce_reacher
seeds: [0, 1, 2]
train_frames: 200000
transfer_frames: 100000
train_annealing_frames: 75000  # as env=reacher: eps 1 -> 0.05 over the first 75k frames
transfer_annealing_frames: 50000
random_steps: 3000  # per env: 48k random steps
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
