"""Tests of :class:`torchrl_sosf.envs.AxesEnv` (the Axes navigation task)."""

from __future__ import annotations

import doctest
import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs, step_mdp

import torchrl_sosf.envs.axes as axes_module
from torchrl_sosf.envs import AxesEnv

torch.set_num_threads(1)

UP, DOWN, LEFT, RIGHT = range(4)


def one_hot(idx: torch.Tensor | int, env: AxesEnv) -> torch.Tensor:
    idx = torch.as_tensor(idx).expand(env.batch_size)
    return torch.nn.functional.one_hot(idx, 4).to(env.action_spec.dtype)


def goal_xy(env: AxesEnv, td: TensorDict) -> torch.Tensor:
    return env.goal_positions[td["goal_id"]]


def step(env: AxesEnv, td: TensorDict, action: torch.Tensor) -> TensorDict:
    td.set("action", action)
    return env.step(td)


# ------------------------------------------------------------------ specs / API
@pytest.mark.parametrize("variant", ["easy", "hard"])
@pytest.mark.parametrize("batch_size", [(), (1,), (64,), (2, 3)])
def test_check_env_specs(variant, batch_size):
    env = AxesEnv(batch_size, variant, seed=0)
    check_env_specs(env, break_when_any_done="both")
    assert env.batch_size == torch.Size(batch_size)


@pytest.mark.parametrize("goals", ["train", "test"])
def test_check_env_specs_test_goals_and_random_region(goals):
    check_env_specs(AxesEnv(16, "hard", goals, random_region="x>0", seed=1))


@pytest.mark.parametrize(
    "batch_size, expected",
    [(5, (5,)), ((5,), (5,)), (torch.Size([2, 3]), (2, 3)), ([4], (4,)), ((), ())],
)
def test_batch_size_forms(batch_size, expected):
    env = AxesEnv(batch_size)
    assert env.batch_size == torch.Size(expected)
    td = env.reset()
    assert td.batch_size == torch.Size(expected)
    assert td["position"].shape == (*expected, 2)
    assert td["goal_id"].shape == expected
    assert td["elapsed_steps"].shape == (*expected, 1)


def test_public_tables():
    env = AxesEnv()
    s, r, c = env.step_size, env.goal_radius, env.test_goal_coord
    assert AxesEnv.ACTIONS == ("up", "down", "left", "right")
    assert AxesEnv.ACTION_DISPLACEMENTS == ((0, 1), (0, -1), (-1, 0), (1, 0))
    torch.testing.assert_close(
        env.action_displacements, torch.tensor([[0, s], [0, -s], [-s, 0], [s, 0]])
    )
    expected = torch.tensor(
        [[r, 0], [0, r], [-r, 0], [0, -r], [c, c], [-c, c], [-c, -c], [c, -c]],
        dtype=torch.float32,
    )
    torch.testing.assert_close(env.goal_positions, expected)
    assert env.train_goal_ids.tolist() == [0, 1, 2, 3]
    assert env.test_goal_ids.tolist() == [4, 5, 6, 7]
    # calibrated defaults: s = 0.66, R = 4 steps, test goals at (+-3, +-3) steps
    assert (s, r, c) == pytest.approx((0.66, 4 * 0.66, 3 * 0.66))
    assert (s, r, c) == pytest.approx(
        (AxesEnv.DEFAULT_STEP_SIZE, AxesEnv.DEFAULT_GOAL_RADIUS, AxesEnv.DEFAULT_TEST_GOAL_COORD)
    )
    assert torch.equal(
        (env.goal_positions / s).round(),
        torch.tensor([[4.0, 0], [0, 4], [-4, 0], [0, -4], [3, 3], [-3, 3], [-3, -3], [3, -3]]),
    )
    train, test = env.goal_positions[:4], env.goal_positions[4:]
    assert torch.allclose(train.norm(dim=-1), torch.full((4,), r))
    assert (train == 0).sum(-1).tolist() == [1, 1, 1, 1]  # on the axes
    assert torch.equal(test[:, 0].abs(), test[:, 1].abs())  # on the diagonals
    cells = env.goal_positions / s
    assert torch.allclose(cells, cells.round(), atol=1e-5)  # on the step lattice


def test_test_goal_coord_default_follows_radius():
    assert AxesEnv().test_goal_coord == pytest.approx(1.98)  # round(4 / sqrt 2) = 3 steps
    # the default rule follows goal_radius (it is not pinned to 1.98)
    assert AxesEnv(goal_radius=7 * 0.66).test_goal_coord == pytest.approx(5 * 0.66)
    # the former calibration, R = 7 steps of 0.452, test goals at (+-5, +-5) steps
    assert AxesEnv(goal_radius=3.164, step_size=0.452).test_goal_coord == pytest.approx(2.26)
    env = AxesEnv(goal_radius=3.0, step_size=0.5)
    assert env.test_goal_coord == pytest.approx(2.0)  # round(6 / sqrt 2) = 4 steps
    env = AxesEnv(goal_radius=3.0, step_size=0.5, test_goal_coord=2.5)
    assert env.goal_positions[4].tolist() == [2.5, 2.5]


def test_specs_content():
    env = AxesEnv(3, "hard", max_steps=10)
    assert env.action_spec.shape == (3, 4)
    assert env.observation_spec["observation"].shape == (3, 4)
    assert env.observation_spec["observation"].dtype == torch.float32
    assert env.observation_spec["position"].shape == (3, 2)
    assert env.observation_spec["goal_id"].space.n == 8
    assert set(env.state_spec.keys()) == {"position", "goal_id", "elapsed_steps"}
    assert env.reward_spec.shape == (3, 1)
    assert set(env.done_spec.keys()) == {"done", "terminated", "truncated"}
    assert AxesEnv(3, "easy").observation_spec["observation"].shape == (3, 13)


def test_docstring_examples():
    result = doctest.testmod(axes_module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 5
    assert result.failed == 0


# -------------------------------------------------------- observations / reward
@pytest.mark.parametrize("goals", ["train", "test"])
def test_easy_observation_is_distance_to_goal_table(goals):
    env = AxesEnv(256, "easy", goals, seed=0)
    td = env.reset()
    gen = torch.Generator().manual_seed(0)
    for _ in range(10):
        expected = torch.cdist(td["position"].double(), env.goal_positions.double())
        torch.testing.assert_close(td["observation"][:, :8].double(), expected, atol=1e-5, rtol=0)
        # the active goal's distance, then the one-hot of its slot within its set
        active = expected.gather(-1, td["goal_id"].unsqueeze(-1))
        torch.testing.assert_close(td["observation"][:, 8:9].double(), active, atol=1e-5, rtol=0)
        slot = td["observation"][:, 9:]
        assert torch.equal(slot, one_hot(td["goal_id"] % 4, env).float())
        assert td["observation"].dtype == torch.float32
        td = step(env, td, one_hot(torch.randint(0, 4, (256,), generator=gen), env))
        td = step_mdp(td)


def test_hard_observation_is_position_and_goal():
    env = AxesEnv(256, "hard", "test", seed=0)
    td = env.reset()
    for a in [UP, RIGHT, RIGHT, DOWN]:
        assert td["observation"].dtype == torch.float32
        assert torch.equal(td["observation"][:, :2], td["position"])
        assert torch.equal(td["observation"][:, 2:], goal_xy(env, td))
        td = step_mdp(step(env, td, one_hot(a, env)))
    assert (td["goal_id"] >= 4).all()


@pytest.mark.parametrize("variant", ["easy", "hard"])
def test_move_and_reward_after_move(variant):
    env = AxesEnv(512, variant, seed=2)
    td = env.reset()
    gen = torch.Generator().manual_seed(1)
    for _ in range(12):
        idx = torch.randint(0, 4, (512,), generator=gen)
        before = td["position"].clone()
        out = step(env, td, one_hot(idx, env))
        nxt = out["next"]
        # moved by exactly one step in the action direction
        torch.testing.assert_close(
            nxt["position"] - before, env.action_displacements[idx], atol=1e-5, rtol=0
        )
        # reward = -distance between the NEW position and the goal
        dist = (nxt["position"] - goal_xy(env, out)).norm(dim=-1, keepdim=True)
        assert nxt["reward"].shape == (512, 1)
        torch.testing.assert_close(nxt["reward"], -dist, atol=1e-5, rtol=0)
        assert (nxt["reward"] < 0).sum() > 0
        assert torch.equal(nxt["goal_id"], out["goal_id"])
        torch.testing.assert_close(nxt["elapsed_steps"], out["elapsed_steps"] + 1)
        td = env.step_mdp(out)
        keep = ~nxt["done"].squeeze(-1)
        if not keep.all():  # (rare) reached a goal: restart those episodes
            td = env.reset(td.set("_reset", (~keep).unsqueeze(-1)))


def test_action_dtypes_are_equivalent():
    base = AxesEnv(64, seed=5)
    td0 = base.reset()
    idx = torch.randint(0, 4, (64,), generator=torch.Generator().manual_seed(0))
    results = []
    for dtype in (torch.bool, torch.int64, torch.float32, torch.uint8):
        td = td0.clone().set("action", torch.nn.functional.one_hot(idx, 4).to(dtype))
        results.append(base.step(td)["next", "position"])
    for r in results[1:]:
        assert torch.equal(r, results[0])


def test_single_env_reward_and_observation_values():
    env = AxesEnv(goal_radius=3.0, step_size=0.5, seed=0)
    td = env.reset()
    start = td["position"].clone()
    goal = goal_xy(env, td)
    td = step(env, td, one_hot(RIGHT, env))
    new = start + torch.tensor([0.5, 0.0])
    assert torch.equal(td["next", "position"], new)
    expected = -math.dist(new.tolist(), goal.tolist())
    assert td["next", "reward"].shape == (1,)
    assert td["next", "reward"].item() == pytest.approx(expected, abs=1e-6)
    assert td["next", "observation"].shape == (13,)
    # easy: the reward is linear in the observation, -observation[8]
    assert td["next", "observation"][8].item() == pytest.approx(-expected, abs=1e-6)


# -------------------------------------------------------- termination / truncation
@pytest.mark.parametrize("goals", ["train", "test"])
def test_optimal_policy_terminates_on_the_goal(goals):
    env = AxesEnv(512, "easy", goals, seed=3)
    td = env.reset()
    s = env.step_size
    manhattan = ((goal_xy(env, td) - td["position"]).abs().sum(-1) / s).round().long()
    steps_taken = torch.zeros(512, dtype=torch.long)
    ret = torch.zeros(512)
    alive = torch.ones(512, dtype=torch.bool)
    for t in range(1, env.max_steps + 1):
        out = step(env, td, env.optimal_action(td))
        nxt = out["next"]
        term = nxt["terminated"].squeeze(-1)
        # the goal is reached (reward exactly 0) on the step that terminates
        assert torch.equal(
            nxt["reward"].squeeze(-1)[term & alive], torch.zeros(int((term & alive).sum()))
        )
        assert not nxt["truncated"][alive].any()
        assert torch.equal(nxt["done"], nxt["terminated"] | nxt["truncated"])
        ret += torch.where(alive, nxt["reward"].squeeze(-1), 0.0)
        steps_taken += alive.long()
        newly = term & alive
        assert torch.equal(manhattan[newly], torch.full((int(newly.sum()),), t))
        alive &= ~term
        td = env.maybe_reset(env.step_mdp(out))  # restarts the finished episodes
        if not alive.any():
            break
    assert not alive.any()
    assert torch.equal(steps_taken, manhattan)  # shortest paths
    score = (ret.sum() / steps_taken.sum()).item()
    # exact optimal per-step score with uniform starts: -1.0654 (train), -1.2692 (test)
    assert score == pytest.approx(-1.0654 if goals == "train" else -1.2692, abs=0.02)


def test_truncation_after_exactly_max_steps():
    env = AxesEnv(128, "hard", "train", seed=4)
    td = env.reset()
    for t in range(1, 26):
        # up/down oscillation: |x| <= 1 and |y| <= 2 steps, never reaches a train
        # goal 4 steps away on an axis
        out = step(env, td, one_hot(UP if t % 2 else DOWN, env))
        nxt = out["next"]
        assert not nxt["terminated"].any()
        assert nxt["elapsed_steps"].eq(t).all()
        if t < 25:
            assert not nxt["truncated"].any() and not nxt["done"].any()
        else:
            assert nxt["truncated"].all() and nxt["done"].all()
        td = env.step_mdp(out)


def test_max_steps_argument():
    env = AxesEnv(8, max_steps=3, seed=0)
    rollout = env.rollout(3, policy=lambda td: td.set("action", one_hot(UP, env)))
    assert rollout.shape == (8, 3)
    assert rollout["next", "truncated"][:, -1].all()
    assert not rollout["next", "done"][:, :-1].any()


@pytest.mark.parametrize("variant", ["easy", "hard"])
@pytest.mark.parametrize("batch_size", [(), (16,), (2, 3)])
def test_task_id_equals_goal_id_at_root_and_next(variant, batch_size):
    env = AxesEnv(batch_size, variant, "test", seed=3)
    assert env.observation_spec["task_id"].shape == torch.Size(batch_size)
    assert env.observation_spec["task_id"].dtype == torch.int64
    assert "task_id" not in env.state_spec.keys()  # an output: goal_id is the state
    td = env.reset()
    assert td["task_id"].dtype == torch.int64 and td["task_id"].shape == batch_size
    assert torch.equal(td["task_id"], td["goal_id"])
    assert (td["task_id"] >= 4).all()  # test goals
    torch.manual_seed(0)
    r = env.rollout(60, break_when_any_done=False)  # auto partial resets draw new goals
    for key in ("task_id", ("next", "task_id")):
        assert r[key].dtype == torch.int64 and r[key].shape == (*batch_size, 60)
    assert torch.equal(r["task_id"], r["goal_id"])
    assert torch.equal(r["next", "task_id"], r["next", "goal_id"])
    assert torch.equal(r["next", "task_id"], r["task_id"])  # a step keeps the task


# ----------------------------------------------------------------- reset sampling
@pytest.mark.parametrize("goals, ids", [("train", [0, 1, 2, 3]), ("test", [4, 5, 6, 7])])
def test_reset_start_grid_and_goal_sets(goals, ids):
    env = AxesEnv(4096, "easy", goals, seed=6)
    td = env.reset()
    s = env.step_size
    cells = td["position"] / s
    assert torch.equal(cells.round(), cells.round().clamp(-1, 1))
    assert torch.allclose(cells, cells.round(), atol=1e-6)
    flat = ((cells.round() + 1) * torch.tensor([3.0, 1.0])).sum(-1).long()
    counts = torch.bincount(flat, minlength=9)
    assert (counts > 4096 / 9 * 0.8).all(), counts  # all 9 cells, roughly uniform
    goal_counts = torch.bincount(td["goal_id"], minlength=8)
    assert goal_counts[[i for i in range(8) if i not in ids]].sum() == 0
    assert (goal_counts[ids] > 4096 / 4 * 0.85).all(), goal_counts
    assert td["elapsed_steps"].eq(0).all()
    assert not td["done"].any()


def test_partial_reset_only_resets_masked_envs():
    env = AxesEnv(16, "easy", seed=7)
    td = env.reset()
    for a in [RIGHT, RIGHT, UP]:
        td = env.step_mdp(step(env, td, one_hot(a, env)))
    before = td.clone()
    mask = torch.zeros(16, 1, dtype=torch.bool)
    mask[::3] = True
    td = env.reset(td.set("_reset", mask))
    m = mask.squeeze(-1)
    for key in ("position", "goal_id", "elapsed_steps", "observation"):
        assert torch.equal(td[key][~m], before[key][~m]), key
    assert td["elapsed_steps"][m].eq(0).all()
    assert before["elapsed_steps"][m].eq(3).all()
    assert (td["position"][m].abs() <= env.step_size + 1e-6).all()
    # the kept envs step on from where they were
    out = step(env, td, one_hot(LEFT, env))
    torch.testing.assert_close(out["next", "elapsed_steps"][~m], before["elapsed_steps"][~m] + 1)


def test_rollout_auto_resets_done_envs_only():
    env = AxesEnv(64, "hard", seed=8)
    torch.manual_seed(0)
    r = env.rollout(80, break_when_any_done=False)
    assert r.shape == (64, 80)
    done = r["next", "done"].squeeze(-1)[:, :-1]
    assert done.sum() >= 64 * 2  # every env finished at least 2 episodes
    pos, nxt_pos = r["position"][:, 1:], r["next", "position"][:, :-1]
    steps = r["elapsed_steps"][:, 1:].squeeze(-1)
    # done envs restart (elapsed 0, start grid); the others carry their state over
    assert steps[done].eq(0).all()
    assert (pos[done].abs() <= env.step_size + 1e-6).all()
    assert torch.equal(pos[~done], nxt_pos[~done])
    assert torch.equal(r["goal_id"][:, 1:][~done], r["goal_id"][:, :-1][~done])
    assert torch.equal(steps[~done], r["next", "elapsed_steps"][:, :-1].squeeze(-1)[~done])


def test_collector():
    from torchrl.collectors import Collector

    env = AxesEnv(8, "easy", seed=9)
    collector = Collector(env, None, frames_per_batch=8 * 30, total_frames=8 * 30)
    try:
        batch = next(iter(collector))
    finally:
        collector.shutdown()
    assert batch.shape == (8, 30)
    done = batch["next", "done"].squeeze(-1)[:, :-1]
    assert done.any()
    assert batch["elapsed_steps"][:, 1:].squeeze(-1)[done].eq(0).all()
    assert batch["next", "elapsed_steps"].max() <= 25


# ----------------------------------------------------------------------- seeding
def _scripted_rollout(env: AxesEnv, steps: int = 40) -> TensorDict:
    gen = torch.Generator().manual_seed(123)
    actions = torch.randint(0, 4, (steps, *env.batch_size), generator=gen)
    it = iter(actions)
    return env.rollout(
        steps,
        policy=lambda td: td.set("action", one_hot(next(it), env)),
        break_when_any_done=False,
    )


@pytest.mark.parametrize("random_region", [None, "x>0"])
def test_seeding(random_region):
    a = _scripted_rollout(AxesEnv(32, seed=11, random_region=random_region))
    b = _scripted_rollout(AxesEnv(32, seed=11, random_region=random_region))
    c = _scripted_rollout(AxesEnv(32, seed=12, random_region=random_region))
    assert (a == b).all()
    assert not torch.equal(a["position"], c["position"])
    assert not torch.equal(a["goal_id"], c["goal_id"])
    # set_seed re-seeds in place
    env = AxesEnv(32, seed=99, random_region=random_region)
    _scripted_rollout(env)
    env.set_seed(11)
    assert (_scripted_rollout(env) == a).all()


def test_env_seed_is_decorrelated_from_torch_seed():
    # same integer for torch.manual_seed and the env seed must not tie the random
    # actions to the sampled goals (which biases the random-policy score)
    env = AxesEnv(4096, "easy", "test", seed=0)
    torch.manual_seed(0)
    td = env.reset()
    actions = env.rand_action(td)["action"].float().argmax(-1)
    same = (actions == td["goal_id"] - 4).float().mean().item()
    assert same == pytest.approx(0.25, abs=0.03)


# ------------------------------------------------------------------- calibration
# exact mean reward per step of the default geometry (benchmarks/bench_axes_env.py
# --calibrate, probability mass propagated over the lattice), per goal set
EXACT_DEFAULT = {
    "random": {"train": -3.3671, "test": -3.4789},  # arena 2 R (no walls: -3.3773 / -3.4894)
    "eps-greedy": {"train": -1.1530, "test": -1.3433},  # epsilon = 0.1
    "optimal": {"train": -1.0654, "test": -1.2692},
}
PAPER_RANDOM = -3.43


def _action(env: AxesEnv, td: TensorDict, policy: str, epsilon: float = 0.1) -> TensorDict:
    if policy == "random":
        return env.rand_action(td)
    greedy = env.optimal_action(td)
    if policy == "eps-greedy":  # uniform random action with probability epsilon
        explore = torch.rand(env.batch_size) < epsilon
        rand = one_hot(torch.randint(0, 4, env.batch_size), env)
        greedy = torch.where(explore.unsqueeze(-1), rand, greedy)
    return td.set("action", greedy)


def _score(env: AxesEnv, policy: str, episodes_per_env: int = 1) -> float:
    """total reward / total steps over complete episodes."""
    total_r, total_n = 0.0, 0.0
    for _ in range(episodes_per_env):
        td = env.reset()
        alive = torch.ones(env.batch_size, dtype=torch.bool)
        for _ in range(env.max_steps):
            td = env.step(_action(env, td, policy))
            r = td["next", "reward"].squeeze(-1)
            total_r += r[alive].sum().item()
            total_n += alive.sum().item()
            alive &= ~td["next", "done"].squeeze(-1)
            td = env.step_mdp(td)
        assert not alive.any()
    return total_r / total_n


@pytest.mark.parametrize("variant", ["easy", "hard"])
@pytest.mark.parametrize("goals", ["train", "test"])
def test_random_policy_calibration(goals, variant):
    env = AxesEnv(4096, variant, goals, seed=21)
    torch.manual_seed(21)
    score = _score(env, "random", episodes_per_env=4)  # 16384 episodes, SE ~ 0.006
    # the paper's random score, on both goal sets (exact: -3.367 train, -3.479 test)
    assert score == pytest.approx(PAPER_RANDOM, abs=0.07)
    assert score == pytest.approx(EXACT_DEFAULT["random"][goals], abs=0.025)


@pytest.mark.parametrize("policy", ["eps-greedy", "optimal"])
@pytest.mark.parametrize("goals", ["train", "test"])
def test_greedy_policy_calibration(goals, policy):
    env = AxesEnv(4096, "easy", goals, seed=22)
    torch.manual_seed(22)
    score = _score(env, policy, episodes_per_env=2 if policy == "eps-greedy" else 1)
    assert score == pytest.approx(EXACT_DEFAULT[policy][goals], abs=0.02), (goals, score)


@pytest.mark.parametrize(
    "geometry, random_train, random_test",
    [
        # the former calibration, R = 7 steps: random on target, greedy too low
        (dict(goal_radius=3.164, step_size=0.452), -3.4191, -3.4477),
        # the paper-like R=3, s=0.5 geometry: random ~ -3.34 / -3.20, not -3.43
        (dict(goal_radius=3.0, step_size=0.5), -3.3436, -3.1978),
    ],
)
def test_calibration_depends_on_geometry(geometry, random_train, random_test):
    for goals, expected in (("train", random_train), ("test", random_test)):
        env = AxesEnv(4096, goals=goals, seed=23, **geometry)
        torch.manual_seed(23)
        assert _score(env, "random", 2) == pytest.approx(expected, abs=0.03), goals


def _load_bench():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_axes_env.py"
    if not path.exists():
        pytest.skip("benchmarks/bench_axes_env.py not available")
    spec = importlib.util.spec_from_file_location("bench_axes_env", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_exact_calibration_of_the_defaults():
    """The exact numbers of the docs on the open lattice (``arena_scale=None``)."""
    env = AxesEnv(arena_scale=None)
    unbounded = dict(EXACT_DEFAULT, random={"train": -3.3773, "test": -3.4894})
    for policy, by_goals in unbounded.items():
        for goals, ids in (("train", env.train_goal_ids), ("test", env.test_goal_ids)):
            scores = [axes_module.exact_score(env, policy, i) for i in ids.tolist()]
            # the 4 goals of a set are symmetric
            assert max(scores) - min(scores) < 1e-5, (policy, goals, scores)
            assert sum(scores) / 4 == pytest.approx(by_goals[goals], abs=1e-4), (policy, goals)
    # epsilon-greedy interpolates between the optimal (0) and random (1) policies
    for i in (0, 4):
        eps = [axes_module.exact_score(env, "eps-greedy", i, epsilon=e) for e in (1.0, 0.0)]
        assert eps[0] == pytest.approx(axes_module.exact_score(env, "random", i), abs=1e-9)
        assert eps[1] == pytest.approx(axes_module.exact_score(env, "optimal", i), abs=1e-9)


@pytest.mark.parametrize(
    "scale, exact_train, exact_test", [("none", -3.3773, -3.4894), ("2", -3.3671, -3.4789)]
)
def test_bench_calibrate_prints_the_library_exact_score(capsys, scale, exact_train, exact_test):
    """``bench_axes_env.py --calibrate`` reports ``axes.exact_score`` (with the walls)."""
    import argparse

    bench = _load_bench()
    args = argparse.Namespace(
        goal_radius=None,
        step_size=None,
        test_goal_coord=None,
        arena_scale=scale,
        calib_batch=256,
        seed=0,
        epsilon=0.1,
    )
    bench.calibrate(args)
    rows = [line.split() for line in capsys.readouterr().out.splitlines()[2:]]
    exact = {(r[0], r[1], r[2]): float(r[-1]) for r in rows}
    assert len(exact) == 3 * 2 * 2  # policies x goal sets x variants
    for variant in ("easy", "hard"):
        assert exact[("random", "train", variant)] == pytest.approx(exact_train, abs=1e-4)
        assert exact[("random", "test", variant)] == pytest.approx(exact_test, abs=1e-4)
        assert exact[("eps0.1-greedy", "train", variant)] == pytest.approx(-1.1530, abs=1e-4)
        assert exact[("optimal", "test", variant)] == pytest.approx(-1.2692, abs=1e-4)


# ---------------------------------------------------------------- arena (walls)
# exact mean reward per step (axes.exact_score) by arena_scale: random train / test,
# eps=0.1-greedy train / test
EXACT_ARENA = {
    None: (-3.3773, -3.4894, -1.1530, -1.3433),
    2.0: (-3.3671, -3.4789, -1.1530, -1.3433),
    1.75: (-3.3520, -3.4636, -1.1530, -1.3433),
    1.5: (-3.3201, -3.4316, -1.1530, -1.3433),
    1.25: (-3.2605, -3.3726, -1.1529, -1.3433),
}


@pytest.mark.parametrize("scale", list(EXACT_ARENA))
def test_exact_score_by_arena(scale):
    rows = [
        axes_module.exact_score(AxesEnv(goals=g, arena_scale=scale), p)
        for p in ("random", "eps-greedy")
        for g in ("train", "test")
    ]
    assert rows == pytest.approx(list(EXACT_ARENA[scale]), abs=1e-4)
    # the default keeps the random policy within 0.1 of the paper's -3.43 on both sets
    if scale in (None, AxesEnv.DEFAULT_ARENA_SCALE, 1.75):
        assert all(abs(r - PAPER_RANDOM) < 0.1 for r in rows[:2])
    if scale in (1.5, 1.25):  # too small a box moves the random policy too far
        assert abs(rows[0] - PAPER_RANDOM) > 0.1


@pytest.mark.parametrize("goals", ["train", "test"])
def test_monte_carlo_matches_exact_score_in_the_arena(goals):
    env = AxesEnv(4096, "easy", goals, arena_scale=1.25, seed=24)  # walls matter here
    torch.manual_seed(24)
    mc = _score(env, "random", episodes_per_env=4)
    assert mc == pytest.approx(axes_module.exact_score(env, "random"), abs=0.02)
    assert mc > axes_module.exact_score(AxesEnv(goals=goals, arena_scale=None), "random") + 0.08


def test_default_arena_and_random_rollouts_stay_inside():
    env = AxesEnv(512, "hard", seed=25)
    assert env.arena_scale == 2.0
    assert env.arena_half_width == pytest.approx(2 * env.goal_radius)  # 8 steps
    torch.manual_seed(25)
    r = env.rollout(200, break_when_any_done=False)
    h = env.arena_half_width
    assert r["next", "position"].abs().max() <= h + 1e-5
    assert (r["next", "position"].abs() > h - 1e-5).any()  # the walls are reached
    cells = r["next", "position"] / env.step_size
    assert torch.allclose(cells, cells.round(), atol=1e-5)  # still on the lattice


def test_move_into_the_wall_stays_at_the_wall():
    env = AxesEnv(1, "hard", arena_scale=1.25, seed=26)  # walls at +-5 steps
    s = env.step_size
    td = env.reset(goal_id=1)  # goal (0, 4 steps)
    td["position"] = torch.tensor([[0.0, 0.0]])
    for _ in range(12):  # 12 moves right: the agent stops at x = 5 steps
        td = env.step_mdp(step(env, td, one_hot(RIGHT, env)))
    assert td["position"][0].tolist() == pytest.approx([5 * s, 0.0])
    assert td["elapsed_steps"].item() == 12  # the blocked moves still count
    out = step(env, td, one_hot(RIGHT, env))
    assert torch.equal(out["next", "position"], td["position"])
    # the reward is the distance from the wall cell (5, 0) to the goal (0, 4)
    assert out["next", "reward"].item() == pytest.approx(-s * math.hypot(5, 4), abs=1e-5)
    out = step(env, td, one_hot(UP, env))  # along the wall: moves
    assert out["next", "position"][0].tolist() == pytest.approx([5 * s, s])
    # unbounded: the same moves go on
    free = AxesEnv(1, "hard", arena_scale=None, seed=26)
    td = free.reset(goal_id=1)
    for _ in range(12):
        td = free.step_mdp(step(free, td, one_hot(RIGHT, free)))
    assert td["position"][0, 0].item() > 10 * s


def test_pinning_to_the_wall_does_not_pay():
    """Standing at the wall cell nearest any goal scores below random-level play."""
    for goals in ("train", "test"):
        env = AxesEnv(goals=goals)
        h = round(env.arena_half_width / env.step_size)
        gx = env.goal_positions[env._goal_set, 0].abs().max().item() / env.step_size
        per_step = -(h - round(gx)) * env.step_size  # best standing-still score at a wall
        assert per_step < axes_module.exact_score(env, "eps-greedy") - 1.0


# -------------------------------------------------------------- paper observation
def test_paper_observation_is_the_eight_distances():
    env = AxesEnv(64, "easy", observation="paper", seed=27)
    assert env.observation_spec["observation"].shape == (64, 8)
    ctx = AxesEnv(64, "easy", observation="contextual", seed=27)
    td, tc = env.reset(), ctx.reset()
    assert torch.equal(td["position"], tc["position"])  # same seed: same states
    assert td["observation"].shape == (64, 8)
    torch.testing.assert_close(td["observation"], tc["observation"][:, :8])
    dist = (td["position"].unsqueeze(-2) - env.goal_positions).norm(dim=-1)
    torch.testing.assert_close(td["observation"], dist)
    out = env.rand_step(td)
    active = out["next", "observation"].gather(-1, out["task_id"].unsqueeze(-1))
    torch.testing.assert_close(out["next", "reward"], -active)
    check_env_specs(env)


def test_hard_observation_is_the_same_for_both_layouts():
    a = AxesEnv(32, "hard", observation="paper", seed=28).reset()
    b = AxesEnv(32, "hard", observation="contextual", seed=28).reset()
    assert a["observation"].shape == (32, 4)
    assert torch.equal(a["observation"], b["observation"])
    assert AxesEnv().observation == "contextual"  # the default (docs/envs/axes.md)


# ------------------------------------------------------------ bad step / reset input
@pytest.mark.parametrize(
    "action",
    [[1, 1, 0, 0], [0, 0, 0, 0], [2, 0, 0, 0], [0.5, 0.5, 0.0, 0.0], [1, 0, 0, -1]],
)
def test_non_one_hot_action_raises(action):
    env = AxesEnv(3, "easy", seed=29)
    td = env.reset()
    a = torch.tensor([[0, 0, 0, 1], [0, 0, 0, 1], action])
    with pytest.raises(ValueError, match=r"action must be one-hot .*batch element 2"):
        step(env, td, a)
    for dtype in (torch.bool, torch.int64, torch.float32):  # valid one-hots of any dtype
        step(env, td, one_hot(RIGHT, env).to(dtype))


def test_reset_goal_id():
    env = AxesEnv(4, "easy", seed=30)
    td = env.reset(goal_id=6)  # a test goal on a train env
    assert td["goal_id"].tolist() == [6] * 4 and td["task_id"].tolist() == [6] * 4
    td = env.reset(goal_id=torch.tensor([0, 3, 4, 7]))
    assert td["goal_id"].tolist() == [0, 3, 4, 7]
    assert td["observation"][:, 8].tolist() == pytest.approx(
        (td["position"] - env.goal_positions[td["goal_id"]]).norm(dim=-1).tolist()
    )
    for bad in (99, -1, 8, 1.5, torch.tensor([0.0, 1.0, 2.0, 3.0]), torch.tensor([0, 1, 2])):
        with pytest.raises(ValueError, match=r"goal_id must be .* values in 0\.\.7"):
            env.reset(goal_id=bad)
    with pytest.raises(TypeError, match="unexpected keyword.*goal_id"):
        env.reset(goal=3)


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a CPU-only torch build")
def test_unavailable_device_raises_value_error():
    with pytest.raises(ValueError, match=r"device must be .* \['cpu'\], got 'cuda'"):
        AxesEnv(device="cuda")
    with pytest.raises(ValueError, match="device must be"):
        AxesEnv(device="nonsense")


# ---------------------------------------------------------------- half-random
def _mismatch_by_region(env: AxesEnv, steps: int = 60):
    torch.manual_seed(31)
    r = env.rollout(steps, break_when_any_done=False)
    idx = r["action"].float().argmax(-1)
    intended = env.action_displacements[idx]
    moved = r["next", "position"] - r["position"]
    mismatch = ~torch.isclose(moved, intended, atol=1e-4).all(-1)
    x = r["position"][..., 0]
    # a chosen move into the arena's wall does not move the agent: leave those out
    target = (r["position"] + intended).abs().amax(-1)
    free = target < env.arena_half_width + 1e-4
    assert free.float().mean() > 0.95
    return mismatch[free], x[free]


@pytest.mark.parametrize("prob", [0.0, 0.5, 1.0])
def test_half_random_region(prob):
    env = AxesEnv(2048, "hard", random_region="x>0", random_prob=prob, seed=30)
    mismatch, x = _mismatch_by_region(env)
    pos_region = x > 1e-6
    assert pos_region.sum() > 10_000 and (~pos_region).sum() > 10_000
    assert not mismatch[~pos_region].any()  # x <= 0: always the chosen move
    freq = mismatch[pos_region].float().mean().item()
    assert freq == pytest.approx(prob * 3 / 4, abs=0.015)


def test_deterministic_by_default():
    env = AxesEnv(2048, "hard", seed=32)
    mismatch, x = _mismatch_by_region(env, steps=30)
    assert (x > 0).sum() > 10_000
    assert not mismatch.any()


# ------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(variant="medium"), "variant"),
        (dict(variant=None), "variant"),
        (dict(goals="val"), "goals"),
        (dict(batch_size=-1), "batch_size"),
        (dict(batch_size=0), "batch_size"),
        (dict(batch_size=(2, 0)), "batch_size"),
        (dict(batch_size=2.5), "batch_size"),
        (dict(batch_size=True), "batch_size"),
        (dict(batch_size="4"), "batch_size"),
        (dict(observation="foo"), "observation"),
        (dict(observation=None), "observation"),
        (dict(arena_scale=0), "arena_scale"),
        (dict(arena_scale=-2.0), "arena_scale"),
        (dict(arena_scale=0.5), "arena_scale"),  # does not contain the goals
        (dict(arena_scale=1.1), "arena_scale"),  # 4.4 steps: off the lattice
        (dict(arena_scale=float("nan")), "arena_scale"),
        (dict(arena_scale="2"), "arena_scale"),
        (dict(arena_scale=True), "arena_scale"),
        (dict(test_goal_coord=6 * 0.66, arena_scale=1.25), "arena_scale"),  # c = 6 > 5
        (dict(goal_radius=-1.0), "goal_radius"),
        (dict(goal_radius=3.0), "goal_radius"),  # 4.55 steps of 0.66
        (dict(goal_radius=3.164), "goal_radius"),  # the former default: 4.79 steps
        (dict(goal_radius=0.66), "goal_radius"),  # 1 step, < 2 steps
        (dict(goal_radius=float("nan")), "goal_radius"),
        (dict(goal_radius="3"), "goal_radius"),
        (dict(step_size=0.0), "step_size"),
        (dict(step_size=-0.5), "step_size"),
        (dict(step_size=float("inf")), "step_size"),
        (dict(step_size=None), "step_size"),
        (dict(test_goal_coord=2.0), "test_goal_coord"),  # 3.03 steps of 0.66
        (dict(test_goal_coord=2.26), "test_goal_coord"),  # the former default: 3.42 steps
        (dict(test_goal_coord=0.66), "test_goal_coord"),  # 1 step, < 2 steps
        (dict(test_goal_coord=0.0), "test_goal_coord"),
        (dict(max_steps=0), "max_steps"),
        (dict(max_steps=2.5), "max_steps"),
        (dict(max_steps=True), "max_steps"),
        (dict(seed=-1), "seed"),
        (dict(seed=1.5), "seed"),
        (dict(seed="0"), "seed"),
        (dict(random_region="x<0"), "random_region"),
        (dict(random_region="x>0 "), "random_region"),
        (dict(random_prob=1.5), "random_prob"),
        (dict(random_prob=-0.1), "random_prob"),
        (dict(random_prob=float("nan")), "random_prob"),
        (dict(random_prob="0.5"), "random_prob"),
        (dict(device="not-a-device"), "device"),
    ],
)
def test_bad_arguments_raise(kwargs, field):
    with pytest.raises(ValueError, match=rf"^{field}\b"):
        AxesEnv(**kwargs)


MULTIPLE = "must be a whole multiple of step_size="
AT_LEAST = r"must be at least 2 \* step_size=1\.32 "


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(goal_radius=3.164), rf"goal_radius {MULTIPLE}0\.66 .*\(4\.79394 steps\)"),
        (dict(goal_radius=0.66), rf"goal_radius {AT_LEAST}"),
        (dict(goal_radius=0.452), rf"goal_radius {MULTIPLE}0\.66 "),
        (dict(test_goal_coord=2.26), rf"test_goal_coord {MULTIPLE}0\.66 .*\(3\.42424 steps\)"),
        (dict(test_goal_coord=0.66), rf"test_goal_coord {AT_LEAST}"),
        (dict(goal_radius=3.0, step_size=0.452), rf"goal_radius {MULTIPLE}0\.452 "),
        # a step size alone: the default goal_radius=2.64 is not on its lattice
        (dict(step_size=0.5), rf"goal_radius {MULTIPLE}0\.5 .*got 2\.64 "),
    ],
)
def test_lattice_error_messages(kwargs, message):
    with pytest.raises(ValueError, match=message):
        AxesEnv(**kwargs)


def test_lattice_multiples_of_the_default_step_are_accepted():
    # the documented defaults, written out
    env = AxesEnv(goal_radius=2.64, test_goal_coord=1.98)
    assert (env.goal_radius, env.test_goal_coord) == pytest.approx((2.64, 1.98))
    AxesEnv(goal_radius=2 * 0.66, test_goal_coord=2 * 0.66)  # smallest lattice
    AxesEnv(goal_radius=10 * 0.66, test_goal_coord=7 * 0.66)


def test_error_message_lists_allowed_values():
    with pytest.raises(ValueError) as err:
        AxesEnv(variant="medium")
    assert str(err.value) == "variant must be one of ('easy', 'hard'), got 'medium'"
    with pytest.raises(ValueError, match=r"goals must be one of \('train', 'test'\)"):
        AxesEnv(goals="val")
    with pytest.raises(ValueError, match=r"random_region must be one of \(None, 'x>0'\)"):
        AxesEnv(random_region="x<0")


def test_valid_edge_arguments():
    AxesEnv(random_prob=0, random_region="x>0")
    AxesEnv(random_prob=1, random_region="x>0")
    AxesEnv(max_steps=1, seed=0, device="cpu")
    AxesEnv(goal_radius=1.0, step_size=0.5, test_goal_coord=1.0)
