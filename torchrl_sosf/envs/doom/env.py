"""TorchRL environment over one ViZDoom game: the four-room task of the paper (App. C.3)."""

from __future__ import annotations

import difflib
import math
import os
import re
import threading
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, OneHot, Unbounded
from torchrl.envs import EnvBase

from torchrl_sosf._compat import native_frame_skip, new_tensordict
from torchrl_sosf._validation import check_int
from torchrl_sosf.envs.doom.engine import EngineLeash
from torchrl_sosf.envs.doom.scenario import (
    GOAL_CLASS,
    SCENARIOS,
    BuiltinScenario,
    FourRoomsLayout,
    Rect,
    default_cache_dir,
)
from torchrl_sosf.envs.doom.wad import engine_classes, pickup_types, read_wad, strip_pickups
from torchrl_sosf.envs.options import GOAL_DISTANCE_METRICS
from torchrl_sosf.envs.restart import EnvHangError

__all__ = [
    "DoomEnv",
    "ACTIONS",
    "SCENARIOS",
    "GOALS",
    "GOAL_REWARDS",
    "TERMINAL_FRAMES",
    "SUMMON_PLAYER_RADIUS",
]

_IMPORT_MSG = "DoomEnv needs the `doom` extra: pip install 'torchrl-sosf[doom]'"

ACTIONS = ("forward", "turn_left", "turn_right", "use")
"""The four discrete actions, in the order of the one-hot action vector."""

GOALS = ("exit", "item", "variable:NAME", "item_count", "('game_variable', NAME)")
"""Allowed goal rules (see :class:`DoomEnv`); ``"item"`` = ``"item_count"``,
``"variable:NAME"`` = ``("game_variable", NAME)``."""

GOAL_REWARDS = ("fixed", "delta")
"""Named goal rewards: ``"fixed"`` (= 50, or any number) or ``"delta"`` (the variable's change)."""

TERMINAL_FRAMES = ("last", "black")
"""The screen of an episode's terminal state (see :class:`DoomEnv`, ``terminal_frame``)."""

_DEFAULT_GOAL_REWARD = 50.0
# Games whose engine call hung: kept referenced so that their destructor never runs
# (it would wait on the stopped engine, see EngineLeash.abandon).
_ABANDONED: list = []

SUMMON_PLAYER_RADIUS = 16.0
"""ZDoom's ``summon`` puts the item ``2 * item_radius + player_radius`` in front of the player."""

_RESOLUTION_RE = re.compile(r"^(?:RES_)?(\d+)[xX](\d+)$")


# DoomGame setters of what the agent never sees (HUD, weapon, effects), all turned off
_RENDERING_OFF = (
    "set_render_hud",
    "set_render_minimal_hud",
    "set_render_crosshair",
    "set_render_weapon",
    "set_render_decals",
    "set_render_particles",
    "set_render_effects_sprites",
    "set_render_messages",
    "set_render_corpses",
    "set_render_screen_flashes",
)


def _import_vizdoom():
    try:
        import vizdoom
    except ImportError as err:  # pragma: no cover - exercised only without vizdoom
        raise ImportError(_IMPORT_MSG) from err
    return vizdoom


def _as_rect(value, field: str) -> Rect:
    if isinstance(value, Rect):
        return value
    try:
        x0, y0, x1, y1 = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(
            f"{field} must be a sequence of (x0, y0, x1, y1) rectangles; got {value!r}"
        ) from None
    if not (x1 > x0 and y1 > y0):
        raise ValueError(f"{field}: rectangle needs x1 > x0 and y1 > y0; got {value!r}")
    return Rect(x0, y0, x1, y1)


_EMPTY = torch.Size([])


def _make_td(source: dict, device) -> TensorDict:
    """An unbatched TensorDict of ready tensors, skipping the constructor's checks."""
    return new_tensordict(source, batch_size=_EMPTY, device=device)


@native_frame_skip  # make_action(action, frame_skip) repeats the action itself
class DoomEnv(EnvBase):
    """The Doom navigation task of the paper as a TorchRL environment.

    One ViZDoom game, headless. Each agent step repeats the chosen action for
    ``frame_skip`` tics (``make_action(action, frame_skip)``). The default scenario
    ``"four_rooms"`` is generated at run time (see
    :func:`~torchrl_sosf.envs.doom.generate_four_rooms_wad`): four rooms joined by
    doors the agent opens with ``USE``; the agent and a goal item are spawned at a
    random point (and the agent at a random angle) of a random room at every reset.

    Observations: ``"pixels"``, the RGB screen ``uint8 (H, W, 3)``; with
    ``return_position=True`` also ``"position"``, ``float32 (3,)`` = map ``x``, ``y``
    and the angle in degrees (for analysis, not meant as an agent input).
    Actions: ``OneHot(4)`` (or ``Categorical(4)``): forward, turn left, turn right,
    use. Reward: ``step_reward`` every agent step, plus ``goal_reward`` on the step
    that reaches the goal; that step is ``terminated``. The base env never
    truncates: add a :class:`~torchrl.envs.transforms.StepCounter` (as
    :func:`~torchrl_sosf.envs.doom.make_doom_env` does).

    A ``.wad`` scenario (and the ``iwad``) is read before ViZDoom sees it (see
    :func:`~torchrl_sosf.envs.doom.wad.read_wad`): a file that is not a WAD, a broken
    lump directory or a ``map_name`` the WAD does not have raises a ``ValueError``
    naming the file (and listing its maps). A goal that cannot be reached warns
    (``goal="exit"`` on a map with nothing that exits it) or raises (a random
    ``goal_item`` class that neither the engine nor the WAD defines). The engine runs
    in its own process group, is killed with the env (``close``, garbage collection,
    the parent's death) and keeps its files in a scratch directory (see
    :class:`~torchrl_sosf.envs.doom.engine.EngineLeash`).

    Args:
        scenario: a built-in scenario, a name of :data:`SCENARIOS` (``"four_rooms"``), or
            a path to a ``.wad`` file (e.g.
            ``vizdoom.scenarios_path + "/my_way_home.wad"``).
        map_name: map to play; default ``"MAP01"``.
        goal: when the goal is reached. ``"exit"``: the map is exited (the episode
            ends in the engine without the player dying); ``"item"`` (or
            ``"item_count"``): the ``ITEMCOUNT`` game variable increases;
            ``"variable:NAME"`` (or ``("game_variable", NAME)``): the game variable
            ``NAME`` (e.g. ``"AMMO2"``) rises above its value at the start of the
            episode. Default ``"exit"``.

    Keyword Args:
        frame_skip (int): tics per agent step (action repeat). Default 5.
        screen_resolution: ``(width, height)``, ``"160x120"`` or a ViZDoom name
            ``"RES_160X120"``. Default ``(160, 120)``.
        step_reward (float): reward of every agent step. Default ``-0.01``.
        goal_reward (float or str): extra reward on reaching the goal: a number,
            ``"fixed"`` (= 50) or ``"delta"`` (``"item"`` / ``"variable:NAME"``
            goals only: the change of the variable on that step, e.g. the ammo
            picked up). Default ``50``.
        agent_spawn (str): ``"random"`` (warp to a random point of a random spawn
            region, random angle) or ``"map"`` (the map's own player start).
            Default ``"random"`` when spawn regions are known, else ``"map"``.
        goal_spawn (str): ``"random"`` (``summon goal_item`` at a random point of a
            random spawn region) or ``"map"`` (the goal is whatever the map holds).
            Default ``"random"`` for a built-in scenario, else ``"map"``.
        spawn_regions: rectangles ``(x0, y0, x1, y1)`` in map units where spawns are
            drawn (one is chosen uniformly, then a point in it). Default: the rooms'
            spawn regions of a built-in scenario; required for random spawns in a
            custom WAD.
        goal_item (str): class summoned as the goal. Default ``"SOSFGoal"`` (the
            item of the generated WAD).
        goal_item_radius (float): the ``Radius`` of ``goal_item``; ZDoom's ``summon``
            puts it ``2 * radius + 16`` units in front of the player. Default 20.
        min_goal_distance (float): least distance between the agent's and the goal's
            spawn points. Default 128.
        max_goal_distance (float, optional): largest distance between them (a spawn
            curriculum starts small and grows it, see :meth:`set_max_goal_distance`);
            ``None``: no limit, the paper's spawns. Default ``None``.
        goal_distance_metric (str): what the two limits measure: ``"euclidean"``
            (default, a straight line through walls) or ``"path"`` (the walking distance
            through the doors, :meth:`FourRoomsLayout.path_distance`; ``"four_rooms"``
            only). With ``"path"`` a small limit puts the goal in the next room only when
            the agent spawns near the door between them.
        remove_map_pickups (bool): with ``goal_spawn="random"``, play a copy of the
            map without its own pickups (every ``Inventory`` thing: ammo, health,
            armour, keys, weapons), so that only the summoned item can be the goal.
            Default ``False``.
        terminal_frame (str): the screen of the state an episode ends in (the goal
            reached): ``"last"``, the last frame the engine rendered, i.e. the one
            before the step (the engine renders none after the level exits), or
            ``"black"``, an all-zero frame. With ``"last"`` the terminal state's newest
            frame is that of the state before it, so a reward ``r(s')`` must tell the
            two apart by the older frames alone; ``"black"`` marks the end unmistakably
            (a black screen does not occur in play). Only the ``next`` observation of
            the terminal step differs; nothing acts on it. Default ``"last"``.
        layout (FourRoomsLayout): geometry of the generated map (built-in scenarios only;
            default: the scenario's :meth:`BuiltinScenario.layout`).
        cache_dir: where the generated WAD goes (see
            :func:`~torchrl_sosf.envs.doom.default_cache_dir`).
        iwad: the IWAD; default ViZDoom's ``freedoom2.wad``.
        doom_skill (int): 1-5. Default 3.
        return_position (bool): add the ``"position"`` entry. Default ``True``.
        categorical_action_encoding (bool): ``Categorical(4)`` actions instead of
            ``OneHot(4)``. Default ``False``.
        objects_info (bool): enable ViZDoom's objects info (debugging). Default False.
        engine_timeout (float, optional): seconds ``game.init()`` and each
            ``new_episode()`` may take; past it the engine is killed and
            :class:`~torchrl_sosf.envs.restart.EnvHangError` raised (a
            :class:`~torchrl_sosf.envs.RestartingEnv` then rebuilds the env).
            ``None``: no limit. Default 60.
        seed (int, optional): seed of the spawn RNG. Default: drawn from torch's RNG.
        device: device of the output tensors. Default ``"cpu"``.

    Examples:
        >>> env = DoomEnv()
        >>> td = env.rollout(3)
        >>> td["next", "pixels"].shape
        torch.Size([3, 120, 160, 3])
        >>> env.close()
    """

    batch_locked = True

    def __init__(
        self,
        scenario: str | os.PathLike = "four_rooms",
        map_name: str = "MAP01",
        goal: str | tuple = "exit",
        *,
        frame_skip: int = 5,
        screen_resolution: str | tuple[int, int] = (160, 120),
        step_reward: float = -0.01,
        goal_reward: float = 50.0,
        agent_spawn: str | None = None,
        goal_spawn: str | None = None,
        spawn_regions: Sequence | None = None,
        goal_item: str = GOAL_CLASS,
        goal_item_radius: float = 20.0,
        min_goal_distance: float = 128.0,
        max_goal_distance: float | None = None,
        goal_distance_metric: str = "euclidean",
        remove_map_pickups: bool = False,
        terminal_frame: str = "last",
        layout: FourRoomsLayout | None = None,
        cache_dir: str | os.PathLike | None = None,
        iwad: str | os.PathLike | None = None,
        doom_skill: int = 3,
        return_position: bool = True,
        categorical_action_encoding: bool = False,
        objects_info: bool = False,
        engine_timeout: float | None = 60.0,
        seed: int | None = None,
        device: torch.device | str = "cpu",
    ):
        vzd = _import_vizdoom()
        self._vzd = vzd
        self.game = None  # so that close() works if validation fails
        self._leash = None
        # validation, in the order of the arguments; each part sets its attributes
        builtin = self._init_scenario(scenario, map_name)
        self.goal, self._goal_var = self._parse_goal(goal)
        self.frame_skip = check_int("frame_skip", frame_skip, 1)
        self._resolution_name, self.width, self.height = self._parse_resolution(screen_resolution)
        self._init_rewards(step_reward, goal_reward, goal)
        if isinstance(doom_skill, bool) or doom_skill not in (1, 2, 3, 4, 5):
            raise ValueError(f"doom_skill must be one of 1, 2, 3, 4, 5; got {doom_skill!r}")
        self._init_spawns(builtin, layout, spawn_regions, agent_spawn, goal_spawn)
        self._init_goal_item(goal_item, goal_item_radius, min_goal_distance)
        self.max_goal_distance: float | None = None
        self.set_max_goal_distance(max_goal_distance)
        if goal_distance_metric not in GOAL_DISTANCE_METRICS:
            raise ValueError(
                f"goal_distance_metric must be one of {GOAL_DISTANCE_METRICS}; got "
                f"{goal_distance_metric!r}"
            )
        if goal_distance_metric == "path" and self.layout is None:
            raise ValueError(
                f"goal_distance_metric='path' needs the generated "
                f"{' or '.join(map(repr, SCENARIOS))} layout (its doors); use 'euclidean' "
                "for a custom WAD"
            )
        self.goal_distance_metric = goal_distance_metric
        if terminal_frame not in TERMINAL_FRAMES:
            raise ValueError(
                f"terminal_frame must be one of {TERMINAL_FRAMES}; got {terminal_frame!r}"
            )
        self.terminal_frame = terminal_frame
        self.return_position = bool(return_position)
        self.categorical_action_encoding = bool(categorical_action_encoding)
        self._init_engine_options(remove_map_pickups, engine_timeout)
        self._init_wads(builtin, iwad, cache_dir)

        super().__init__(device=device, batch_size=torch.Size([]))
        self.game = self._start_game(doom_skill, objects_info, cache_dir)
        self._init_episode_state()
        self._make_specs()
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self.set_seed(seed)

    # ---- the parts of __init__, in its order ------------------------------------
    def _init_scenario(self, scenario, map_name) -> BuiltinScenario | None:
        """Sets ``scenario`` and ``map_name``; returns its :data:`SCENARIOS` entry (``None``:
        a ``.wad`` file)."""
        if isinstance(scenario, os.PathLike) or (
            isinstance(scenario, str) and scenario not in SCENARIOS
        ):
            path = Path(scenario).expanduser()
            if path.suffix.lower() != ".wad" or not path.is_file():
                raise ValueError(
                    f"scenario must be one of {tuple(SCENARIOS)} or a path to an existing .wad "
                    f"file; got {scenario!r}"
                )
            self.scenario = str(path)
            builtin = None
        elif isinstance(scenario, str):
            self.scenario = scenario
            builtin = SCENARIOS[scenario]
        else:
            raise ValueError(
                f"scenario must be one of {tuple(SCENARIOS)} or a path to a .wad file; "
                f"got {scenario!r}"
            )
        if not isinstance(map_name, str) or not re.fullmatch(r"MAP\d\d|E\dM\d", map_name.upper()):
            raise ValueError(f"map_name must look like 'MAP01' or 'E1M1'; got {map_name!r}")
        self.map_name = map_name.upper()
        if builtin and not self.map_name.startswith("MAP"):  # a generated UDMF map
            raise ValueError(
                f"map_name of {self.scenario!r} must look like 'MAP01'; got {map_name!r}"
            )
        return builtin

    def _init_rewards(self, step_reward, goal_reward, goal) -> None:
        """Sets ``step_reward`` and ``goal_reward`` (a number or ``"delta"``)."""
        if goal_reward == "fixed":
            goal_reward = _DEFAULT_GOAL_REWARD
        for name, value in (("step_reward", step_reward), ("goal_reward", goal_reward)):
            if value == "delta" and name == "goal_reward":
                continue
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not math.isfinite(value)
            ):
                allowed = "a finite number" + (
                    f" or one of {GOAL_REWARDS}" if name == "goal_reward" else ""
                )
                raise ValueError(f"{name} must be {allowed}; got {value!r}")
        if goal_reward == "delta" and self._goal_var is None:
            raise ValueError(
                f"goal_reward='delta' pays the change of the goal's variable: it needs "
                f"goal='item' or 'variable:NAME'; got goal={goal!r}"
            )
        self.step_reward = float(step_reward)
        self.goal_reward = goal_reward if goal_reward == "delta" else float(goal_reward)

    def _init_spawns(self, builtin, layout, spawn_regions, agent_spawn, goal_spawn) -> None:
        """Sets ``layout``, ``spawn_regions``, ``agent_spawn`` and ``goal_spawn``."""
        if layout is not None and not builtin:
            raise ValueError(
                f"layout is only for a generated scenario (one of {tuple(SCENARIOS)}), "
                "not a .wad file"
            )
        if layout is not None and not isinstance(layout, FourRoomsLayout):
            raise ValueError(f"layout must be a FourRoomsLayout; got {type(layout).__name__}")
        self.layout = (layout or builtin.layout()) if builtin else None

        if spawn_regions is None:
            regions = self.layout.spawn_regions if builtin else ()
        else:
            if isinstance(spawn_regions, (str, bytes)) or not isinstance(spawn_regions, Sequence):
                raise ValueError(
                    f"spawn_regions must be a sequence of (x0, y0, x1, y1); got {spawn_regions!r}"
                )
            regions = tuple(_as_rect(r, "spawn_regions") for r in spawn_regions)
            if not regions:
                raise ValueError("spawn_regions must not be empty")
        self.spawn_regions: tuple[Rect, ...] = tuple(regions)

        spawn_modes = ("random", "map")
        if agent_spawn is None:
            agent_spawn = "random" if self.spawn_regions else "map"
        if goal_spawn is None:
            goal_spawn = "random" if builtin else "map"
        for name, value in (("agent_spawn", agent_spawn), ("goal_spawn", goal_spawn)):
            if value not in spawn_modes:
                raise ValueError(f"{name} must be one of {spawn_modes}; got {value!r}")
            if value == "random" and not self.spawn_regions:
                raise ValueError(f"{name}='random' needs spawn_regions for a custom WAD")
        self.agent_spawn = agent_spawn
        self.goal_spawn = goal_spawn

    def _init_goal_item(self, goal_item, goal_item_radius, min_goal_distance) -> None:
        """Sets the summoned goal's class, its pick-up radius and its distance to the agent."""
        if not isinstance(goal_item, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", goal_item):
            raise ValueError(f"goal_item must be an actor class name; got {goal_item!r}")
        self.goal_item = goal_item
        for name, value in (
            ("goal_item_radius", goal_item_radius),
            ("min_goal_distance", min_goal_distance),
        ):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0:
                raise ValueError(f"{name} must be a number >= 0; got {value!r}")
        self.goal_item_radius = float(goal_item_radius)
        self.min_goal_distance = float(min_goal_distance)

    def set_max_goal_distance(self, distance: float | None) -> None:
        """Limits the goal's spawn to ``distance`` map units from the agent's (``None``: no
        limit); applies from the next reset. A spawn curriculum calls it as training goes.

        Examples:
            >>> env = DoomEnv(seed=0, max_goal_distance=200.0)
            >>> _ = env.reset()
            >>> import math
            >>> 128 <= math.dist(env.agent_start[:2], env.goal_position) <= 200
            True
            >>> env.set_max_goal_distance(None)  # the paper's spawns again
            >>> env.close()
        """
        if distance is not None and (
            isinstance(distance, bool)
            or not isinstance(distance, (int, float))
            or not math.isfinite(distance)
            or distance < self.min_goal_distance
        ):
            raise ValueError(
                f"max_goal_distance must be None (no limit) or a number >= min_goal_distance "
                f"({self.min_goal_distance}); got {distance!r}"
            )
        self.max_goal_distance = None if distance is None else float(distance)

    def _init_engine_options(self, remove_map_pickups, engine_timeout) -> None:
        """Sets ``remove_map_pickups`` and ``engine_timeout``."""
        if not isinstance(remove_map_pickups, bool):
            raise ValueError(
                f"remove_map_pickups must be True or False; got {remove_map_pickups!r}"
            )
        if remove_map_pickups and self.goal_spawn != "random":
            raise ValueError(
                "remove_map_pickups=True removes the map's pickups in favour of a summoned "
                f"goal item: it needs goal_spawn='random'; got goal_spawn={self.goal_spawn!r}"
            )
        self.remove_map_pickups = remove_map_pickups
        if engine_timeout is not None and (
            isinstance(engine_timeout, bool)
            or not isinstance(engine_timeout, (int, float))
            or not engine_timeout > 0
        ):
            raise ValueError(
                f"engine_timeout must be a number of seconds > 0 or None; got {engine_timeout!r}"
            )
        self.engine_timeout = None if engine_timeout is None else float(engine_timeout)

    def _init_wads(self, builtin, iwad, cache_dir) -> None:
        """Sets ``iwad`` and ``wad_path`` (built, checked, and stripped of pickups if asked)."""
        vzd = self._vzd
        if iwad is None:
            iwad = os.path.join(os.path.dirname(vzd.__file__), "freedoom2.wad")
        iwad_info = read_wad(iwad, role="iwad")
        if iwad_info.kind != "IWAD":
            raise ValueError(
                f"{iwad_info.path}: iwad must be an IWAD (a game's main WAD, e.g. freedoom2.wad); "
                f"this file is a PWAD: pass it as scenario instead"
            )
        self.iwad = iwad_info.path
        if builtin:
            self.wad_path = str(builtin.wad(self.layout, self.map_name, cache_dir))
        else:
            self.wad_path = str(Path(self.scenario).resolve())
        info = read_wad(self.wad_path)
        info.require_map(self.map_name)
        self._check_goal(info, vzd)
        if self.remove_map_pickups and pickup_types(info, self.map_name, self._pk3(vzd)):
            cache = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
            self.wad_path = str(strip_pickups(info, self.map_name, self._pk3(vzd), cache))

    def _start_game(self, doom_skill, objects_info, cache_dir):
        """The configured, initialised ``DoomGame`` (under its :class:`EngineLeash`)."""
        vzd = self._vzd
        game = vzd.DoomGame()
        game.set_doom_game_path(self.iwad)
        game.set_doom_scenario_path(self.wad_path)
        game.set_doom_map(self.map_name)
        game.set_doom_skill(doom_skill)
        game.set_screen_resolution(getattr(vzd.ScreenResolution, self._resolution_name))
        game.set_screen_format(vzd.ScreenFormat.RGB24)
        game.set_window_visible(False)
        game.set_sound_enabled(False)
        for setter in _RENDERING_OFF:
            getattr(game, setter)(False)
        B = vzd.Button
        # The last button only turns the player to a random angle at reset.
        game.set_available_buttons(
            [B.MOVE_FORWARD, B.TURN_LEFT, B.TURN_RIGHT, B.USE, B.TURN_LEFT_RIGHT_DELTA]
        )
        V = vzd.GameVariable
        variables = [V.POSITION_X, V.POSITION_Y, V.ANGLE]
        if self._goal_var is not None:
            variables.append(getattr(V, self._goal_var))
        self._variables = variables
        game.set_available_game_variables(variables)
        game.set_objects_info_enabled(bool(objects_info))
        # Rewards are computed here; the WAD's own (ACS) rewards are ignored.
        game.set_living_reward(0.0)
        game.set_death_penalty(0.0)
        game.set_map_exit_reward(0.0)
        game.set_episode_timeout(0)
        # ViZDoom ignores input during the first ~7 tics of an episode.
        game.set_episode_start_time(10)
        game.set_mode(vzd.Mode.PLAYER)
        leash = EngineLeash(root=None if cache_dir is None else Path(cache_dir) / "run")
        self._leash = leash
        game.set_vizdoom_path(leash.launcher)
        game.set_doom_config_path(leash.config_path)
        try:
            self._timed(game, game.init, "game.init()")
        except BaseException:
            leash.close()
            raise
        return game

    def _init_episode_state(self) -> None:
        """The action table and the per-episode state, before the first reset."""
        self._actions = [[1.0 if i == a else 0.0 for i in range(5)] for a in range(4)]
        self._noop = [0.0] * 5
        # Per-step state lives in a plain dict: EnvBase.__setattr__ is slow.
        self._ep: dict = {
            "last_frame": np.zeros((self.height, self.width, 3), dtype=np.uint8),
            "goal_start": 0.0,
            "goal_prev": 0.0,
            "over": True,  # no episode yet
        }
        self.goal_position: tuple[float, float] | None = None
        self.agent_start: tuple[float, float, float] | None = None

    # ---- argument parsing ----------------------------------------------------
    def _parse_goal(self, goal):
        if goal in ("exit", "item_count", "item"):
            goal = "item_count" if goal == "item" else goal
            return goal, ("ITEMCOUNT" if goal == "item_count" else None)
        names = sorted(n for n in dir(self._vzd.GameVariable) if n.isupper())
        if isinstance(goal, str) and goal.startswith("variable:"):
            goal = ("game_variable", goal[len("variable:") :])
        if (
            isinstance(goal, (tuple, list))
            and len(goal) == 2
            and goal[0] == "game_variable"
            and isinstance(goal[1], str)
        ):
            name = goal[1].upper()
            if name not in names:
                close = difflib.get_close_matches(name, names, n=3)
                hint = f"did you mean {', '.join(close)}?" if close else "e.g. 'AMMO2', 'HEALTH'"
                raise ValueError(
                    f"goal='variable:NAME': NAME must be a ViZDoom GameVariable ({hint}); "
                    f"got {goal[1]!r}"
                )
            return ("game_variable", name), name
        raise ValueError(f"goal must be one of {GOALS}; got {goal!r}")

    @staticmethod
    def _pk3(vzd) -> str:
        return os.path.join(os.path.dirname(vzd.__file__), "vizdoom.pk3")

    def _check_goal(self, info, vzd) -> None:
        """Raise (unknown goal item) or warn (a map nothing exits) when the goal is out of reach."""
        if self.goal_spawn == "random":
            classes = {**engine_classes(self._pk3(vzd))[0], **info.classes()}
            if self.goal_item.lower() not in classes:
                names = sorted(k for k in info.classes()) or sorted(classes)
                close = difflib.get_close_matches(self.goal_item.lower(), names, n=3)
                hint = f"did you mean {', '.join(close)}?" if close else "e.g. 'Clip', 'Medikit'"
                raise ValueError(
                    f"goal_item {self.goal_item!r} is not an actor class of the engine or of "
                    f"{info.path} ({hint}): summon would place nothing"
                )
        if self.goal == "exit" and not info.can_exit(self.map_name):
            warnings.warn(
                f"{info.path}: goal='exit' but nothing in {self.map_name} exits the map (no exit "
                f"line special, no Exit_Normal in its ACS or DECORATE): the goal may never pay; "
                f"use goal='item' or 'variable:NAME'",
                UserWarning,
                stacklevel=3,
            )

    def _timed(self, game, fn, what: str):
        """``fn()``, or EnvHangError (the engine killed) after ``engine_timeout`` seconds."""
        if self.engine_timeout is None:
            return fn()
        result: dict = {}

        def run():
            try:
                result["value"] = fn()
            except BaseException as err:  # re-raised in the caller's thread
                result["error"] = err

        thread = threading.Thread(target=run, name="doom-engine-call", daemon=True)
        thread.start()
        thread.join(self.engine_timeout)
        if thread.is_alive():
            _ABANDONED.append(game)  # never closed: its destructor would wait on the engine
            self.game = None
            if self._leash is not None:  # stopped, and killed when this process ends
                self._leash.abandon()
                self._leash = None
            raise EnvHangError(
                f"{self.wad_path} (map {self.map_name}): {what} took more than "
                f"engine_timeout={self.engine_timeout} s; the engine was stopped"
            )
        if "error" in result:
            raise result["error"]
        return result.get("value")

    def _parse_resolution(self, res):
        if isinstance(res, str):
            m = _RESOLUTION_RE.match(res.upper())
            w, h = (int(m.group(1)), int(m.group(2))) if m else (None, None)
        elif isinstance(res, (tuple, list)) and len(res) == 2:
            w, h = res
        else:
            w = h = None
        name = f"RES_{w}X{h}"
        if not hasattr(self._vzd.ScreenResolution, name):
            allowed = sorted(
                (n for n in dir(self._vzd.ScreenResolution) if n.startswith("RES_")),
                key=lambda n: tuple(int(v) for v in n[4:].split("X")),
            )
            raise ValueError(
                f"screen_resolution must be one of {', '.join(allowed)} "
                f"(or (width, height)); got {res!r}"
            )
        return name, int(w), int(h)

    # ---- specs ---------------------------------------------------------------
    def _make_specs(self) -> None:
        obs = {
            "pixels": Bounded(
                low=0,
                high=255,
                shape=(self.height, self.width, 3),
                dtype=torch.uint8,
                device=self.device,
            )
        }
        if self.return_position:
            obs["position"] = Unbounded(shape=(3,), dtype=torch.float32, device=self.device)
        self.observation_spec = Composite(obs, shape=())
        if self.categorical_action_encoding:
            self.action_spec = Categorical(len(ACTIONS), shape=(), device=self.device)
        else:
            self.action_spec = OneHot(len(ACTIONS), device=self.device)
        self.reward_spec = Unbounded(shape=(1,), dtype=torch.float32, device=self.device)
        self.done_spec = Composite(
            done=Categorical(2, shape=(1,), dtype=torch.bool, device=self.device),
            terminated=Categorical(2, shape=(1,), dtype=torch.bool, device=self.device),
            truncated=Categorical(2, shape=(1,), dtype=torch.bool, device=self.device),
            shape=(),
        )

    # ---- seeding ---------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)

    # ---- spawning ----------------------------------------------------------------
    def _sample_point(self) -> tuple[float, float]:
        region = self.spawn_regions[int(self._rng.integers(len(self.spawn_regions)))]
        x = float(self._rng.uniform(region.x0, region.x1))
        y = float(self._rng.uniform(region.y0, region.y1))
        return x, y

    def goal_distance(self, a: tuple[float, float], b: tuple[float, float]) -> float:
        """The distance the goal's spawn limits measure (``goal_distance_metric``).

        Examples:
            >>> env = DoomEnv(seed=0, goal_distance_metric="path")
            >>> env.goal_distance((428, 100), (628, 100)) > 200  # around the wall
            True
            >>> env.close()
        """
        if self.goal_distance_metric == "path":
            return self.layout.path_distance(a, b)
        return math.dist(a, b)

    def _draw_spawns(self):
        """Agent ``(x, y, angle)`` and goal ``(x, y)`` of the next episode (or ``None``)."""
        agent = goal = None
        if self.agent_spawn == "random":
            x, y = self._sample_point()
            agent = (x, y, float(self._rng.uniform(0.0, 360.0)))
        if self.goal_spawn == "random":
            far = self.max_goal_distance
            for _ in range(1000 if far is None else 100_000):
                goal = self._sample_point()
                if agent is None:
                    break
                d = self.goal_distance(goal, agent[:2])
                if d >= self.min_goal_distance and (far is None or d <= far):
                    break
            else:
                raise RuntimeError(
                    "could not place the goal between min_goal_distance and max_goal_distance "
                    "of the agent; lower min_goal_distance, raise max_goal_distance or "
                    "enlarge spawn_regions"
                )
        return agent, goal

    def _angle(self) -> float:
        return self.game.get_game_variable(self._vzd.GameVariable.ANGLE)

    @staticmethod
    def _delta(current: float, target: float) -> float:
        """TURN_LEFT_RIGHT_DELTA value (for one tic) that turns ``current`` to ``target``."""
        # A positive delta turns right (clockwise), i.e. decreases the angle.
        return -(((target - current + 180.0) % 360.0) - 180.0)

    def _spawn(self, agent, goal, anchor=None) -> None:
        """Summon the goal at ``goal = (x, y)`` and/or warp the agent to ``(x, y, angle)``.

        ``summon`` puts the item ``offset`` units in front of the player, so the
        player first turns to face the goal from ``anchor`` (a point on the free
        side of the goal: its region's centre) and is warped ``offset`` short of it.
        All console commands run in one tic; the closing turn too (a turn is applied
        after the tic's commands). Takes 1 tic, plus 1 when a goal is placed.
        """
        game = self.game
        commands = []
        action = list(self._noop)
        if goal is not None:
            if agent is None:  # come back where we were
                agent = (
                    game.get_game_variable(self._vzd.GameVariable.POSITION_X),
                    game.get_game_variable(self._vzd.GameVariable.POSITION_Y),
                    self._angle(),
                )
            ax, ay = anchor if anchor is not None else agent[:2]
            dx, dy = goal[0] - ax, goal[1] - ay
            heading = math.degrees(math.atan2(dy, dx)) if (dx, dy) != (0.0, 0.0) else 0.0
            action[4] = self._delta(self._angle(), heading)
            game.make_action(action, 1)
            yaw = math.radians(self._angle())
            offset = 2.0 * self.goal_item_radius + SUMMON_PLAYER_RADIUS
            wx, wy = goal[0] - offset * math.cos(yaw), goal[1] - offset * math.sin(yaw)
            commands += [f"warp {wx:.3f} {wy:.3f}", f"summon {self.goal_item}"]
        if agent is not None:
            commands.append(f"warp {agent[0]:.3f} {agent[1]:.3f}")
            action[4] = self._delta(self._angle(), agent[2])
        if commands:
            game.send_game_command("; ".join(commands))
            game.make_action(action, 1)

    def place_agent(self, x: float, y: float, angle: float | None = None) -> None:
        """Warp the agent to ``(x, y)`` (and turn it to ``angle`` degrees, 0 = east).

        Advances the game by one tic; the next step's observation shows the result.
        Meant for tests, scripted evaluations and pictures. ``warp`` does not check
        the spot: keep it in the open, at least 16 units (the player's radius) from
        any wall, or the player gets stuck.
        """
        self._check_running()
        angle = self._angle() if angle is None else float(angle)
        self._spawn((float(x), float(y), angle), None)

    def place_goal(self, x: float, y: float) -> None:
        """Summon another ``goal_item`` at ``(x, y)``; the agent stays where it is.

        Advances the game by two tics. The item is placed from the agent's side, so
        ``(x, y)`` should be in the open, within the agent's room.
        """
        self._check_running()
        self._spawn(None, (float(x), float(y)))
        self.goal_position = (float(x), float(y))

    def _check_running(self) -> None:
        if self.game is None:
            raise RuntimeError("the environment is closed")
        if self._ep["over"] or self.game.is_episode_finished():
            raise RuntimeError("the episode is over: call reset() first")

    # ---- reset / step ----------------------------------------------------------
    def _read(self):
        """(pixels, variables) of the current state; last frame if the episode ended."""
        state = self.game.get_state()
        if state is None:
            variables = np.array(
                [self.game.get_game_variable(v) for v in self._variables], dtype=np.float64
            )
            return self._ep["last_frame"], variables
        frame = state.screen_buffer
        self._ep["last_frame"] = frame
        return frame, state.game_variables

    def _observation(self, frame, variables) -> dict:
        obs = {"pixels": torch.from_numpy(frame)}
        if self.return_position:
            obs["position"] = torch.from_numpy(np.asarray(variables[:3], dtype=np.float32))
        if self.device.type != "cpu":
            obs = {k: v.to(self.device, non_blocking=True) for k, v in obs.items()}
        return obs

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        frame, variables = self.start_episode()
        out = self._observation(frame, variables)
        false = torch.zeros(1, dtype=torch.bool, device=self.device)
        out.update(done=false, terminated=false.clone(), truncated=false.clone())
        return _make_td(out, self.device)

    def start_episode(self) -> tuple[np.ndarray, np.ndarray]:
        """Starts an episode with fresh spawns: ``(frame, variables)`` of its first state.

        The game's own reset, without TorchRL: ``frame`` is the screen ``uint8 (H, W, 3)``
        (ViZDoom's buffer), ``variables`` the game variables (map ``x``, ``y``, the angle,
        then the goal's variable if any). :meth:`reset` is this plus the TensorDict;
        :class:`~torchrl_sosf.envs.doom.DoomBatchEnv` calls it per game.

        Examples:
            >>> env = DoomEnv(seed=0)
            >>> frame, variables = env.start_episode()
            >>> frame.shape, env.layout.room_of(*variables[:2]) is not None
            ((120, 160, 3), True)
            >>> env.close()
        """
        game = self.game
        game.set_seed(int(self._rng.integers(2**31 - 1)))
        agent, goal = self._draw_spawns()
        self._timed(game, game.new_episode, "new_episode()")
        self._ep["over"] = False
        anchor = None
        if goal is not None:
            region = next((r for r in self.spawn_regions if r.contains(*goal)), None)
            anchor = region.center if region is not None else None
        self._spawn(agent, goal, anchor)
        self.goal_position = goal
        frame, variables = self._read()
        self.agent_start = (float(variables[0]), float(variables[1]), float(variables[2]))
        if self._goal_var is not None:
            self._ep["goal_start"] = self._ep["goal_prev"] = float(variables[3])
        return frame, variables

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        frame, variables, reward, terminated = self._advance(tensordict)
        out = self._observation(frame, variables)
        # torch.from_numpy is ~3x cheaper than torch.tensor for these tiny entries.
        reward = torch.from_numpy(np.array([reward], dtype=np.float32))
        done = torch.from_numpy(np.array([terminated], dtype=np.bool_))
        if self.device.type != "cpu":
            reward, done = reward.to(self.device), done.to(self.device)
        out["reward"] = reward
        out["done"] = done
        out["terminated"] = done.clone()
        out["truncated"] = torch.zeros(1, dtype=torch.bool, device=self.device)
        return _make_td(out, self.device)

    def _advance(self, tensordict: TensorDictBase):
        """Plays ``tensordict["action"]``: ``(frame, variables, reward, terminated)``."""
        action = tensordict.get("action")
        if self.categorical_action_encoding:
            index = int(action)
        else:
            try:
                index = action.tolist().index(1)  # bool, int or float one-hot
            except ValueError:
                index = int(action.float().argmax())
        return self.play(index)

    def play(self, index: int) -> tuple[np.ndarray, np.ndarray, float, bool]:
        """Plays action number ``index`` (of :data:`ACTIONS`) for ``frame_skip`` tics:
        ``(frame, variables, reward, terminated)``.

        The game's own step, without TorchRL: the screen and game variables after it (as
        :meth:`start_episode`), the step's reward and whether it reached the goal (or the
        episode ended otherwise). :meth:`step` is this plus the TensorDict;
        :class:`~torchrl_sosf.envs.doom.DoomBatchEnv` calls it per game. Raises
        ``RuntimeError`` once the episode is over.

        Examples:
            >>> env = DoomEnv(seed=0)
            >>> _ = env.start_episode()
            >>> frame, variables, reward, terminated = env.play(ACTIONS.index("turn_left"))
            >>> frame.shape, reward, terminated
            ((120, 160, 3), -0.01, False)
            >>> env.close()
        """
        game = self.game
        if self._ep["over"]:
            raise RuntimeError("step() after the episode ended: call reset() first")
        game.make_action(self._actions[index], self.frame_skip)
        finished = game.is_episode_finished()
        frame, variables = self._read()
        if self.goal == "exit":
            reached = finished and not game.is_player_dead()
            bonus = self.goal_reward
        else:
            value = float(variables[3])
            reached = value > self._ep["goal_start"]
            # "delta": the variable's change on this step (e.g. the ammo picked up)
            bonus = (
                value - self._ep["goal_prev"] if self.goal_reward == "delta" else self.goal_reward
            )
            self._ep["goal_prev"] = value
        terminated = bool(finished or reached)
        self._ep["over"] = terminated
        if terminated and self.terminal_frame == "black":
            frame = np.zeros_like(frame)
        reward = self.step_reward + (bonus if reached else 0.0)
        return frame, variables, reward, terminated

    # ---- misc ---------------------------------------------------------------------
    def close(self, *, raise_if_closed: bool = True) -> None:
        game = self.__dict__.get("game")
        if game is not None:
            try:
                game.close()
            finally:
                self.game = None
        leash = self.__dict__.get("_leash")
        if leash is not None:  # kills what game.close() left running, removes the scratch dir
            leash.close()
        super().close(raise_if_closed=raise_if_closed)

    def __repr__(self) -> str:
        return (
            f"{self.__class__.__name__}(scenario={self.scenario!r}, map_name={self.map_name!r}, "
            f"goal={self.goal!r}, frame_skip={self.frame_skip}, "
            f"resolution={self.width}x{self.height})"
        )
