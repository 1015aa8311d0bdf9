# Doom four rooms (Appendix C.3): make_doom_env, uint8 pixels (12, 84, 84) = 4 stacked
# RGB frames, 4 actions, action repeat 5, -0.01 per step, +50 at the goal.
# num_envs > 1: a SerialEnv (parallel: true -> ParallelEnv, one process per game).
name: doom
variant: hard  # unused by Doom (kept for run names)
goals: train  # unused: Doom has no train / test split (Section 4.2)
num_envs: 1
max_steps: 500  # agent steps per episode (StepCounter); the paper gives no limit
parallel: false
