# Doom four rooms (Appendix C.3): make_doom_env, uint8 pixels (12, 84, 84) = 4 stacked
# RGB frames, 4 actions, action repeat 5, -0.01 per step, +50 at the goal.
# num_envs > 1: one DoomBatchEnv (the games stepped in one _step; parallel: true -> a
# ParallelEnv, one process per game).
defaults:
  - doom_schema  # the doom section's fields (torchrl_sosf.experiments.config.DoomEnvConfig)
  - _self_
name: doom
variant: hard  # unused by Doom (kept for run names)
goals: train  # unused: Doom has no train / test split (Section 4.2)
num_envs: 1
max_steps: 500  # agent steps per episode (StepCounter); the paper gives no limit
parallel: false
# The scenario (DoomEnv's arguments; docs/envs/doom.md, "Bring your own map"):
scenario: four_rooms  # or a path to a .wad file
map_name: MAP01
goal: exit  # exit | item (ITEMCOUNT rises) | variable:NAME (e.g. variable:AMMO2 rises)
goal_reward: fixed  # fixed (+50) | delta (the goal variable's change, item / variable: goals)
agent_spawn: null  # random | map | null (random where spawn regions are known)
goal_spawn: null  # random (summon goal_item) | map | null (random for four_rooms, else map)
spawn_regions: null  # [[x0, y0, x1, y1], ...] in map units, for random spawns in a .wad
goal_item: SOSFGoal  # actor class summoned by goal_spawn=random (e.g. Clip, Medikit)
goal_item_radius: 20.0  # its Radius (summon places it 2 * radius + 16 ahead of the player)
door_mode: raise  # four_rooms: raise (the paper's: USE opens, it closes) | open | none (doorways; a control)
min_goal_distance: 128.0
remove_map_pickups: false  # goal_spawn=random: play the map without its own pickups
terminal_frame: last  # last (the frame before the goal, as the engine leaves it) | black (all zeros)
