# @package _global_
defaults:
  - reacher_schema@env  # the reacher section's fields (torchrl_sosf.experiments.config.ReacherEnvConfig)
  # the paper's losses: the learnable Reacher is measured with them (loss=sf_dqn is not yet)
  - override /loss: paper
# Reacher (Appendix C.2, D.2): Sawyer end-effector to a 3-D goal, 9 discrete actions,
# 150 steps or within 7 cm. Needs the `reacher` extra. variant: easy | hard.
#   python examples/train.py env=reacher env.variant=hard
# The env settings are the learnable ones of docs/envs/reacher.md (a documented deviation):
# the paper-literal env is env.action_repeat=1 env.observation_norm=none env.observe_mocap=false
env:
  name: reacher
  variant: hard
  goals: train
  num_envs: 16
  max_steps: 150
  action_repeat: 3  # 3 Metaworld steps (3 cm of mocap motion) per env step
  action_scale: 0.01  # Metaworld's 1 cm per step
  observation_norm: centred  # positions (p - (0, 0.6, 0.2)) / 0.2, distances / 0.2
  observe_mocap: true  # the hidden mocap target's offset from the hand: a Markov observation
# loop: the settings of the stock-DQN control (benchmarks/reacher_dqn_control.py), with which
# both SF models' greedy policies reach the train goals (docs/results/reacher/README.md)
collector:
  total_frames: 200000  # about 7-12 min on the 2-core machine (load 3-8)
  frames_per_batch: 512  # 16 envs x 32 steps
optim:
  lr: 0.0005  # Appendix D.2
  updates_per_batch: 64  # 1 update per 8 frames (the Axes default is 1 per 32)
target:
  tau: 0.005
exploration:
  eps_end: 0.05  # Appendix D.2
  annealing_frames: 75000  # eps 1 -> 0.05 over 75k frames (the control's first half)
model:
  # psi / Lambda pathways: two hidden layers of 4z (the Axes default is two of z, the paper's
  # Reacher budget one of 2z: model.z_factor=2 model.num_hidden=1, 7,266 second-order
  # parameters on the paper-literal env against the paper's 7,318). Wider heads and no
  # reconstruction are deviations (docs/results/reacher/README.md): with the paper's losses
  # the shared encoder fits the reward to 2-3 cm RMS, as much as a greedy step changes it
  # (3 cm), and greedy reaching fails (Linear SF 25 %, Second-Order SF 0 % at 150k frames).
  # Hard: Second-Order 15,972 parameters, Linear 32,928. model.reconstruction=true restores
  # the paper's loss.
  z_factor: 4
  num_hidden: 2
  reconstruction: false
eval:
  num_envs: 16
  steps: 300  # two full 150-step episodes per env, so eval/episode_return is defined
