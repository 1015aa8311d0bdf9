"""Reacher: the Sawyer arm of Metaworld moves its end-effector to one of eight 3-D goals.

This is the *Reacher* environment of "Second-Order Rewards for Successor Features"
(Section 4.1, Appendix C.2), written as a batched, stateful TorchRL :class:`EnvBase`
over Metaworld's ``SawyerReachEnvV3`` MuJoCo model.

* Eight fixed goals, four for training and four for testing (:attr:`ReacherEnv.goal_positions`,
  :attr:`ReacherEnv.train_goal_ids`, :attr:`ReacherEnv.test_goal_ids`); every episode draws its
  goal uniformly from the chosen set.
* Reward: ``-||ee - goal||`` in metres after the step. Episodes terminate once the end-effector is
  within ``goal_tolerance`` (7 cm) of the goal and are truncated after ``max_steps`` (150) steps.
* Nine discrete actions (:attr:`ReacherEnv.ACTIONS`): ``+1`` / ``-1`` on each of the four
  dimensions of Metaworld's action plus the all-zero action. Metaworld's 4-D action is **not** a
  set of joint torques (the paper says "torque"): its first three entries move the mocap target
  welded to the hand by 1 cm per unit per step, the fourth is the gripper command. The two
  gripper actions therefore leave the hand (nearly) where it is.
* ``variant="easy"``: ``observation`` = distances from the end-effector to all eight goals
  (goal-table order), the distance to the active goal, and a one-hot of the active goal's slot
  in its set (``goal_id % 4``): R^13, as in :class:`~torchrl_sosf.envs.AxesEnv`. The paper's
  R^8 does not say which goal is active, so no single policy could serve several goals from it.
  ``variant="hard"``: ``observation`` = end-effector xyz and goal xyz (R^6).
  Both variants also expose ``position`` (end-effector xyz), ``goal_id`` and ``task_id`` (the
  same values: the task index that multi-task SFs, ``model.num_policies``, read).

The "end-effector" is Metaworld's hand body (``SawyerXYZEnv.get_endeff_pos()``, the first three
entries of Metaworld's observation), not the finger midpoint ``tcp_center`` (about 4.5 cm lower).

By default (``lean_step=True``) a step only does what moves the arm: set the mocap position and
the gripper control, call ``mujoco.mj_step`` ``frame_skip`` times and read the hand position.
This reproduces Metaworld's ``step()`` trajectory to floating-point precision (see the tests)
while skipping its observation/reward bookkeeping. Resets restore a saved post-settling
simulator state instead of re-running Metaworld's 50 settling steps (identical result).
"""

from __future__ import annotations

import atexit
import math
import weakref
from collections.abc import Sequence

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Categorical, Composite, OneHot, Unbounded
from torchrl.envs import EnvBase

from torchrl_sosf._compat import metaworld_fix_task, metaworld_set_goal, new_tensordict
from torchrl_sosf._validation import check_batch_size, check_choice, is_number
from torchrl_sosf.envs.axes import GOAL_SETS, VARIANTS
from torchrl_sosf.envs.complete_output import CompleteOutputMixin
from torchrl_sosf.envs.options import OBSERVATION_NORMS

_EXTRA_MSG = "ReacherEnv needs the `reacher` extra: pip install 'torchrl-sosf[reacher]'"

try:
    import mujoco
    from metaworld.envs.sawyer_reach_v3 import SawyerReachEnvV3
except ImportError as err:  # pragma: no cover - exercised only without the extra
    raise ImportError(f"{_EXTRA_MSG} (import failed: {err})") from err

__all__ = [
    "ReacherEnv",
    "OBSERVATION_NORMS",
    "GOAL_POSITIONS",
    "TRAIN_GOAL_IDS",
    "TEST_GOAL_IDS",
    "ACTIONS",
    "make_metaworld_reach_env",
]

# --------------------------------------------------------------------------------------------
# Task definition
# --------------------------------------------------------------------------------------------

#: The eight goals (metres, Metaworld world frame): the corners of the box
#: x in {-0.2, +0.2}, y in {0.45, 0.75}, z in {0.10, 0.30}, around the hand's start
#: (about (0, 0.6, 0.2)). Train and test goals are the two interleaved tetrahedra of the box
#: (corners with an even / odd number of "high" coordinates), so that every train goal's
#: nearest neighbours are test goals and vice versa. Ids 0-3 are train, 4-7 test.
GOAL_POSITIONS = np.array(
    [
        # train (even parity)
        [-0.2, 0.45, 0.10],
        [+0.2, 0.75, 0.10],
        [+0.2, 0.45, 0.30],
        [-0.2, 0.75, 0.30],
        # test (odd parity)
        [+0.2, 0.45, 0.10],
        [-0.2, 0.75, 0.10],
        [-0.2, 0.45, 0.30],
        [+0.2, 0.75, 0.30],
    ],
    dtype=np.float64,
)
TRAIN_GOAL_IDS = (0, 1, 2, 3)
TEST_GOAL_IDS = (4, 5, 6, 7)

#: The nine discrete actions: (name, Metaworld 4-D action). Dims 0-2 move the hand's mocap
#: target by +-1 cm along x/y/z per step, dim 3 is the gripper (+1 closes, -1 opens).
ACTIONS: tuple[tuple[str, tuple[float, float, float, float]], ...] = (
    ("+x", (1.0, 0.0, 0.0, 0.0)),
    ("-x", (-1.0, 0.0, 0.0, 0.0)),
    ("+y", (0.0, 1.0, 0.0, 0.0)),
    ("-y", (0.0, -1.0, 0.0, 0.0)),
    ("+z", (0.0, 0.0, 1.0, 0.0)),
    ("-z", (0.0, 0.0, -1.0, 0.0)),
    ("close_gripper", (0.0, 0.0, 0.0, 1.0)),
    ("open_gripper", (0.0, 0.0, 0.0, -1.0)),
    ("noop", (0.0, 0.0, 0.0, 0.0)),
)
_ACTION_ARRAY = np.array([a for _, a in ACTIONS], dtype=np.float64)  # [9, 4]

# Metaworld's reach env keeps a puck on the table. ``SawyerReachEnvV3.reset_model`` loops
# forever if the puck lies within 0.15 m (xy) of the goal, so the puck is parked here, far from
# every goal (checked below, at import), and made inert: no contacts, held in place against
# gravity (an applied force), invisible. It plays no part in the task.
_PUCK_PARK = np.array([0.0, 0.95, 0.02])
_PUCK_GOAL_MIN_XY = 0.15  # Metaworld's own threshold


def _check_puck_clear(goals: np.ndarray, puck: np.ndarray = _PUCK_PARK) -> None:
    d = np.linalg.norm(goals[:, :2] - puck[None, :2], axis=-1)
    if (d < _PUCK_GOAL_MIN_XY + 0.05).any():
        raise ValueError(
            f"goal(s) {np.flatnonzero(d < _PUCK_GOAL_MIN_XY + 0.05).tolist()} lie within "
            f"{_PUCK_GOAL_MIN_XY + 0.05} m (xy) of the parked puck {puck.tolist()}: Metaworld's "
            "reset would loop forever"
        )


_check_puck_clear(GOAL_POSITIONS)


def make_metaworld_reach_env(goal: np.ndarray | None = None, inert_puck: bool = True, **kwargs):
    """Builds a ``SawyerReachEnvV3`` with a fixed goal, reset once, ready to ``step()``.

    The goal is fixed through Metaworld's task vector (``_last_rand_vec = [puck_xyz, goal_xyz]``
    with ``_freeze_rand_vec``), so ``reset()`` keeps it. The puck is parked at a position
    checked to be far from the goal (which rules out ``reset_model``'s endless loop) and, if
    ``inert_puck``, made inert (no contacts, invisible, held in place by an applied force equal
    to its weight: ``body_gravcomp`` would do nothing on a compiled model without gravity
    compensation, ``model.ngravcomp == 0``). The site Metaworld
    uses to show its goal is hidden. ``max_path_length`` is lifted so ``step()`` never raises.

    Examples:
        >>> env = make_metaworld_reach_env(GOAL_POSITIONS[3])
        >>> bool(np.allclose(env._target_pos, GOAL_POSITIONS[3]))
        True
        >>> obs, reward, *_ = env.step(np.zeros(4, dtype=np.float32))
        >>> obs.shape
        (39,)
        >>> env.close()
    """
    goal = GOAL_POSITIONS[0] if goal is None else np.asarray(goal, dtype=np.float64)
    _check_puck_clear(goal[None])
    env = SawyerReachEnvV3(**kwargs)
    model = env.model
    if inert_puck:
        gid = model.geom("objGeom").id
        model.geom_contype[gid] = 0
        model.geom_conaffinity[gid] = 0
        model.geom_rgba[gid, 3] = 0.0
    model.site_rgba[model.site("goal").id, 3] = 0.0
    metaworld_fix_task(env, np.concatenate([_PUCK_PARK, goal]))
    env.max_path_length = 2**62
    env.reset()
    if inert_puck:
        _hold_puck(env.model, env.data)
    return env


def _hold_puck(model, data) -> None:
    """Cancels gravity on the (contact-free) puck with ``xfrc_applied``, so it stays where it is.

    ``xfrc_applied`` is part of ``mjSTATE_INTEGRATION``, so the saved start state keeps it.
    """
    obj = model.body("obj").id
    dof = model.jnt_dofadr[model.body_jntadr[obj]]  # its free joint: 6 dofs
    data.qvel[dof : dof + 6] = 0.0
    data.xfrc_applied[obj, :3] = -model.opt.gravity * model.body_subtreemass[obj]
    mujoco.mj_forward(model, data)


# --------------------------------------------------------------------------------------------
# Environment
# --------------------------------------------------------------------------------------------

_STATE_SIG = mujoco.mjtState.mjSTATE_INTEGRATION

# MuJoCo's EGL backend terminates its display at exit (an atexit hook registered when the first
# context is made); renderers garbage-collected after that print EGLError tracebacks. Close the
# live ones first: our hook is registered after the first renderer exists, so it runs earlier.
_LIVE_RENDERERS: weakref.WeakSet = weakref.WeakSet()
_ATEXIT_REGISTERED = False


def _close_live_renderers() -> None:
    for r in list(_LIVE_RENDERERS):
        try:
            r.close()
        except Exception:  # pragma: no cover
            pass


def _track_renderer(renderer) -> None:
    global _ATEXIT_REGISTERED
    _LIVE_RENDERERS.add(renderer)
    if not _ATEXIT_REGISTERED:
        atexit.register(_close_live_renderers)
        _ATEXIT_REGISTERED = True


#: ``observation_norm="centred"``: positions become ``(p - _OBS_CENTRE) / _OBS_SCALE``,
#: distances ``d / _OBS_SCALE`` and the mocap offset ``offset / _MOCAP_OFFSET_SCALE``
_OBS_CENTRE = np.array([0.0, 0.6, 0.2])
_OBS_SCALE = 0.2
_MOCAP_OFFSET_SCALE = 0.05


def _check_arguments(
    variant: str,
    goals: str,
    *,
    max_steps,
    goal_tolerance,
    lean_step,
    action_repeat,
    action_scale,
    observation_norm: str,
    observe_mocap,
    seed,
) -> None:
    """Refuses a bad :class:`ReacherEnv` argument by name, with the values it allows."""
    check_choice("variant", variant, VARIANTS)
    check_choice("goals", goals, GOAL_SETS)
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
        raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
    if (
        isinstance(goal_tolerance, bool)
        or not isinstance(goal_tolerance, (int, float, np.floating))
        or not math.isfinite(goal_tolerance)
        or goal_tolerance <= 0
    ):
        raise ValueError(
            f"goal_tolerance must be a positive number of metres, got {goal_tolerance!r}"
        )
    if not isinstance(lean_step, (bool, np.bool_)):
        raise ValueError(f"lean_step must be one of (True, False), got {lean_step!r}")
    if (
        isinstance(action_repeat, bool)
        or not isinstance(action_repeat, (int, np.integer))
        or action_repeat < 1
    ):
        raise ValueError(
            f"action_repeat must be a positive integer (1: the paper's setting, 3: the "
            f"learnable preset), got {action_repeat!r}"
        )
    if not is_number(action_scale) or action_scale <= 0:
        raise ValueError(
            "action_scale must be a positive number of metres per step (0.01: Metaworld's "
            f"1 cm), got {action_scale!r}"
        )
    check_choice("observation_norm", observation_norm, OBSERVATION_NORMS)
    if not isinstance(observe_mocap, (bool, np.bool_)):
        raise ValueError(f"observe_mocap must be one of (True, False), got {observe_mocap!r}")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))):
        raise ValueError(f"seed must be an integer or None, got {seed!r}")


class ReacherEnv(CompleteOutputMixin, EnvBase):
    """Batched Sawyer Reacher of the paper, as a stateful TorchRL environment.

    Args:
        batch_size: batch shape; one MuJoCo ``MjData`` per element (``()`` is a single env).
        variant: ``"easy"`` (observation = distances to the 8 goals, the active goal's distance
            and a one-hot of its slot ``goal_id % 4``, R^13) or ``"hard"``
            (observation = end-effector xyz + goal xyz, R^6).
        goals: ``"train"`` or ``"test"``: the set each episode's goal is drawn from
            (uniformly).

    Keyword Args:
        max_steps: truncation horizon (paper: 150).
        goal_tolerance: termination distance in metres (paper: 0.07).
        lean_step: ``True`` steps MuJoCo directly (same trajectory, ~3.5x faster);
            ``False`` calls Metaworld's full ``step()`` on one ``SawyerReachEnvV3`` per element.
        action_repeat: Metaworld steps per env step (default 1, the paper's setting): the chosen
            action is applied this many times (each moves the mocap target ``action_scale``),
            then the state is observed and rewarded once. ``max_steps`` counts env steps.
        action_scale: mocap displacement per step and unit of action, in metres (default 0.01,
            Metaworld's ``action_scale``).
        observation_norm: ``"none"`` (default: metres) or ``"centred"``: positions become
            ``(p - (0, 0.6, 0.2)) / 0.2``, distances ``d / 0.2`` and the mocap offset
            ``offset / 0.05``, so every input is of order 1. ``position`` stays in metres.
        observe_mocap: append the offset of the hidden mocap target from the hand
            (``mocap - hand``, 3 values) to ``observation`` (default ``False``). The hand
            trails the target by up to ~3.4 cm and keeps moving after the agent stops, so
            without it the observation is not Markov.
        device: device of the returned tensors (the simulation runs on the CPU).
        seed: seed of the per-element goal samplers; ``None`` draws one from torch's RNG.

    The defaults are the paper-literal environment; ``examples/configs/env/reacher.yaml`` uses
    ``action_repeat=3, observation_norm="centred", observe_mocap=True``, with which stock DQN
    learns (see docs/envs/reacher.md).

    Keys: ``action`` (``OneHot(9)``, see :attr:`ACTIONS`), ``observation`` (float32),
    ``position`` (end-effector xyz in metres, float32 [3]), ``goal_id`` and ``task_id`` (the same
    int64 in 0..7; ``task_id`` is what multi-task SFs read, as on AxesEnv), ``reward``
    (``-distance`` in metres after the step, [1]), ``done`` / ``terminated`` / ``truncated``.
    ``terminated`` and ``truncated`` are never both true: reaching the goal on the last step is
    a termination.

    An action row must hold only zeros and ones, at least one one; a row with several ones
    (an exact tie in a greedy ``QValueActor``, whose one-hot is ``q == q.max()``) takes the
    first one, as ``argmax`` does.

    ``reset`` honours the ``"_reset"`` mask (only the masked elements are reset) and accepts a
    ``goal_id=`` keyword (int or tensor broadcastable to ``batch_size``, any of the 8 ids) to
    choose the goals of the elements being reset instead of sampling them, e.g. to evaluate
    every goal: ``env.reset(goal_id=torch.arange(8))`` on a batch of 8.

    The start state is deterministic (Metaworld's settled start, hand near (0, 0.6, 0.2));
    only the goal is random. ``goal_positions`` is a class-level tensor for reading: the env
    works on its own copy.

    Examples:
        >>> env = ReacherEnv(batch_size=(4,), variant="hard", goals="train", seed=0)
        >>> td = env.rollout(200, break_when_any_done=False)
        >>> td["next", "reward"].shape  # batch dims first, then time
        torch.Size([4, 200, 1])
        >>> env = ReacherEnv(4, "hard", action_repeat=3, observation_norm="centred",
        ...                  observe_mocap=True, seed=0)
        >>> env.reset()["observation"].shape  # hand, goal, mocap offset
        torch.Size([4, 9])
    """

    ACTIONS = ACTIONS
    NUM_ACTIONS = len(ACTIONS)
    goal_positions = torch.as_tensor(GOAL_POSITIONS, dtype=torch.float32)
    train_goal_ids = TRAIN_GOAL_IDS
    test_goal_ids = TEST_GOAL_IDS

    batch_locked = True

    def __init__(
        self,
        batch_size: Sequence[int] | torch.Size | int = (),
        variant: str = "easy",
        goals: str = "train",
        *,
        max_steps: int = 150,
        goal_tolerance: float = 0.07,
        lean_step: bool = True,
        action_repeat: int = 1,
        action_scale: float = 0.01,
        observation_norm: str = "none",
        observe_mocap: bool = False,
        device=None,
        seed: int | None = None,
    ):
        batch_size = check_batch_size(batch_size)
        _check_arguments(
            variant,
            goals,
            max_steps=max_steps,
            goal_tolerance=goal_tolerance,
            lean_step=lean_step,
            action_repeat=action_repeat,
            action_scale=action_scale,
            observation_norm=observation_norm,
            observe_mocap=observe_mocap,
            seed=seed,
        )

        super().__init__(device=device, batch_size=batch_size)
        self.variant = variant
        self._easy = variant == "easy"
        self.goals = goals
        self.max_steps = int(max_steps)
        self.goal_tolerance = float(goal_tolerance)
        self.lean_step = bool(lean_step)
        self.action_repeat = int(action_repeat)
        self.action_scale = float(action_scale)
        self.observation_norm = observation_norm
        self._centred = observation_norm == "centred"
        self.observe_mocap = bool(observe_mocap)
        self._goal_set = np.array(TRAIN_GOAL_IDS if goals == "train" else TEST_GOAL_IDS)
        self._n = n = int(np.prod(batch_size)) if len(batch_size) else 1
        self._out_cpu = self.device is None or torch.device(self.device).type == "cpu"

        self._bs = tuple(batch_size)
        self._renderers: dict = {}
        self._build_simulation(n)
        self._init_episode_state(n)
        self._make_specs()
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self.set_seed(int(seed))

    # ---------------------------------------------------------------- construction helpers
    def _build_simulation(self, n: int) -> None:
        """One Metaworld env for the model and the settled start state; one ``MjData`` per
        batch element (lean) or one Metaworld env per element (full step)."""
        self._mw = make_metaworld_reach_env()
        self._model = self._mw.model
        self._frame_skip = int(self._mw.frame_skip)
        self._mocap_low = np.asarray(self._mw.mocap_low, dtype=np.float64).copy()
        self._mocap_high = np.asarray(self._mw.mocap_high, dtype=np.float64).copy()
        self._action_scale = self.action_scale
        self._hand_id = self._model.body("hand").id
        self._mocap_id = int(self._model.body_mocapid[self._model.body("mocap").id])
        self._init_state = np.empty(mujoco.mj_stateSize(self._model, _STATE_SIG))
        mujoco.mj_getState(self._model, self._mw.data, self._init_state, _STATE_SIG)
        self._init_pos = self._mw.data.xpos[self._hand_id].copy()
        if self.lean_step:
            self._envs = None
            self._datas = [mujoco.MjData(self._model) for _ in range(n)]
        else:
            self._envs = [self._mw] + [make_metaworld_reach_env() for _ in range(n - 1)]
            self._datas = [e.data for e in self._envs]
            for e in self._envs:
                e.action_scale = self.action_scale
        for d in self._datas:
            mujoco.mj_setState(self._model, d, self._init_state, _STATE_SIG)
            mujoco.mj_forward(self._model, d)

    def _init_episode_state(self, n: int) -> None:
        """The episode state: numpy, one row per batch element."""
        self._pos = np.repeat(self._init_pos[None], n, 0)
        self._goal_ids = np.zeros(n, dtype=np.int64)
        self._steps = np.zeros(n, dtype=np.int64)
        self._goals_np = GOAL_POSITIONS.copy()
        self._arange = np.arange(n)

    def _make_specs(self):
        bs = self.batch_size
        obs_dim = (13 if self.variant == "easy" else 6) + 3 * self.observe_mocap
        self.observation_spec = Composite(
            observation=Unbounded(shape=(*bs, obs_dim), dtype=torch.float32, device=self.device),
            position=Unbounded(shape=(*bs, 3), dtype=torch.float32, device=self.device),
            goal_id=Categorical(
                n=len(GOAL_POSITIONS), shape=bs, dtype=torch.int64, device=self.device
            ),
            # the task index of multi-task SFs (model.num_policies), as on AxesEnv
            task_id=Categorical(
                n=len(GOAL_POSITIONS), shape=bs, dtype=torch.int64, device=self.device
            ),
            shape=bs,
            device=self.device,
        )
        self.action_spec = OneHot(
            n=self.NUM_ACTIONS, shape=(*bs, self.NUM_ACTIONS), dtype=torch.int64, device=self.device
        )
        self.reward_spec = Unbounded(shape=(*bs, 1), dtype=torch.float32, device=self.device)
        self.done_spec = Composite(
            done=Categorical(n=2, shape=(*bs, 1), dtype=torch.bool, device=self.device),
            terminated=Categorical(n=2, shape=(*bs, 1), dtype=torch.bool, device=self.device),
            truncated=Categorical(n=2, shape=(*bs, 1), dtype=torch.bool, device=self.device),
            shape=bs,
            device=self.device,
        )

    # ---------------------------------------------------------------- seeding
    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self._seed = int(seed)
        # One independent generator per batch element: element i's goals depend only on
        # (seed, i) and on how often element i was reset.
        ss = np.random.SeedSequence(int(seed) % 2**64)
        self._rngs = [np.random.default_rng(s) for s in ss.spawn(self._n)]

    # ---------------------------------------------------------------- reset / step
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        goal_id = kwargs.pop("goal_id", None)
        kwargs.pop("set_state", None)
        if kwargs:
            raise TypeError(f"ReacherEnv.reset got unexpected keyword(s) {sorted(kwargs)}")
        n = self._n
        mask = None
        if tensordict is not None:
            r = tensordict.get("_reset", None)
            if r is not None:
                mask = r.reshape(n).cpu().numpy()
        idx = range(n) if mask is None else np.flatnonzero(mask).tolist()
        forced = self._parse_goal_id(goal_id) if goal_id is not None else None
        for i in idx:
            d = self._datas[i]
            mujoco.mj_setState(self._model, d, self._init_state, _STATE_SIG)
            if forced is not None:
                g = int(forced[i])
            else:
                g = int(self._goal_set[self._rngs[i].integers(len(self._goal_set))])
            self._goal_ids[i] = g
            self._steps[i] = 0
            self._pos[i] = self._init_pos
            if self._envs is not None:  # full Metaworld step: keep its bookkeeping coherent
                e = self._envs[i]
                mujoco.mj_forward(self._model, d)
                e.curr_path_length = 0
                metaworld_set_goal(e, self._goals_np[g].copy())
        obs, dist = self._observe()
        return self._make_td(
            obs, dist, np.zeros(n, dtype=bool), np.zeros(n, dtype=bool), with_reward=False
        )

    def _parse_goal_id(self, goal_id):
        g = torch.as_tensor(goal_id).cpu()
        if g.dtype.is_floating_point or g.dtype == torch.bool:
            raise ValueError(
                f"goal_id must be an integer in 0..{len(GOAL_POSITIONS) - 1}, got {goal_id!r}"
            )
        g = g.to(torch.int64).expand(self.batch_size).reshape(self._n).numpy()
        if ((g < 0) | (g >= len(GOAL_POSITIONS))).any():
            raise ValueError(
                f"goal_id must be an integer in 0..{len(GOAL_POSITIONS) - 1}, got {goal_id!r}"
            )
        return g

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        n = self._n
        action = tensordict.get("action").detach()
        if not self._out_cpu:
            action = action.cpu()
        onehot = action.reshape(n, self.NUM_ACTIONS).numpy()
        # zeros and ones, at least one one; a tie (several ones) takes the first, as argmax does
        bad = np.flatnonzero(((onehot != 0) & (onehot != 1)).any(-1) | (onehot.max(-1) != 1))
        if bad.size:
            raise ValueError(
                f"action must be one-hot over the {self.NUM_ACTIONS} actions of "
                f"ReacherEnv.ACTIONS (zeros and ones; a tie takes the first one), got "
                f"{onehot[bad[0]].tolist()} (batch element {bad[0]})"
            )
        acts = onehot.argmax(-1).tolist()
        pos = self._pos
        if self._envs is None:
            model, fs, hand, mid = self._model, self._frame_skip, self._hand_id, self._mocap_id
            lo, hi, scale = self._mocap_low, self._mocap_high, self._action_scale
            step, kin = mujoco.mj_step, mujoco.mj_kinematics
            repeat = self.action_repeat
            for i, a in enumerate(acts):
                d = self._datas[i]
                # Same as Metaworld's set_xyz_action + do_simulation, minus the bookkeeping:
                # move the mocap target one unit along one axis (clipped to Metaworld's mocap
                # box; the mocap quaternion never changes), set the gripper control, step.
                g = 1.0 if a == 6 else (-1.0 if a == 7 else 0.0)
                ctrl = d.ctrl
                ctrl[0] = g
                ctrl[1] = -g
                for _ in range(repeat):
                    if a < 6:
                        axis = a >> 1
                        mp = d.mocap_pos[mid]
                        v = mp[axis] + (scale if a & 1 == 0 else -scale)
                        mp[axis] = lo[axis] if v < lo[axis] else (hi[axis] if v > hi[axis] else v)
                    step(model, d, fs)
                kin(model, d)  # mj_step leaves xpos one substep stale
                pos[i] = d.xpos[hand]
        else:
            for i, a in enumerate(acts):
                e = self._envs[i]
                for _ in range(self.action_repeat):
                    e.step(_ACTION_ARRAY[a])
                pos[i] = e.data.xpos[self._hand_id]
        steps = self._steps
        steps += 1  # in place: assigning attributes of an EnvBase (an nn.Module) is slow
        obs, dist = self._observe()
        terminated = dist <= self.goal_tolerance
        truncated = (steps >= self.max_steps) & ~terminated
        return self._make_td(obs, dist, terminated, truncated, with_reward=True)

    def _observe(self):
        """Observation [n, 13|6 (+3)] and distance to the current goal [n] (float64 numpy)."""
        pos, gids = self._pos, self._goal_ids
        c = self._centred
        if self._easy:
            dists = np.sqrt(np.square(pos[:, None, :] - self._goals_np[None]).sum(-1))
            active = dists[self._arange, gids]
            # which goal is active: its slot in its own set (train k and test 4 + k share slot k)
            slot = np.eye(4)[gids % 4]
            s = 1.0 / _OBS_SCALE if c else 1.0
            parts = [dists * s, active[:, None] * s, slot]
            dist = active
        else:
            goal = self._goals_np[gids]
            dist = np.sqrt(np.square(pos - goal).sum(-1))
            if c:
                parts = [(pos - _OBS_CENTRE) / _OBS_SCALE, (goal - _OBS_CENTRE) / _OBS_SCALE]
            else:
                parts = [pos, goal]
        if self.observe_mocap:
            mid = self._mocap_id
            offset = np.stack([d.mocap_pos[mid] for d in self._datas]) - pos
            parts.append(offset / _MOCAP_OFFSET_SCALE if c else offset)
        return np.concatenate(parts, axis=-1), dist

    def _make_td(self, obs, dist, terminated, truncated, *, with_reward):
        # numpy reshapes + torch.from_numpy on fresh arrays: no copies through torch, and
        # each returned tensor owns its memory (rollouts keep them).
        bs = self._bs
        from_numpy = torch.from_numpy
        src = {
            "observation": from_numpy(obs.astype(np.float32).reshape(*bs, obs.shape[-1])),
            "position": from_numpy(self._pos.astype(np.float32).reshape(*bs, 3)),
            "goal_id": from_numpy(self._goal_ids.reshape(bs).copy()),
            "task_id": from_numpy(self._goal_ids.reshape(bs).copy()),
            "done": from_numpy((terminated | truncated).reshape(*bs, 1)),
            "terminated": from_numpy(terminated.reshape(*bs, 1)),
            "truncated": from_numpy(truncated.reshape(*bs, 1)),
        }
        if with_reward:
            src["reward"] = from_numpy((-dist).astype(np.float32).reshape(*bs, 1))
        td = new_tensordict(src, batch_size=self.batch_size)
        if not self._out_cpu:
            td = td.to(self.device, non_blocking=True)
        return td

    # ---------------------------------------------------------------- helpers
    @property
    def goal_ids(self) -> torch.Tensor:
        """Current goal id of every batch element (shape ``batch_size``)."""
        return torch.from_numpy(self._goal_ids.copy()).reshape(self.batch_size)

    @property
    def step_counts(self) -> torch.Tensor:
        """Steps taken in the current episode by every batch element (shape ``batch_size``)."""
        return torch.from_numpy(self._steps.copy()).reshape(self.batch_size)

    def greedy_action(self, tensordict: TensorDictBase | None = None) -> torch.Tensor:
        """A scripted policy: the one-hot action moving along the axis of largest error to the goal.

        Uses ``tensordict["position"]`` and ``tensordict["goal_id"]`` when given, else the
        env's current state. Returns a ``OneHot`` action of shape ``(*batch_size, 9)``, e.g.
        ``env.rollout(150, lambda td: td.set("action", env.greedy_action(td)))``. It reaches
        every goal from the start state in 30-40 steps; it is not optimal (one axis at a time).
        """
        if tensordict is None:
            pos, gids = self._pos, self._goal_ids
        else:
            pos = tensordict.get("position").detach().cpu().reshape(self._n, 3).double().numpy()
            gids = tensordict.get("goal_id").cpu().reshape(self._n).numpy()
        err = self._goals_np[gids] - pos  # [n, 3]
        axis = np.abs(err).argmax(-1)
        a = 2 * axis + (err[self._arange, axis] < 0)
        out = torch.zeros(self._n, self.NUM_ACTIONS, dtype=torch.int64)
        out[torch.arange(self._n), torch.from_numpy(a)] = 1
        return out.reshape(*self.batch_size, self.NUM_ACTIONS).to(self.device)

    # ---------------------------------------------------------------- rendering
    def render(
        self,
        index: int | Sequence[int] = 0,
        *,
        width: int = 480,
        height: int = 360,
        camera: str | None = None,
        show_goals: bool = True,
    ) -> np.ndarray:
        """Renders one batch element as an RGB ``uint8`` array of shape ``(height, width, 3)``.

        The eight goals are drawn as balls (train green, test red); the current goal also gets
        a translucent sphere of radius ``goal_tolerance``. ``camera=None`` uses a free camera
        looking at the workspace; a Metaworld camera name (``"corner"``, ``"corner2"``, ...)
        can be given instead: those cameras are rolled upside down in Metaworld's XML, so their
        image is rotated by 180 degrees (a rotation, not a mirror flip). Headless machines need
        ``MUJOCO_GL=egl`` set before ``mujoco`` is first imported.
        """
        try:  # a flat index into the batch, or a multi-index of len(batch_size)
            idx = (
                (int(index),)
                if isinstance(index, (int, np.integer))
                else tuple(int(i) for i in index)
            )
            flat = idx[0] if len(idx) == 1 else int(np.ravel_multi_index(idx, self._bs))
            if not 0 <= flat < self._n:
                raise ValueError
        except (TypeError, ValueError):
            raise ValueError(
                f"index must select one of the {self._n} batch elements, got {index!r}"
            ) from None
        key = (int(width), int(height))
        renderer = self._renderers.get(key)
        if renderer is None:
            try:
                renderer = mujoco.Renderer(self._model, height=int(height), width=int(width))
            except Exception as err:  # pragma: no cover - depends on the GL setup
                raise RuntimeError(
                    f"could not create a MuJoCo renderer ({err}); on a headless machine set "
                    "MUJOCO_GL=egl (or osmesa) before importing mujoco"
                ) from err
            self._renderers[key] = renderer
            _track_renderer(renderer)
        d = self._datas[flat]
        mujoco.mj_forward(self._model, d)  # derived quantities only; the dynamics are untouched
        option = mujoco.MjvOption()
        option.sitegroup[:] = 0  # hide Metaworld's marker sites (red finger dots, ...)
        rotate = False
        if camera is None:
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            cam.lookat[:] = (0.0, 0.55, 0.15)
            cam.distance = 1.45
            cam.azimuth = 125.0
            cam.elevation = -22.0
            renderer.update_scene(d, camera=cam, scene_option=option)
        else:
            try:
                cam_id = self._model.camera(camera).id
            except KeyError:
                names = [self._model.camera(i).name for i in range(self._model.ncam)]
                raise ValueError(f"camera must be None or one of {names}, got {camera!r}") from None
            renderer.update_scene(d, camera=camera, scene_option=option)
            rotate = d.cam_xmat[cam_id].reshape(3, 3)[2, 1] < 0  # camera "up" points down
        if show_goals:
            self._draw_goals(renderer.scene, int(self._goal_ids[flat]))
        img = renderer.render()
        if rotate:
            img = img[::-1, ::-1]
        return np.ascontiguousarray(img)

    def _draw_goals(self, scene, current: int) -> None:
        eye = np.eye(3).flatten()
        balls = []
        for gid, p in enumerate(self._goals_np):
            rgba = (0.1, 0.8, 0.1, 1.0) if gid in TRAIN_GOAL_IDS else (0.9, 0.1, 0.1, 1.0)
            balls.append((p, 0.025, rgba))
        p = self._goals_np[current]
        rgba = (0.1, 0.8, 0.1, 0.25) if current in TRAIN_GOAL_IDS else (0.9, 0.1, 0.1, 0.25)
        balls.append((p, self.goal_tolerance, rgba))
        for p, r, rgba in balls:
            if scene.ngeom >= scene.maxgeom:
                break
            mujoco.mjv_initGeom(
                scene.geoms[scene.ngeom],
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                size=np.array([r, 0.0, 0.0]),
                pos=np.asarray(p, dtype=np.float64),
                mat=eye,
                rgba=np.array(rgba, dtype=np.float32),
            )
            scene.ngeom += 1

    def close(self, *, raise_if_closed: bool = True):
        for r in self._renderers.values():
            try:
                r.close()
            except Exception:  # pragma: no cover
                pass
        self._renderers = {}
        return super().close(raise_if_closed=raise_if_closed)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(batch_size={tuple(self.batch_size)}, variant={self.variant!r}, "
            f"goals={self.goals!r}, max_steps={self.max_steps}, goal_tolerance={self.goal_tolerance}, "
            f"lean_step={self.lean_step}, action_repeat={self.action_repeat}, "
            f"action_scale={self.action_scale}, observation_norm={self.observation_norm!r}, "
            f"observe_mocap={self.observe_mocap}, device={self.device})"
        )
