"""Choice constants of the optional envs, importable without their extras.

``experiments.config`` derives its choices from these, and the base install (no
``reacher`` or ``doom`` extra, so no MuJoCo or ViZDoom) must still import the config.

Examples:
    >>> from torchrl_sosf.envs.options import OBSERVATION_NORMS
    >>> OBSERVATION_NORMS
    ('none', 'centred')
"""

__all__ = ["OBSERVATION_NORMS", "DOOR_MODES", "GOAL_DISTANCE_METRICS"]

#: ``ReacherEnv(observation_norm=...)``: raw metres, or centred positions and scaled distances
OBSERVATION_NORMS: tuple[str, ...] = ("none", "centred")

#: ``four_rooms_layout(door_mode=...)``: a closing door, a door that stays open, no door
DOOR_MODES: tuple[str, ...] = ("raise", "open", "none")

#: ``DoomEnv(goal_distance_metric=...)``: a straight line, or the walk through the doors
GOAL_DISTANCE_METRICS: tuple[str, ...] = ("euclidean", "path")
