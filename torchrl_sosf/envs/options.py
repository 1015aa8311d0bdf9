"""Choice constants of the optional envs, importable without their extras.

``experiments.config`` derives its choices from these, and the base install (no
``reacher`` extra, so no MuJoCo) must still import the config.

Examples:
    >>> from torchrl_sosf.envs.options import OBSERVATION_NORMS
    >>> OBSERVATION_NORMS
    ('none', 'centred')
"""

__all__ = ["OBSERVATION_NORMS"]

#: ``ReacherEnv(observation_norm=...)``: raw metres, or centred positions and scaled distances
OBSERVATION_NORMS: tuple[str, ...] = ("none", "centred")
