"""TorchRL environments of the paper: Axes (built in), Reacher and Doom (optional extras)."""

from torchrl_sosf.envs.axes import AxesEnv
from torchrl_sosf.envs.gym_registration import register_envs
from torchrl_sosf.envs.restart import RestartingEnv

# `gymnasium.make("torchrl_sosf/AxesHard-v0")` works once this package is imported
register_envs()

__all__ = ["AxesEnv", "ReacherEnv", "DoomEnv", "RestartingEnv"]


def __getattr__(name: str):
    # Reacher and Doom need optional extras; import them only when asked for.
    if name == "ReacherEnv":
        from torchrl_sosf.envs.reacher import ReacherEnv

        return ReacherEnv
    if name == "DoomEnv":
        from torchrl_sosf.envs.doom import DoomEnv

        return DoomEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
