"""Doom (ViZDoom) environment of the paper: four rooms, USE-doors, a random goal item.

* :class:`DoomEnv`: a TorchRL ``EnvBase`` over one ViZDoom game (needs the ``doom``
  extra; the import of ``vizdoom`` happens when a ``DoomEnv`` is built).
* :func:`make_doom_env`: ``DoomEnv`` + the paper's pixel stack (4 stacked RGB
  frames of 84x84, i.e. a ``(12, 84, 84)`` float observation).
* :class:`DoomStackEnv`: the same observation built inside the env (no TorchRL
  transforms, 1.6-2x the steps/s; ``make_doom_env(fast=True)``).
* :class:`DoomBatchEnv`: several ``DoomStackEnv`` games stepped in one ``_step``
  (batch size ``[num_envs]``; TorchRL's per-step cost paid once for all games).
* :func:`generate_four_rooms_wad`, :func:`four_rooms_layout`: the scenario generator;
  :data:`SCENARIOS`: the built-in scenarios by name (a :class:`BuiltinScenario` each:
  layout builder, its defaults, the WAD), read by ``DoomEnv``, the config checks and the
  training builder.
* :class:`PixelStack`, :class:`FramePipeline`: the stacked observation, defined once
  (:mod:`~torchrl_sosf.envs.doom.frames`) for the transform stack, ``DoomStackEnv``
  and ``DoomBatchEnv``.
* :class:`TorchResize`: a torchvision-free resize transform.
* :mod:`~torchrl_sosf.envs.doom.wad`: WAD checks before ViZDoom sees a file (header,
  lump directory, maps, exits, actor classes, pickup removal).
* :mod:`~torchrl_sosf.envs.doom.engine`: the engine process on a leash (own process
  group, dies with its parent, scratch files out of the working directory).
"""

from torchrl_sosf.envs.doom.batched import DoomBatchEnv
from torchrl_sosf.envs.doom.env import ACTIONS, DoomEnv
from torchrl_sosf.envs.doom.factory import make_doom_env
from torchrl_sosf.envs.doom.frames import FramePipeline, PixelStack
from torchrl_sosf.envs.doom.scenario import (
    DOOR_MODES,
    GOAL_CLASS,
    SCENARIOS,
    BuiltinScenario,
    Door,
    FourRoomsLayout,
    Rect,
    Room,
    build_decorate,
    build_textmap,
    default_cache_dir,
    four_rooms_layout,
    generate_four_rooms_wad,
)
from torchrl_sosf.envs.doom.stacked import DoomStackEnv
from torchrl_sosf.envs.doom.transforms import TorchResize

__all__ = [
    "ACTIONS",
    "DoomEnv",
    "DoomStackEnv",
    "DoomBatchEnv",
    "make_doom_env",
    "TorchResize",
    "PixelStack",
    "FramePipeline",
    "SCENARIOS",
    "BuiltinScenario",
    "GOAL_CLASS",
    "DOOR_MODES",
    "Door",
    "FourRoomsLayout",
    "Rect",
    "Room",
    "build_decorate",
    "build_textmap",
    "default_cache_dir",
    "four_rooms_layout",
    "generate_four_rooms_wad",
]
