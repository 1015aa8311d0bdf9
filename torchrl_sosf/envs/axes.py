"""The "Axes" 2-D navigation task of *Second-Order Rewards for Successor Features*.

A batched, pure-torch TorchRL environment: the whole batch is stepped with a
handful of tensor ops, with no Python loop over the sub-environments.
See :class:`AxesEnv` and ``docs/envs/axes.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, OneHot, Unbounded
from torchrl.envs import EnvBase

from torchrl_sosf._compat import new_tensordict
from torchrl_sosf._validation import check_batch_size, check_choice, check_int, check_number

__all__ = ["AxesEnv", "VARIANTS", "GOAL_SETS", "RANDOM_REGIONS", "OBSERVATIONS", "exact_score"]

_BatchSize = int | Sequence[int] | torch.Size

# the observation variants and goal sets of Axes and Reacher (also the config's choices)
VARIANTS: tuple[str, ...] = ("easy", "hard")
GOAL_SETS: tuple[str, ...] = ("train", "test")
RANDOM_REGIONS: tuple[str | None, ...] = (None, "x>0")  # half-random Axes (Section 4.5)
# the observation layouts: the paper's (easy R^8) or ours with the active goal (easy R^13)
OBSERVATIONS: tuple[str, ...] = ("contextual", "paper")
DEFAULT_ARENA_SCALE: float = 2.0  # the box half-width, in units of goal_radius


def _lattice_cells(name: str, value: float, step_size: float) -> int:
    """Number of step units in ``value``; raises unless it is a whole number >= 2."""
    cells = round(value / step_size)
    if abs(value / step_size - cells) > 1e-6:
        raise ValueError(
            f"{name} must be a whole multiple of step_size={step_size} so that the goals "
            f"lie on the step lattice and can be reached exactly, got {value!r} "
            f"({value / step_size:.6g} steps)"
        )
    if cells < 2:
        raise ValueError(
            f"{name} must be at least 2 * step_size={2 * step_size} (the start cells "
            f"span one step around the origin), got {value!r}"
        )
    return cells


def _arena_cells(
    arena_scale: float | None, radius_cells: int, diag_cells: int, step_size: float
) -> int | None:
    """Half-width of the arena in step units (``None``: unbounded); raises if it is bad."""
    if arena_scale is None:
        return None
    allowed = (
        "None (unbounded) or a number >= 1 such that arena_scale * goal_radius is a whole "
        "multiple of step_size and contains every goal and the 3x3 start grid"
    )
    if not (
        isinstance(arena_scale, (int, float))
        and not isinstance(arena_scale, bool)
        and math.isfinite(arena_scale)
    ):
        raise ValueError(f"arena_scale must be {allowed}, got {arena_scale!r}")
    if arena_scale <= 0:
        raise ValueError(f"arena_scale must be > 0: {allowed}, got {arena_scale!r}")
    raw = arena_scale * radius_cells
    cells = round(raw)
    if abs(raw - cells) > 1e-6:
        raise ValueError(
            f"arena_scale must be {allowed}, got {arena_scale!r}: the half-width "
            f"{arena_scale!r} * goal_radius = {raw:.6g} steps of {step_size} is not a whole "
            f"number (e.g. {DEFAULT_ARENA_SCALE} or {1 + 1 / radius_cells:.6g})"
        )
    needed = max(radius_cells, diag_cells, 1)
    if cells < needed:
        raise ValueError(
            f"arena_scale must be {allowed}, got {arena_scale!r}: the half-width "
            f"({cells} steps) does not contain every goal and the start grid (needs >= "
            f"{needed} steps, arena_scale >= {needed / radius_cells:.6g})"
        )
    return cells


def _check_device(device) -> torch.device:
    """``device`` as a ``torch.device`` this build of torch can allocate on."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as err:
        raise ValueError(
            f"device must be None or a valid torch.device (e.g. 'cpu', 'cuda'), got {device!r}"
        ) from err
    try:
        torch.empty(0, device=dev)
    except (RuntimeError, AssertionError) as err:
        available = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
        raise ValueError(
            f"device must be None or a device this torch build can use {available}, got "
            f"{device!r} ({type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''})"
        ) from err
    return dev


def _splitmix64(seed: int) -> int:
    mask = (1 << 64) - 1
    z = (seed + 0x9E3779B97F4A7C15) & mask
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & mask
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
    return z ^ (z >> 31)


class AxesEnv(EnvBase):
    """The Axes navigation task: walk on a 2-D lattice to one of 8 goals.

    **Layout.** The agent lives on the lattice ``step_size * Z^2`` inside the square
    arena ``[-h, h]^2``, ``h = arena_scale * goal_radius`` (``env.arena_half_width``;
    default ``2 R``, 8 steps; ``arena_scale=None``: no walls, the former infinite
    lattice), like Metaworld's hand limits: a move that would leave the arena leaves
    the agent at the wall (that coordinate is clamped, the step still counts).
    Eight goals are arranged around the origin (``goal_positions``,
    shape ``[8, 2]``, with ``R = goal_radius`` and ``c = test_goal_coord``):

    ====  ==========  =====  =====================================
    id    position    set    note
    ====  ==========  =====  =====================================
    0     ( R,  0)    train  on the axes
    1     ( 0,  R)    train
    2     (-R,  0)    train
    3     ( 0, -R)    train
    4     ( c,  c)    test   on the diagonals, counter-clockwise
    5     (-c,  c)    test
    6     (-c, -c)    test
    7     ( c, -c)    test
    ====  ==========  =====  =====================================

    All goals lie on the lattice (``R`` and ``c`` must be whole multiples of
    ``step_size``) so an agent can stand exactly on them. With the defaults
    (``step_size=0.66``, ``R = 4 steps = 2.64``, ``c = 3 steps = 1.98``) the test
    goals are at distance ``3 * sqrt(2) = 4.24`` steps, the lattice diagonal point
    closest to the train distance of 4 steps (``test_goal_coord=None`` picks it).

    **Episode.** On reset every sub-environment draws a goal uniformly from its
    goal set (``goals="train"``: ids 0-3, ``goals="test"``: ids 4-7) and a start cell
    uniformly from the 3x3 block ``{-s, 0, s}^2`` around the origin
    (``s = step_size``). Each step moves the agent by ``s`` in the direction of the
    action. The reward is ``-||position_{t+1} - goal||`` (the distance *after* the
    move, TorchRL convention: ``("next", "reward")`` rewards ``action``), shape
    ``[*batch, 1]``. ``terminated`` is set when the agent reaches the goal
    (distance ``< s / 2``, the reward of that step is exactly 0), ``truncated``
    after ``max_steps`` steps without reaching it, and ``done = terminated |
    truncated``.

    **Actions.** One-hot, ``OneHot(4)``, in the order of :attr:`ACTIONS`:
    ``("up", "down", "left", "right")`` with displacements, in step units,
    :attr:`ACTION_DISPLACEMENTS` = ``((0, 1), (0, -1), (-1, 0), (1, 0))``
    (``env.action_displacements`` holds them in world units). Any dtype (bool,
    int, float) is accepted, but each action must be exactly one-hot: anything
    else (``[1, 1, 0, 0]``, all zeros, ``[2, 0, 0, 0]``) raises ``ValueError``.

    **Observations** (``float32``), key ``"observation"``, chosen by ``variant``
    and ``observation`` (``"contextual"``, the default, or ``"paper"``):

    * ``variant="easy", observation="paper"``: the Euclidean distances from the
      agent to all 8 goals in goal-table order, shape ``[*batch, 8]``: the paper's
      ``R^8`` (Section 4.1). It does not say which goal is active (at the origin all
      train goals are equally far), so a model has to read ``"task_id"``.
    * ``variant="easy", observation="contextual"``: those 8 distances, then the
      distance to the active goal, then a one-hot of the active goal's slot in its
      set (``goal_id % 4``), shape ``[*batch, 13]``. The reward is *linear* in it,
      ``-observation[..., 8]``: the paper's "1-hot reward vector", and a
      single-task model sees which goal to walk to. Train goal ``k`` and test goal
      ``4 + k`` share slot ``k``.
    * ``variant="hard"`` (both ``observation`` values, as the paper's ``R^4``):
      agent ``(x, y)`` followed by the current goal ``(x, y)``, shape ``[*batch, 4]``.

    Both variants also emit, for analysis, ``"position"`` (``[*batch, 2]``,
    ``float32``), ``"goal_id"`` (``[*batch]``, ``int64`` in ``0..7``),
    ``"task_id"`` (the same values as ``"goal_id"``: the task index that losses and
    multi-task policies condition on without reading it from the observation) and
    ``"elapsed_steps"`` (``[*batch, 1]``, ``int64``, steps taken in the episode).
    The environment is stateless in the TorchRL sense: ``position``, ``goal_id``
    and ``elapsed_steps`` are the state (``env.state_spec``) and ``_step`` reads
    them from the input tensordict. ``env.reset(goal_id=k)`` starts every
    sub-environment (or, with a tensor broadcastable to the batch, each one) on
    goal ``k`` of any set (``0..7``; anything else raises ``ValueError``).

    **Half-random Axes.** With ``random_region="x>0"``, an action taken while the
    agent's ``x > 0`` (strictly) is replaced, with probability ``random_prob``, by
    an action drawn uniformly from the 4 actions (so the move differs from the
    chosen one with probability ``3/4 * random_prob``). Elsewhere, and with the
    default ``random_region=None``, the dynamics are deterministic.

    **Calibration** (defaults, ``max_steps=25``, arena ``2 R``). Mean reward per
    step = total reward / total steps over complete episodes; "exact" propagates
    the probability mass of the walker over the lattice (:func:`exact_score`),
    "Monte-Carlo" runs 65,536 episodes through the env (seed 0).
    "epsilon-greedy" is :meth:`optimal_action` with each action replaced, with
    probability 0.1, by a uniformly random one: how the paper's trained agents
    are measured.

    ======================  =====  =======  ===========
    policy                  goals  exact    Monte-Carlo
    ======================  =====  =======  ===========
    uniform random          train  -3.3671  -3.3650
    uniform random          test   -3.4789  -3.4731
    epsilon=0.1 greedy      train  -1.1530  -1.1512
    epsilon=0.1 greedy      test   -1.3433  -1.3412
    optimal (greedy)        train  -1.0654  -1.0640
    optimal (greedy)        test   -1.2692  -1.2680
    ======================  =====  =======  ===========

    The paper reports about -3.43 for the random policy and about -1.28 to -1.31
    for trained (epsilon=0.1) agents, on both goal sets. The walls move only the
    random row (no walls: -3.3773 / -3.4894; ``arena_scale=1.5``: -3.320 on the
    train goals, off -3.43 by more than 0.1), and standing still against a wall,
    at least 4 steps from every goal, scores -2.64 per step or worse, so a policy
    cannot score by pinning itself to a wall. For a fixed lattice every
    score is proportional to ``step_size``. This lattice (``R = 4``, ``c = 3``
    steps) puts the random policy within 0.06 of -3.43 on *both* goal sets
    (``s = 0.66`` nearly centres them), and of the lattices that do so it keeps the
    epsilon=0.1 greedy score closest to the trained figures (-1.15 / -1.34
    bracket them). Alternatives (exact, random and epsilon=0.1 greedy, train /
    test): the former ``R = 7 steps, s = 0.452`` gives -3.419 / -3.448 and
    -1.394 / -1.532 (epsilon-greedy 0.08 to 0.25 below the trained agents);
    ``R = 3, s = 0.5`` gives -3.344 / -3.198 and -1.313 / -1.353 (random misses
    -3.43, by 0.23 on the test goals). The optimal score on the test goals is
    lower than on the train goals because a diagonal goal takes 6 moves for a
    distance of 4.24 steps; no return-maximising epsilon=0.1 agent beats the
    epsilon=0.1 greedy row (checked by dynamic programming), so the paper's
    test-goal figure is 0.03 to 0.06 out of reach. Neither the variant nor the
    ``observation`` layout changes any of these numbers. See ``docs/envs/axes.md`` for the full
    comparison.

    Args:
        batch_size (int, tuple of ints or torch.Size): the batch of independent
            sub-environments; an int ``n`` means ``(n,)``. Defaults to ``()``.
        variant (str): ``"easy"`` or ``"hard"`` (see above). Defaults to ``"easy"``.
        goals (str): ``"train"`` or ``"test"``, the goal set sampled at reset.
            Defaults to ``"train"``.

    Keyword Args:
        goal_radius (float): distance ``R`` of the train goals from the origin; a
            whole multiple (>= 2) of ``step_size``. Defaults to ``2.64`` (4 steps).
        step_size (float): length ``s`` of one move. Defaults to ``0.66``.
        test_goal_coord (float, optional): coordinate ``c`` of the diagonal test
            goals ``(+-c, +-c)``; a whole multiple (>= 2) of ``step_size``.
            Defaults to the lattice multiple closest to ``goal_radius / sqrt(2)``:
            ``1.98`` (3 steps) with the default geometry.
        max_steps (int): episode length limit (truncation). Defaults to ``25``.
        device (torch.device, optional): device of the tensors. Defaults to
            ``None`` (CPU tensors, tensordicts without a device, as in TorchRL).
        seed (int, optional): seed of the environment's ``torch.Generator``, which
            drives the resets and the random region. ``None`` draws one from
            torch's global generator (so ``torch.manual_seed`` makes it
            reproducible). Random actions of ``env.rand_action`` / ``rollout``
            without a policy come, as everywhere in TorchRL, from the global
            generator.
        random_region (str, optional): ``None`` (deterministic) or ``"x>0"``.
        random_prob (float): probability in ``[0, 1]`` that an action in the random
            region is replaced by a uniformly random one. Defaults to ``0.5``.
        observation (str): ``"contextual"`` (easy ``R^13``: the 8 distances, the
            active one and the goal's slot) or ``"paper"`` (easy ``R^8``, the 8
            distances alone, Section 4.1). The hard observation is ``R^4`` in both.
            Defaults to ``"contextual"`` (a single-task model must see which goal is
            active; see ``docs/envs/axes.md``).
        arena_scale (float, optional): half-width of the square arena in units of
            ``goal_radius``; ``arena_scale * goal_radius`` must be a whole multiple
            of ``step_size`` that contains every goal (``>= 1`` with the default
            geometry). ``None``: no walls. Defaults to ``2.0`` (8 steps).

    Examples:
        >>> import torch
        >>> from torchrl_sosf.envs import AxesEnv
        >>> env = AxesEnv(batch_size=4, variant="easy", goals="train", seed=0)
        >>> env.step_size, env.goal_radius, env.test_goal_coord  # 4 and 3 steps
        (0.66, 2.64, 1.98)
        >>> (env.goal_positions / env.step_size).round().int().tolist()  # in steps
        [[4, 0], [0, 4], [-4, 0], [0, -4], [3, 3], [-3, 3], [-3, -3], [3, -3]]
        >>> td = env.reset()
        >>> td["observation"].shape, td["position"].shape, td["goal_id"].shape
        (torch.Size([4, 13]), torch.Size([4, 2]), torch.Size([4]))
        >>> bool((td["goal_id"] < 4).all())  # train goals only
        True
        >>> td = env.rand_step(td)
        >>> td["next", "reward"].shape
        torch.Size([4, 1])
        >>> dist = (td["next", "position"] - env.goal_positions[td["goal_id"]]).norm(dim=-1)
        >>> torch.allclose(td["next", "reward"].squeeze(-1), -dist)
        True
        >>> rollout = env.rollout(60, break_when_any_done=False)  # auto partial resets
        >>> rollout.shape
        torch.Size([4, 60])
        >>> AxesEnv(variant="hard").reset()["observation"].shape
        torch.Size([4])
        >>> paper = AxesEnv(batch_size=2, variant="easy", observation="paper", seed=0)
        >>> td = paper.reset(goal_id=torch.tensor([0, 5]))  # R^8, the task in task_id
        >>> td["observation"].shape, td["task_id"].tolist()
        (torch.Size([2, 8]), [0, 5])
        >>> env.arena_half_width == 2 * env.goal_radius  # walls at +-8 steps
        True

    The optimal (shortest-path) policy reaches its goal, where the reward is 0:

        >>> optimal = lambda td: td.set("action", env.optimal_action(td))
        >>> traj = env.rollout(25, optimal)  # stops when any sub-env is done
        >>> term = traj["next", "terminated"]
        >>> bool(term[:, -1].any()), bool((traj["next", "reward"][term] == 0).all())
        (True, True)
    """

    ACTIONS: tuple[str, ...] = ("up", "down", "left", "right")
    ACTION_DISPLACEMENTS: tuple[tuple[int, int], ...] = ((0, 1), (0, -1), (-1, 0), (1, 0))
    VARIANTS: tuple[str, ...] = VARIANTS
    GOAL_SETS: tuple[str, ...] = GOAL_SETS
    RANDOM_REGIONS: tuple[str | None, ...] = RANDOM_REGIONS
    OBSERVATIONS: tuple[str, ...] = OBSERVATIONS
    DEFAULT_ARENA_SCALE: float = DEFAULT_ARENA_SCALE
    NUM_GOALS: int = 8
    GOALS_PER_SET: int = 4

    DEFAULT_STEP_SIZE: float = 0.66
    DEFAULT_GOAL_RADIUS: float = 4 * 0.66  # 4 steps = 2.64
    # not an argument default (``test_goal_coord=None`` derives ``c`` from
    # ``goal_radius``): what that rule gives for the default geometry,
    # round(4 / sqrt(2)) = 3 steps = 1.98.
    DEFAULT_TEST_GOAL_COORD: float = 3 * 0.66

    batch_locked = True

    def __init__(
        self,
        batch_size: _BatchSize = (),
        variant: str = "easy",
        goals: str = "train",
        *,
        goal_radius: float = DEFAULT_GOAL_RADIUS,
        step_size: float = DEFAULT_STEP_SIZE,
        test_goal_coord: float | None = None,
        max_steps: int = 25,
        device: torch.device | str | None = None,
        seed: int | None = None,
        random_region: str | None = None,
        random_prob: float = 0.5,
        observation: str = "contextual",
        arena_scale: float | None = DEFAULT_ARENA_SCALE,
    ) -> None:
        batch_size = check_batch_size(batch_size)
        check_choice("variant", variant, self.VARIANTS)
        check_choice("observation", observation, self.OBSERVATIONS)
        check_choice("goals", goals, self.GOAL_SETS)
        step_size = check_number("step_size", step_size)
        if step_size <= 0:
            raise ValueError(f"step_size must be > 0, got {step_size!r}")
        goal_radius = check_number("goal_radius", goal_radius)
        radius_cells = _lattice_cells("goal_radius", goal_radius, step_size)
        if test_goal_coord is None:
            diag_cells = max(2, round(radius_cells / math.sqrt(2)))
        else:
            test_goal_coord = check_number("test_goal_coord", test_goal_coord)
            diag_cells = _lattice_cells("test_goal_coord", test_goal_coord, step_size)
        max_steps = check_int("max_steps", max_steps, 1)
        if seed is not None:
            seed = check_int("seed", seed)
            if not 0 <= seed < 2**64:
                raise ValueError(f"seed must be None or an int in [0, 2**64), got {seed!r}")
        check_choice("random_region", random_region, self.RANDOM_REGIONS)
        random_prob = check_number("random_prob", random_prob, minimum=0, maximum=1)
        arena_cells = _arena_cells(arena_scale, radius_cells, diag_cells, step_size)
        if device is not None:
            device = _check_device(device)

        super().__init__(device=device, batch_size=batch_size)
        self.variant = variant
        self.goals = goals
        self.step_size = step_size
        self.goal_radius = radius_cells * step_size
        self.test_goal_coord = diag_cells * step_size
        self.max_steps = max_steps
        self.random_region = random_region
        self.random_prob = random_prob
        self.observation = observation
        self.arena_scale = arena_scale
        # half-width of the square arena [-h, h]^2 (world units); None: unbounded
        self.arena_half_width: float | None = (
            None if arena_cells is None else arena_cells * step_size
        )
        self._arena_cells = arena_cells
        self._hard = variant == "hard"
        self._paper = observation == "paper"
        self._inv_step = 1.0 / step_size
        self._half_step = 0.5 * step_size

        dev = self.device
        r, c = radius_cells, diag_cells
        goal_cells = torch.tensor(
            [[r, 0], [0, r], [-r, 0], [0, -r], [c, c], [-c, c], [-c, -c], [c, -c]],
            dtype=torch.float32,
            device=dev,
        )
        # positions are always ``cells * step_size`` computed in float32, so an agent
        # standing on a goal is at distance exactly 0 from it.
        self.goal_positions: torch.Tensor = goal_cells * step_size
        self._goal_x = self.goal_positions[:, 0].contiguous()
        self._goal_y = self.goal_positions[:, 1].contiguous()
        # easy-variant goal indicator: goal k -> one-hot of its slot k % 4
        self._slot_one_hot = torch.eye(self.GOALS_PER_SET, dtype=torch.float32, device=dev).repeat(
            2, 1
        )
        self.train_goal_ids: torch.Tensor = torch.arange(0, 4, device=dev)
        self.test_goal_ids: torch.Tensor = torch.arange(4, 8, device=dev)
        self._goal_set = self.train_goal_ids if goals == "train" else self.test_goal_ids
        self._disp_cells = torch.tensor(self.ACTION_DISPLACEMENTS, dtype=torch.float32, device=dev)
        self.action_displacements: torch.Tensor = self._disp_cells * step_size

        self._make_spec()
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self.set_seed(seed)

    # ------------------------------------------------------------------ setup
    def _make_spec(self) -> None:
        bs = self.batch_size
        dev = self.device
        if self._hard:
            obs_dim = 4
        elif self._paper:
            obs_dim = self.NUM_GOALS
        else:
            obs_dim = self.NUM_GOALS + 1 + self.GOALS_PER_SET
        state = {
            "position": Unbounded(shape=(*bs, 2), dtype=torch.float32, device=dev),
            "goal_id": Categorical(self.NUM_GOALS, shape=bs, dtype=torch.int64, device=dev),
            "elapsed_steps": Bounded(
                low=0, high=self.max_steps, shape=(*bs, 1), dtype=torch.int64, device=dev
            ),
        }
        self.observation_spec = Composite(
            observation=Unbounded(shape=(*bs, obs_dim), dtype=torch.float32, device=dev),
            # the task index (= goal_id), an output only: the state is goal_id
            task_id=Categorical(self.NUM_GOALS, shape=bs, dtype=torch.int64, device=dev),
            **{k: v.clone() for k, v in state.items()},
            shape=bs,
            device=dev,
        )
        self.state_spec = Composite(state, shape=bs, device=dev)
        self.action_spec = OneHot(4, shape=(*bs, 4), device=dev)
        self.reward_spec = Unbounded(shape=(*bs, 1), dtype=torch.float32, device=dev)
        self.done_spec = Composite(
            done=Categorical(2, shape=(*bs, 1), dtype=torch.bool, device=dev),
            terminated=Categorical(2, shape=(*bs, 1), dtype=torch.bool, device=dev),
            truncated=Categorical(2, shape=(*bs, 1), dtype=torch.bool, device=dev),
            shape=bs,
            device=dev,
        )

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        rng = torch.Generator(device=self.device)
        # scramble the seed: with ``torch.manual_seed(k)`` and ``AxesEnv(seed=k)``
        # the env generator and torch's global one (random actions) would
        # otherwise produce the very same stream, correlating actions with goals.
        rng.manual_seed(_splitmix64(int(seed)))
        self.rng = rng

    def observe(self, position: torch.Tensor, goal_id: torch.Tensor) -> torch.Tensor:
        """The observation of the agent at ``position`` ``[*B, 2]`` with goal ``goal_id``
        ``[*B]``: what a step to there would return (to probe a model at chosen cells).

        Examples:
            >>> env = AxesEnv(batch_size=(1,), variant="hard")
            >>> env.observe(torch.tensor([[1.0, 2.0]]), torch.tensor([0])).shape
            torch.Size([1, 4])
        """
        return self._observation(position, goal_id)[0]

    # --------------------------------------------------------------- dynamics
    def _observation(
        self, position: torch.Tensor, goal_id: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Returns ``(observation, distance_to_goal[..., 1])``."""
        # sqrt(dx^2 + dy^2) with a few elementwise ops: much faster on CPU than
        # ``vector_norm`` over a trailing dim of size 2.
        x, y = position[..., 0:1], position[..., 1:2]
        if self._hard:
            goal_xy = self.goal_positions[goal_id]
            dx = x - goal_xy[..., 0:1]
            dy = y - goal_xy[..., 1:2]
            dist = dx.mul_(dx).addcmul_(dy, dy).sqrt_()
            return torch.cat([position, goal_xy], dim=-1), dist
        dx = x - self._goal_x
        dy = y - self._goal_y
        dist = dx.mul_(dx).addcmul_(dy, dy).sqrt_()
        active = dist.gather(-1, goal_id.unsqueeze(-1))
        if self._paper:  # the paper's R^8: the 8 distances alone
            return dist, active
        # which goal is active: slot goal_id % 4 in the goal's own set
        slot = self._slot_one_hot[goal_id]
        return torch.cat([dist, active, slot], dim=-1), active

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        # A fresh state is drawn for the whole batch; for a partial reset
        # (``"_reset"`` mask) ``EnvBase.reset`` keeps the entries that are not
        # reset from the input tensordict.
        forced = kwargs.pop("goal_id", None)
        if kwargs:
            raise TypeError(
                f"AxesEnv.reset got unexpected keyword(s) {sorted(kwargs)}; "
                "the only one is goal_id (an int or int tensor of 0..7)"
            )
        bs = self.batch_size
        rng, dev = self.rng, self.device
        goal_id = self._goal_set[torch.randint(0, 4, bs, generator=rng, device=dev)]
        if forced is not None:
            goal_id = self._parse_goal_id(forced)
        cells = torch.randint(-1, 2, (*bs, 2), generator=rng, device=dev)
        position = cells.to(torch.float32).mul_(self.step_size)
        obs, _ = self._observation(position, goal_id)
        false = torch.zeros((*bs, 1), dtype=torch.bool, device=dev)
        return new_tensordict(
            {
                "observation": obs,
                "position": position,
                "goal_id": goal_id,
                "task_id": goal_id.clone(),
                "elapsed_steps": torch.zeros((*bs, 1), dtype=torch.int64, device=dev),
                "done": false,
                "terminated": false.clone(),
                "truncated": false.clone(),
            },
            batch_size=bs,
            device=dev,
        )

    def _parse_goal_id(self, goal_id) -> torch.Tensor:
        """``goal_id`` (int or int tensor broadcastable to the batch) as an int64 tensor."""
        msg = (
            f"goal_id must be an int or an integer tensor broadcastable to batch_size="
            f"{tuple(self.batch_size)}, with values in 0..{self.NUM_GOALS - 1} "
            f"(train 0-3, test 4-7), got {goal_id!r}"
        )
        g = torch.as_tensor(goal_id)
        if g.dtype.is_floating_point or g.dtype.is_complex or g.dtype == torch.bool:
            raise ValueError(msg)
        if ((g < 0) | (g >= self.NUM_GOALS)).any():
            raise ValueError(msg)
        try:
            g = g.to(device=self.device, dtype=torch.int64).expand(self.batch_size)
        except RuntimeError as err:
            raise ValueError(msg) from err
        return g.clone()

    def _check_action(self, action: torch.Tensor) -> None:
        """Raises unless every action is exactly one-hot over the 4 actions."""
        if action.shape[-1:] != (4,):
            raise ValueError(
                f"action must be one-hot over the 4 actions {self.ACTIONS}, shape "
                f"[*batch, 4], got shape {tuple(action.shape)}"
            )
        ones = action == 1
        bad = ((action != 0) & ~ones).any(-1) | (ones.sum(-1) != 1)
        if bad.any():
            idx = tuple(int(i[0]) for i in bad.nonzero(as_tuple=True))
            raise ValueError(
                f"action must be one-hot over the 4 actions {self.ACTIONS} (exactly one "
                f"entry 1, the others 0), got {action[idx].tolist()} (batch element "
                f"{idx[0] if len(idx) == 1 else idx}); hint: "
                "torch.nn.functional.one_hot(index, 4)"
            )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        position = tensordict.get("position")
        goal_id = tensordict.get("goal_id")
        action = tensordict.get("action")
        self._check_action(action)
        if action.dtype != torch.float32:
            action = action.to(torch.float32)
        # one-hot @ table: the displacement (in step units) of the chosen action
        disp = action @ self._disp_cells
        if self.random_region is not None:
            rng, dev = self.rng, self.device
            shape = position.shape[:-1]
            flip = torch.rand(shape, generator=rng, device=dev) < self.random_prob
            flip &= position[..., 0] > 0
            rand_idx = torch.randint(0, 4, shape, generator=rng, device=dev)
            disp = torch.where(flip.unsqueeze(-1), self._disp_cells[rand_idx], disp)
        # snap to the lattice: position = cells * step_size, exactly, at every step
        cells = torch.round(position * self._inv_step).add_(disp)
        if self._arena_cells is not None:  # a move out of the arena stops at the wall
            cells.clamp_(-self._arena_cells, self._arena_cells)
        position = cells.mul_(self.step_size)
        obs, dist = self._observation(position, goal_id)
        elapsed = tensordict.get("elapsed_steps") + 1
        terminated = dist < self._half_step
        truncated = (elapsed >= self.max_steps) & ~terminated
        return new_tensordict(
            {
                "observation": obs,
                "position": position,
                "goal_id": goal_id,
                "task_id": goal_id.clone(),
                "elapsed_steps": elapsed,
                "reward": dist.neg(),
                "done": terminated | truncated,
                "terminated": terminated,
                "truncated": truncated,
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    # ---------------------------------------------------------------- helpers
    def optimal_action(self, tensordict: TensorDictBase) -> torch.Tensor:
        """One-hot action of the optimal (shortest-path, greedy) policy.

        Picks the action whose move brings the agent closest to its goal (ties go
        to the first action in :attr:`ACTIONS`). In this deterministic lattice it
        follows a shortest path and maximises the return from every start cell.

        Args:
            tensordict: holds ``"position"`` and ``"goal_id"`` (e.g. the output of
                :meth:`reset` or of ``step_mdp``).

        Returns:
            a tensor of shape ``[*batch, 4]`` with the dtype of the action spec.
        """
        position = tensordict.get("position")
        goal_xy = self.goal_positions[tensordict.get("goal_id")]
        nxt = position.unsqueeze(-2) + self.action_displacements
        dist = torch.linalg.vector_norm(nxt - goal_xy.unsqueeze(-2), dim=-1)
        idx = dist.argmin(-1)
        return torch.nn.functional.one_hot(idx, 4).to(self.action_spec.dtype)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(batch_size={tuple(self.batch_size)}, "
            f"variant={self.variant!r}, goals={self.goals!r}, goal_radius={self.goal_radius:g}, "
            f"step_size={self.step_size:g}, test_goal_coord={self.test_goal_coord:g}, "
            f"max_steps={self.max_steps}, random_region={self.random_region!r}, "
            f"random_prob={self.random_prob:g}, observation={self.observation!r}, "
            f"arena_scale={self.arena_scale!r}, device={self.device})"
        )


CALIBRATION_POLICIES: tuple[str, ...] = ("random", "eps-greedy", "optimal")


def exact_score(
    env: AxesEnv, policy: str, goal_id: int | None = None, *, epsilon: float = 0.1
) -> float:
    """Exact mean reward per step (total reward / total steps) of a policy on ``env``.

    Propagates the probability mass of the not-yet-terminated walker over the
    lattice cells (start uniform on the 3x3 block, ``env.max_steps`` steps, moves
    clamped at the arena's walls as in :meth:`AxesEnv._step`; an unbounded env uses a
    window the walker cannot leave). ``policy`` is ``"random"`` (uniform),
    ``"optimal"`` (:meth:`AxesEnv.optimal_action`) or ``"eps-greedy"`` (the optimal
    action, replaced with probability ``epsilon`` by a uniform one). Deterministic
    dynamics only (``random_region=None``).

    Args:
        env: the geometry (``step_size``, goals, ``max_steps``, arena) to score.
        policy: one of ``"random"``, ``"eps-greedy"``, ``"optimal"``.
        goal_id: one goal (``0..7``); ``None`` averages the 4 goals of ``env.goals``
            (they are equally likely).
        epsilon: the exploration rate of ``"eps-greedy"``.

    Examples:
        >>> env = AxesEnv()  # arena 2 R = 8 steps
        >>> round(exact_score(env, "random"), 4), round(exact_score(env, "eps-greedy"), 4)
        (-3.3671, -1.153)
        >>> round(exact_score(AxesEnv(arena_scale=None), "random"), 4)  # no walls
        -3.3773
    """
    check_choice("policy", policy, CALIBRATION_POLICIES)
    if env.random_region is not None:
        raise ValueError(
            f"exact_score needs deterministic dynamics: random_region must be None, "
            f"got {env.random_region!r}"
        )
    if goal_id is None:
        ids = env._goal_set.tolist()
        return sum(exact_score(env, policy, g, epsilon=epsilon) for g in ids) / len(ids)
    s = env.step_size
    gx, gy = (round(v / s) for v in env.goal_positions[goal_id].tolist())
    if env._arena_cells is None:
        w, walls = env.max_steps + 2 + max(abs(gx), abs(gy)), False
    else:
        w, walls = env._arena_cells, True
    n = 2 * w + 1
    cells = torch.stack(
        torch.meshgrid(torch.arange(-w, w + 1), torch.arange(-w, w + 1), indexing="ij"), -1
    )
    xs = torch.arange(-w, w + 1, dtype=torch.float64)
    dist = s * torch.sqrt((xs[:, None] - gx) ** 2 + (xs[None, :] - gy) ** 2)
    if policy == "random":
        pi = torch.full((n, n, 4), 0.25, dtype=torch.float64)
    else:
        position = cells.to(torch.float32).mul_(s)  # the env's float32 positions
        state = new_tensordict(
            {"position": position, "goal_id": torch.full((n, n), goal_id)}, batch_size=(n, n)
        )
        greedy = env.optimal_action(state).to(torch.float64)
        eps = epsilon if policy == "eps-greedy" else 0.0
        pi = (1.0 - eps) * greedy + eps / 4  # [n, n, 4]: up, down, left, right
    p = torch.zeros(n, n, dtype=torch.float64)
    p[w - 1 : w + 2, w - 1 : w + 2] = 1.0 / 9.0
    total_r, total_n = 0.0, 0.0
    for _ in range(env.max_steps):
        total_n += p.sum().item()
        m = p.unsqueeze(-1) * pi
        q = torch.zeros_like(p)
        q[:, 1:] += m[:, :-1, 0]  # up: y + 1
        q[:, :-1] += m[:, 1:, 1]  # down: y - 1
        q[:-1, :] += m[1:, :, 2]  # left: x - 1
        q[1:, :] += m[:-1, :, 3]  # right: x + 1
        if walls:  # a move into the wall stays put
            q[:, -1] += m[:, -1, 0]
            q[:, 0] += m[:, 0, 1]
            q[0, :] += m[0, :, 2]
            q[-1, :] += m[-1, :, 3]
        total_r -= (q * dist).sum().item()
        q[w + gx, w + gy] = 0.0  # terminated
        p = q
    return total_r / total_n
