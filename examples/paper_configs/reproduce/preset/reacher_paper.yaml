# @package _global_
# The paper-literal Reacher reproduction (the run of docs/results/reacher/paper_literal/):
# 3 seeds x {linear, second-order} x {easy, hard}, train
# then transfer; Appendix D.2 / E settings (lr 5e-4, final epsilon 0.05, eps annealed
# over 250k frames in training and 200k in transfer).
environment: reacher
# the paper's losses, as env=reacher (loss=sf_dqn is not measured on Reacher yet)
loss: paper
# runs/ is not committed; the committed table: output_dir=docs/results/reacher/paper_literal
output_dir: runs/reproduce_reacher/paper_literal
seeds: [0, 1, 2]
train_frames: 300000
transfer_frames: 250000
train_annealing_frames: 250000
transfer_annealing_frames: 200000
random_steps: 3000  # per env: about 160 random episodes of 150 steps
overrides:
  # the paper-literal env and losses (env=reacher defaults to the learnable setting)
  env.action_repeat: 1
  env.observation_norm: none
  env.observe_mocap: false
  model.reconstruction: true
  env.num_envs: 8
  env.max_steps: 150
  optim.lr: 0.0005  # Appendix D.2
  exploration.eps_end: 0.05  # Appendix D.2 and E
  # psi / Lambda pathways one hidden layer of 2z: 7,266 second-order parameters on
  # Reacher-hard, the paper's count is 7,318 (z_factor 1 with two layers: 4,098)
  model.z_factor: 2
  model.num_hidden: 1
  eval.num_envs: 16
  eval.steps: 300  # two full episodes per env
  transfer.init_noise: 0.1  # as on Axes: breaks the rank-one constant init of A
