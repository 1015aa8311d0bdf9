"""ReacherEnv: specs, goals, termination/truncation, observations, resets, seeding, physics, rendering."""

from __future__ import annotations

import importlib
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; only effective before mujoco loads

import pytest

pytest.importorskip("metaworld", reason="needs the reacher extra")
pytest.importorskip("mujoco", reason="needs the reacher extra")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torchrl.envs import EnvBase  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from torchrl_sosf.envs.reacher import (  # noqa: E402
    ACTIONS,
    GOAL_POSITIONS,
    TEST_GOAL_IDS,
    TRAIN_GOAL_IDS,
    ReacherEnv,
)

N_ACT = 9
NOOP = 8


def onehot(idx, batch=()):
    a = torch.zeros(*batch, N_ACT, dtype=torch.int64)
    a[..., idx] = 1
    return a


def step(env, td, action):
    td["action"] = action
    out = env.step(td)
    return out, out["next"].clone()


# ----------------------------------------------------------------------------- specs, tables


@pytest.mark.parametrize("batch_size", [(), (4,)])
@pytest.mark.parametrize("variant", ["easy", "hard"])
def test_check_env_specs(batch_size, variant):
    env = ReacherEnv(batch_size, variant, seed=0)
    check_env_specs(env, seed=0)
    obs_dim = 13 if variant == "easy" else 6
    assert env.observation_spec["observation"].shape == (*batch_size, obs_dim)
    assert env.observation_spec["observation"].dtype == torch.float32
    assert env.observation_spec["position"].shape == (*batch_size, 3)
    assert env.observation_spec["goal_id"].shape == batch_size
    assert env.action_spec.shape == (*batch_size, N_ACT)
    assert env.reward_spec.shape == (*batch_size, 1)
    assert set(env.full_done_spec.keys()) == {"done", "terminated", "truncated"}


def test_check_env_specs_full_metaworld_step():
    check_env_specs(ReacherEnv((2,), "hard", lean_step=False, seed=0), seed=0)


def test_lazy_package_import():
    from torchrl_sosf.envs import ReacherEnv as Lazy

    assert Lazy is ReacherEnv


def test_goal_table():
    g = ReacherEnv.goal_positions
    assert g.shape == (8, 3) and g.dtype == torch.float32
    np.testing.assert_allclose(g.numpy(), GOAL_POSITIONS, atol=1e-6)
    assert ReacherEnv.train_goal_ids == TRAIN_GOAL_IDS == (0, 1, 2, 3)
    assert ReacherEnv.test_goal_ids == TEST_GOAL_IDS == (4, 5, 6, 7)
    assert sorted(TRAIN_GOAL_IDS + TEST_GOAL_IDS) == list(range(8))
    # the 8 corners of one box, split into its two interleaved tetrahedra
    assert len({tuple(p) for p in GOAL_POSITIONS.round(6)}) == 8
    lows, highs = GOAL_POSITIONS.min(0), GOAL_POSITIONS.max(0)
    parity = (np.isclose(GOAL_POSITIONS, highs)).sum(1) % 2
    assert set(parity[list(TRAIN_GOAL_IDS)]) == {0} and set(parity[list(TEST_GOAL_IDS)]) == {1}
    for ids in (TRAIN_GOAL_IDS, TEST_GOAL_IDS):  # any two goals of a set differ in 2 coordinates
        p = GOAL_POSITIONS[list(ids)]
        n_diff = (~np.isclose(p[:, None], p[None])).sum(-1)[np.triu_indices(4, 1)]
        assert (n_diff == 2).all()
    assert (lows >= [-0.3, 0.4, 0.05]).all() and (highs <= [0.3, 0.8, 0.5]).all()


def test_action_table():
    assert len(ACTIONS) == len(ReacherEnv.ACTIONS) == ReacherEnv.NUM_ACTIONS == N_ACT
    vecs = np.array([v for _, v in ACTIONS])
    expected = np.zeros((9, 4))
    for dim in range(4):
        expected[2 * dim, dim], expected[2 * dim + 1, dim] = 1.0, -1.0
    np.testing.assert_array_equal(vecs, expected)
    assert ACTIONS[NOOP][0] == "noop"


def test_actions_move_the_hand():
    env = ReacherEnv((9,), "hard", seed=0)
    td = env.reset()
    p0 = td["position"].clone()
    for _ in range(10):
        td, nxt = step(env, td, torch.eye(N_ACT, dtype=torch.int64))
        td = nxt
    delta = (td["position"] - p0).numpy()
    for a in range(6):  # +-x, +-y, +-z: the mocap target moves 1 cm/step, the hand lags behind
        axis, sign = a // 2, (1 if a % 2 == 0 else -1)
        assert 0.05 < sign * delta[a, axis] < 0.101, (a, delta[a])
        assert np.abs(np.delete(delta[a], axis)).max() < 0.02, (a, delta[a])
    for a in (6, 7, 8):  # gripper and no-op: the hand stays (nearly) put
        assert np.abs(delta[a]).max() < 0.01, (a, delta[a])


# ----------------------------------------------------------------------------- goals, episodes


def greedy_episode(env, td, max_steps=150):
    """Runs the scripted greedy policy; returns the first step at which each element was done."""
    first_done = torch.full(env.batch_size, -1, dtype=torch.int64)
    last = [None] * env.batch_size.numel()
    for t in range(1, max_steps + 1):
        td, nxt = step(env, td, env.greedy_action())
        done = nxt["done"].squeeze(-1)
        for i in torch.nonzero(done & (first_done < 0)).flatten().tolist():
            first_done[i] = t
            last[i] = nxt[i]
        if (first_done >= 0).all():
            break
        td = nxt
    return first_done, last


def test_greedy_policy_reaches_every_goal():
    env = ReacherEnv((8,), "hard", "train", seed=0)
    td = env.reset(goal_id=torch.arange(8))
    assert td["goal_id"].tolist() == list(range(8))
    first_done, last = greedy_episode(env, td)
    assert (first_done <= 45).all(), first_done
    assert (first_done > 0).all(), first_done
    for i, nxt in enumerate(last):
        assert nxt["terminated"].item() and not nxt["truncated"].item(), i
        dist = (nxt["position"] - GOAL_POSITIONS[i].astype(np.float32)).norm()
        assert dist <= 0.07
        assert nxt["reward"].item() == pytest.approx(-dist.item(), abs=1e-6)


def test_greedy_action_from_tensordict_matches_state():
    env = ReacherEnv((8,), "easy", seed=0)
    td = env.reset(goal_id=torch.arange(8))
    assert torch.equal(env.greedy_action(td), env.greedy_action())
    policy = lambda td: td.set("action", env.greedy_action(td))  # noqa: E731
    out = env.rollout(45, policy, auto_reset=False, tensordict=td, break_when_any_done=False)
    assert out["next", "terminated"].any(-2).all()  # every goal reached within 45 steps


def test_terminates_exactly_when_within_tolerance():
    for tol in (0.07, 0.15):
        env = ReacherEnv((), "easy", goal_tolerance=tol, seed=0)
        td = env.reset(goal_id=3)
        dists = []
        for t in range(150):
            td, nxt = step(env, td, env.greedy_action())
            dists.append(-nxt["reward"].item())
            if nxt["done"].item():
                break
            td = nxt
        assert nxt["terminated"].item() and not nxt["truncated"].item()
        assert dists[-1] <= tol < min(dists[:-1])


def test_truncates_at_max_steps():
    env = ReacherEnv((2,), "easy", seed=0)
    td = env.reset()
    for t in range(1, 151):
        td, nxt = step(env, td, onehot(NOOP, (2,)))
        assert not nxt["terminated"].any()
        assert nxt["truncated"].all() == (t == 150) and nxt["done"].all() == (t == 150), t
        td = nxt
    env = ReacherEnv((), "easy", max_steps=7, seed=0)
    out = env.rollout(100, lambda td: td.set("action", onehot(NOOP)))
    assert out.shape == (7,) and out["next", "truncated"][-1].item()


# ----------------------------------------------------------------------------- observations


@pytest.mark.parametrize("variant", ["easy", "hard"])
def test_observations_and_reward(variant):
    env = ReacherEnv((3,), variant, "test", seed=1)
    td = env.reset()
    np.testing.assert_allclose(td["position"].numpy(), np.tile([0.0, 0.6, 0.2], (3, 1)), atol=0.01)
    goals = torch.as_tensor(GOAL_POSITIONS, dtype=torch.float32)
    gen = torch.Generator().manual_seed(0)
    for _ in range(40):
        a = torch.nn.functional.one_hot(torch.randint(9, (3,), generator=gen), 9)
        td, nxt = step(env, td, a)
        pos, gid = nxt["position"], nxt["goal_id"]
        assert set(gid.tolist()) <= set(TEST_GOAL_IDS)
        if variant == "easy":
            dists = (pos[:, None, :] - goals[None]).norm(dim=-1)
            active = dists.gather(-1, gid[:, None])
            slot = torch.nn.functional.one_hot(gid % 4, 4).float()
            expected = torch.cat([dists, active, slot], -1)
        else:
            expected = torch.cat([pos, goals[gid]], -1)
        torch.testing.assert_close(nxt["observation"], expected, atol=1e-5, rtol=0)
        torch.testing.assert_close(
            nxt["reward"], -(pos - goals[gid]).norm(dim=-1, keepdim=True), atol=1e-5, rtol=0
        )
        td = nxt


# ----------------------------------------------------------------------------- resets, seeding


def test_partial_reset_mask():
    env = ReacherEnv((3,), "hard", seed=0, max_steps=1000)
    td = env.reset()
    for _ in range(20):
        _, td = step(env, td, onehot(0, (3,)))  # +x
    moved = td["position"].clone()
    assert (moved[:, 0] > 0.1).all() and (env.step_counts == 20).all()
    td["_reset"] = torch.tensor([[True], [False], [True]])
    out = env.reset(td)
    init = torch.tensor([0.0, 0.6, 0.2])
    assert (out["position"][[0, 2]] - init).abs().max() < 0.01
    torch.testing.assert_close(out["position"][1], moved[1])
    assert env.step_counts.tolist() == [0, 20, 0]
    # the next step continues element 1 from where it was
    _, nxt = step(env, out, onehot(0, (3,)))
    assert nxt["position"][1, 0] > moved[1, 0] and (nxt["position"][[0, 2], 0] < 0.03).all()


def test_step_and_maybe_reset_resets_only_done_elements():
    env = ReacherEnv((2,), "hard", seed=0, max_steps=150)
    td = env.reset(goal_id=torch.tensor([0, 1]))
    init = td["position"][0].clone()
    seen_reset = False
    for _ in range(60):
        greedy = env.greedy_action()
        td["action"] = torch.stack([greedy[0], onehot(NOOP)])  # element 1 idles
        out, td = env.step_and_maybe_reset(td)
        if out["next", "done"][0].item():
            assert out["next", "terminated"][0].item() and not out["next", "done"][1].item()
            torch.testing.assert_close(td["position"][0], init)  # element 0 restarted ...
            assert env.step_counts[0].item() == 0 and env.step_counts[1].item() > 0  # ... alone
            seen_reset = True
            break
    assert seen_reset


def test_collector_auto_resets():
    from torchrl.collectors import Collector

    env = ReacherEnv((2,), "easy", seed=0, max_steps=10)
    torch.manual_seed(0)
    coll = Collector(env, None, frames_per_batch=50, total_frames=50)
    data = next(iter(coll))
    coll.shutdown()
    done = data["next", "done"].squeeze(-1)  # [2, 25]
    assert done.sum() == 4  # truncated at steps 10 and 20 in both elements
    init = data["position"][0, 0]
    for i, t in torch.nonzero(done[:, :-1]).tolist():
        torch.testing.assert_close(data["position"][i, t + 1], init)


def test_goal_sampling_uses_the_chosen_set_uniformly():
    for goals, ids in (("train", TRAIN_GOAL_IDS), ("test", TEST_GOAL_IDS)):
        env = ReacherEnv((50,), "easy", goals, seed=0)
        seen = torch.cat([env.reset()["goal_id"] for _ in range(8)])
        counts = torch.bincount(seen, minlength=8)
        assert set(torch.nonzero(counts).flatten().tolist()) == set(ids)
        assert counts[list(ids)].min() > 60  # 400 draws, 100 expected per goal


def rollout_goals_and_positions(env, n_resets=5, steps=20, torch_seed=0):
    torch.manual_seed(torch_seed)
    goals, positions = [], []
    for _ in range(n_resets):
        td = env.reset()
        goals.append(td["goal_id"].clone())
        out = env.rollout(steps, auto_reset=False, tensordict=td)
        positions.append(out["next", "position"])
    return torch.stack(goals), torch.stack(positions)


def test_seeding_is_reproducible():
    g1, p1 = rollout_goals_and_positions(ReacherEnv((4,), "easy", seed=123))
    g2, p2 = rollout_goals_and_positions(ReacherEnv((4,), "easy", seed=123))
    assert torch.equal(g1, g2) and torch.equal(p1, p2)
    g3, _ = rollout_goals_and_positions(ReacherEnv((4,), "easy", seed=124))
    assert not torch.equal(g1, g3)
    env = ReacherEnv((4,), "easy", seed=5)
    env.set_seed(123)
    g4, p4 = rollout_goals_and_positions(env)
    assert torch.equal(g1, g4) and torch.equal(p1, p4)
    # per-element generators: element i's goals do not depend on the batch size
    g5, _ = rollout_goals_and_positions(ReacherEnv((2,), "easy", seed=123))
    assert torch.equal(g5, g1[:, :2])


def test_default_seed_follows_torch_seed():
    torch.manual_seed(7)
    a = torch.stack([ReacherEnv((4,), seed=None).reset()["goal_id"] for _ in range(2)])
    torch.manual_seed(7)
    b = torch.stack([ReacherEnv((4,), seed=None).reset()["goal_id"] for _ in range(2)])
    assert torch.equal(a, b)


# ----------------------------------------------------------------------------- physics


def raw_metaworld_reach(goal):
    """An untouched SawyerReachEnvV3 with a fixed goal, set through its own task vector."""
    from metaworld.envs.sawyer_reach_v3 import SawyerReachEnvV3

    env = SawyerReachEnvV3()
    env._last_rand_vec = np.concatenate([[0.0, 0.95, 0.02], goal])  # puck far from the goal
    env._freeze_rand_vec = True
    env._set_task_called = True
    env.max_path_length = 10_000
    return env


def test_lean_step_matches_metaworld_step():
    n_steps = 100
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 9, size=(2, n_steps))  # two episodes: also checks the reset
    vecs = np.array([v for _, v in ACTIONS])
    raw = raw_metaworld_reach(GOAL_POSITIONS[5])
    lean = ReacherEnv((), "hard", lean_step=True, seed=0)
    full = ReacherEnv((), "hard", lean_step=False, seed=0)
    for ep in range(2):
        obs, _ = raw.reset()
        ref = [obs[:3].copy()]
        for a in actions[ep]:
            obs, *_ = raw.step(vecs[a])
            ref.append(obs[:3].copy())
        ref = np.array(ref)
        assert np.linalg.norm(ref[-1] - ref[0]) > 0.02  # the hand did move
        for env in (lean, full):
            td = env.reset(goal_id=5)
            got = [td["position"].numpy().astype(np.float64)]
            for a in actions[ep]:
                td, nxt = step(env, td, onehot(int(a)))
                got.append(nxt["position"].numpy().astype(np.float64))
                td = nxt
            err = np.abs(np.array(got) - ref).max()
            assert err < 1e-3, (env.lean_step, ep, err)  # in practice ~1e-7 (float32 output)
    assert np.abs(lean._pos - full._pos).max() < 1e-9  # float64 state: equal up to round-off


def test_fast_proc_data_is_noop():
    """ReacherEnv skips EnvBase's output post-processing: it must have nothing to do."""
    for bs in ((), (3,)):
        env = ReacherEnv(bs, "easy", seed=0)
        outs = [env._reset(None)]
        td = outs[0].clone()
        td["action"] = env.action_spec.rand()
        outs.append(env._step(td))
        for out in outs:
            ref = out.clone()
            EnvBase._complete_done(env.full_done_spec, ref)
            assert set(ref.keys()) == set(out.keys())
            assert (ref == out).all()
        assert EnvBase._step_proc_data(env, outs[1].clone())["reward"].shape == (*bs, 1)


# ----------------------------------------------------------------------------- arguments


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(variant="medium"), "variant"),
        (dict(goals="val"), "goals"),
        (dict(goals=1), "goals"),
        (dict(max_steps=0), "max_steps"),
        (dict(max_steps=1.5), "max_steps"),
        (dict(goal_tolerance=-0.1), "goal_tolerance"),
        (dict(goal_tolerance=float("nan")), "goal_tolerance"),
        (dict(batch_size=(0,)), "batch_size"),
        (dict(batch_size="four"), "batch_size"),
        (dict(lean_step="yes"), "lean_step"),
        (dict(seed="a"), "seed"),
    ],
)
def test_bad_arguments_raise(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ReacherEnv(**kwargs)


def test_bad_argument_messages_list_allowed_values():
    with pytest.raises(
        ValueError, match=r"variant must be one of \('easy', 'hard'\), got 'medium'"
    ):
        ReacherEnv(variant="medium")
    with pytest.raises(ValueError, match=r"goals must be one of \('train', 'test'\), got 'all'"):
        ReacherEnv(goals="all")


def test_bad_reset_and_step_inputs_raise():
    env = ReacherEnv((2,), seed=0)
    with pytest.raises(ValueError, match="goal_id"):
        env.reset(goal_id=8)
    with pytest.raises(ValueError, match="goal_id"):
        env.reset(goal_id=torch.tensor([0.5, 1.0]))
    td = env.reset()
    td["action"] = torch.zeros(2, 9, dtype=torch.int64)
    with pytest.raises(ValueError, match="one-hot"):
        env.step(td)


def test_missing_extra_gives_clear_import_error(monkeypatch):
    monkeypatch.delitem(sys.modules, "torchrl_sosf.envs.reacher")
    for name in ("metaworld", "metaworld.envs", "metaworld.envs.sawyer_reach_v3"):
        monkeypatch.setitem(sys.modules, name, None)
    with pytest.raises(ImportError, match=r"pip install 'torchrl-sosf\[reacher\]'"):
        importlib.import_module("torchrl_sosf.envs.reacher")


# ----------------------------------------------------------------------------- rendering


def test_render_shows_train_and_test_goals():
    env = ReacherEnv((2,), "hard", seed=0)
    env.reset()
    try:
        img = env.render(1, width=160, height=120)
    except RuntimeError as err:  # no usable GL backend on this machine
        pytest.skip(f"rendering unavailable: {err}")
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8
    r, g, b = (img[..., c].astype(int) for c in range(3))
    assert ((g > 150) & (r < 100) & (b < 100)).sum() > 20  # green (train) balls
    plain = env.render(1, width=160, height=120, show_goals=False)
    pr, pg, pb = (plain[..., c].astype(int) for c in range(3))
    assert ((pg > 150) & (pr < 100) & (pb < 100)).sum() == 0
    assert ((r > 150) & (g < 60) & (b < 60)).sum() > (
        (pr > 150) & (pg < 60) & (pb < 60)
    ).sum()  # red balls
    named = env.render(1, width=160, height=120, camera="corner")
    assert named.shape == (120, 160, 3)
    with pytest.raises(ValueError, match="camera"):
        env.render(camera="nope")


# ----------------------------------------------------------------------------- learnability options


def _run(env, actions, goal_id=1):
    td = env.reset(goal_id=goal_id)
    pos, obs = [], []
    for a in actions:
        td, nxt = step(env, td, onehot(int(a), env.batch_size))
        pos.append(nxt["position"].numpy().astype(np.float64))
        obs.append(nxt["observation"].numpy().astype(np.float64))
        td = nxt
    return np.array(pos), np.array(obs), nxt


@pytest.mark.parametrize("lean_step", [True, False])
def test_action_repeat_is_repeated_steps(lean_step):
    """One step of action_repeat=3 is three steps of the paper-literal env, observed once."""
    actions = np.random.default_rng(1).integers(0, 9, size=12)
    ref, _, _ = _run(ReacherEnv((), "hard", lean_step=lean_step, seed=0), np.repeat(actions, 3))
    env = ReacherEnv((), "hard", action_repeat=3, lean_step=lean_step, seed=0)
    got, _, nxt = _run(env, actions)
    np.testing.assert_allclose(got, ref[2::3], atol=1e-6)
    assert np.linalg.norm(got[-1] - got[0]) > 0.02
    assert int(env.step_counts) == 12  # max_steps counts env steps, not Metaworld steps
    # reward is -distance at the state after the last repeat
    goal = GOAL_POSITIONS[1]
    assert float(nxt["reward"]) == pytest.approx(-np.linalg.norm(got[-1] - goal), abs=1e-6)


def test_action_repeat_truncates_after_max_steps_env_steps():
    env = ReacherEnv((), "hard", action_repeat=2, max_steps=5, seed=0)
    td = env.reset()
    for t in range(5):
        td, nxt = step(env, td, onehot(NOOP))
        assert bool(nxt["truncated"]) == (t == 4)
        td = nxt


@pytest.mark.parametrize("lean_step", [True, False])
def test_action_scale_moves_the_mocap_target(lean_step):
    for scale in (0.01, 0.025):
        env = ReacherEnv((), "hard", action_scale=scale, lean_step=lean_step, seed=0)
        env.reset()
        m0 = env._datas[0].mocap_pos[env._mocap_id].copy()
        _run(env, [0] * 4)  # +x four times (run resets first: same start mocap)
        m1 = env._datas[0].mocap_pos[env._mocap_id]
        np.testing.assert_allclose(m1 - m0, [4 * scale, 0.0, 0.0], atol=1e-12)
    # a larger step moves the hand further in the same number of steps
    p1, _, _ = _run(ReacherEnv((), "hard", seed=0), [0] * 10)
    p3, _, _ = _run(ReacherEnv((), "hard", action_scale=0.03, seed=0), [0] * 10)
    assert p3[-1, 0] - p1[-1, 0] > 0.1


@pytest.mark.parametrize("variant", ["easy", "hard"])
def test_observation_norm_centred_is_an_affine_map_of_metres(variant):
    actions = np.random.default_rng(2).integers(0, 9, size=20)
    _, raw, raw_nxt = _run(ReacherEnv((), variant, seed=0), actions)
    _, cen, cen_nxt = _run(ReacherEnv((), variant, observation_norm="centred", seed=0), actions)
    if variant == "hard":
        centre = np.array([0.0, 0.6, 0.2] * 2)
        np.testing.assert_allclose(cen, (raw - centre) / 0.2, atol=1e-5)
        assert np.abs(cen).max() < 3.0  # order one, where metres are order 0.1
    else:
        np.testing.assert_allclose(cen[:, :9], raw[:, :9] / 0.2, atol=1e-5)
        np.testing.assert_array_equal(cen[:, 9:], raw[:, 9:])  # the one-hot is untouched
    # reward and position stay in metres
    assert float(cen_nxt["reward"]) == float(raw_nxt["reward"])
    assert torch.equal(cen_nxt["position"], raw_nxt["position"])


@pytest.mark.parametrize("variant", ["easy", "hard"])
def test_observe_mocap_appends_the_hidden_target_offset(variant):
    env = ReacherEnv((2,), variant, observe_mocap=True, seed=0)
    base = 13 if variant == "easy" else 6
    assert env.observation_spec["observation"].shape == (2, base + 3)
    check_env_specs(env, seed=0)
    plain = ReacherEnv((2,), variant, seed=0)
    _, obs, _ = _run(env, [0] * 20)
    _, obs_plain, _ = _run(plain, [0] * 20)
    np.testing.assert_array_equal(obs[..., :base], obs_plain)
    offset = obs[-1, :, base:]
    mocap = np.stack([d.mocap_pos[env._mocap_id] for d in env._datas])
    np.testing.assert_allclose(offset, mocap - env._pos, atol=1e-6)
    # the hand trails its target along +x by centimetres: the hidden state is not negligible
    assert (offset[:, 0] > 0.02).all() and (np.abs(offset[:, 1:]) < 0.01).all()
    cen = ReacherEnv((2,), variant, observe_mocap=True, observation_norm="centred", seed=0)
    _, obs_c, _ = _run(cen, [0] * 20)
    np.testing.assert_allclose(obs_c[-1, :, base:], offset / 0.05, atol=1e-4)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"action_repeat": 0}, r"action_repeat must be a positive integer .*got 0"),
        ({"action_repeat": -2}, r"action_repeat must be a positive integer"),
        ({"action_repeat": 1.5}, r"action_repeat must be a positive integer"),
        ({"action_repeat": True}, r"action_repeat must be a positive integer"),
        ({"action_scale": 0.0}, r"action_scale must be a positive number of metres .*got 0.0"),
        ({"action_scale": -0.01}, r"action_scale must be a positive number"),
        ({"action_scale": float("nan")}, r"action_scale must be a positive number"),
        ({"action_scale": "1cm"}, r"action_scale must be a positive number"),
        (
            {"observation_norm": "zscore"},
            r"observation_norm must be one of \('none', 'centred'\), got 'zscore'",
        ),
        ({"observation_norm": None}, r"observation_norm must be one of"),
        ({"observe_mocap": "yes"}, r"observe_mocap must be one of \(True, False\), got 'yes'"),
    ],
)
def test_bad_learnability_options_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ReacherEnv((), "hard", **kwargs)


def test_tied_one_hot_takes_the_first_action():
    """QValueActor's one-hot is q == q.max(): an exact tie gives several ones; take the first."""
    env = ReacherEnv((2,), "hard", seed=0)
    ref = ReacherEnv((2,), "hard", seed=0)
    td, td_ref = env.reset(goal_id=0), ref.reset(goal_id=0)
    tie = torch.zeros(2, N_ACT, dtype=torch.int64)
    tie[0, [2, 5]] = 1  # +y and -z: +y first
    tie[1, [0, 1, 8]] = 1  # +x, -x, noop: +x first
    first = torch.stack([onehot(2), onehot(0)])
    for _ in range(5):
        td, nxt = step(env, td, tie)
        td_ref, nxt_ref = step(ref, td_ref, first)
        td, td_ref = nxt, nxt_ref
    assert torch.equal(nxt["position"], nxt_ref["position"])
    assert nxt["position"][1, 0] > ReacherEnv((), "hard", seed=0).reset()["position"][0] + 0.005
    # a QValueActor with equal action values (a zero network) steps without error
    from torchrl.modules import QValueActor

    net = torch.nn.Linear(6, N_ACT)
    torch.nn.init.zeros_(net.weight)
    torch.nn.init.zeros_(net.bias)
    actor = QValueActor(net, spec=env.action_spec)
    out = env.rollout(3, actor)
    assert (out["action"].sum(-1) == N_ACT).all()  # all nine tie; the env took +x (the first)
    for bad in ([0] * N_ACT, [2] + [0] * 8, [1, -1] + [0] * 7):
        td = env.reset()
        td["action"] = torch.tensor([bad, [1] + [0] * 8])
        with pytest.raises(ValueError, match=r"action must be one-hot .*batch element 0"):
            env.step(td)


@pytest.mark.parametrize("lean_step", [True, False])
def test_puck_stays_parked(lean_step):
    """body_gravcomp does nothing on this compiled model (ngravcomp == 0): the puck is held by a force."""
    env = ReacherEnv((), "hard", lean_step=lean_step, seed=0)
    model = env._model
    assert model.ngravcomp == 0  # why body_gravcomp cannot be used
    obj = model.body("obj").id
    for _ in range(2):  # two episodes: the reset keeps the holding force
        env.reset()
        d = env._datas[0]
        start = d.xpos[obj].copy()
        _run(env, np.random.default_rng(0).integers(0, 9, size=150))
        np.testing.assert_allclose(d.xpos[obj], start, atol=1e-6)
    np.testing.assert_allclose(start, [0.0, 0.95, 0.02], atol=0.02)


def test_config_fields_reach_the_env_and_are_validated():
    from torchrl_sosf.experiments import builders
    from torchrl_sosf.experiments.config import (
        ConfigError,
        ReacherEnvConfig,
        TrainConfig,
        env_config,
        validate,
    )

    cfg = ReacherEnvConfig(
        num_envs=2, action_repeat=3, observation_norm="centred", observe_mocap=True
    )
    validate(TrainConfig(env=cfg))
    env = builders.make_env(cfg, seed=0)
    inner = getattr(env, "base_env", env)  # RestartingEnv wraps it
    assert (inner.action_repeat, inner.observation_norm, inner.observe_mocap) == (
        3,
        "centred",
        True,
    )
    assert env.observation_spec["observation"].shape == (2, 9)
    for field, value, match in (
        ("action_repeat", 0, r"env.action_repeat must be a positive integer, got 0"),
        ("action_scale", 0.0, r"env.action_scale must be a number > 0, got 0.0"),
        ("observation_norm", "z", r"env.observation_norm must be one of \('none', 'centred'\)"),
        ("observe_mocap", "yes", r"env.observe_mocap must be true or false"),
    ):
        bad = ReacherEnvConfig(**{field: value})
        with pytest.raises(ConfigError, match=match):
            validate(TrainConfig(env=bad))
    with pytest.raises(
        ConfigError,
        match=r"env.action_repeat is an option of env.name='reacher', not of env.name='axes'",
    ):
        env_config("axes", action_repeat=3)


def _load_benchmark(name: str):
    """The script ``benchmarks/<name>.py`` as a module (benchmarks/ is not a package)."""
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).parents[2] / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _load_control():
    return _load_benchmark("reacher_dqn_control")


def test_control_greedy_eval_counts_reached_goals():
    """The control's metric: the scripted reach reaches every goal, the idle policy none."""
    greedy_eval = _load_control().greedy_eval
    env = ReacherEnv((4,), "hard", action_repeat=3, observe_mocap=True, seed=0)
    goals = torch.tensor(TRAIN_GOAL_IDS)
    scripted = lambda td: td.set("action", env.greedy_action(td))  # noqa: E731
    idle = lambda td: td.set("action", onehot(NOOP, (4,)))  # noqa: E731
    rate, ret = greedy_eval(scripted, env, goals, torch.zeros(4), 0)
    assert rate == 1.0 and -3.0 < ret < -1.5  # 13-step reaches, about -2.1 per episode
    rate, ret = greedy_eval(idle, env, goals, torch.zeros(4), 0)
    assert rate == 0.0 and ret < -0.25 * 150  # 150 steps about 0.27 m away
    rate, _ = greedy_eval(scripted, env, goals, torch.full((4,), 5), 0)  # nudged, still reaches
    assert rate == 1.0


@pytest.mark.parametrize("goals", ["train", "test"])
def test_control_script_runs(goals):
    history = _load_control().main(
        "--frames 2048 --eval-every 1024 --init-random-frames 512 --nudged-episodes 4 "
        "--frames-per-batch 256 --action-repeat 3 --observe-mocap --observation-norm centred "
        f"--goals {goals} --anneal-frames 1024".split()
    )
    assert [h["frames"] for h in history] == [1024, 2048]
    assert all(0.0 <= h["greedy_reached_nudged"] <= 1.0 for h in history)
    assert history[-1]["eps"] == 0.05  # annealed over --anneal-frames, not half of --frames


def test_control_refuses_an_empty_annealing(capsys):
    with pytest.raises(SystemExit):
        _load_control().main(["--anneal-frames", "0"])
    assert "--anneal-frames must be >= 1 frame, got 0" in capsys.readouterr().err


def test_control_trains_on_the_goal_set_it_is_given():
    import argparse

    control = _load_control()
    args = argparse.Namespace(
        variant="hard", max_steps=3, action_repeat=1, action_scale=0.01,
        observation_norm="none", observe_mocap=False,
    )  # fmt: skip
    for goals, ids in (("train", TRAIN_GOAL_IDS), ("test", ReacherEnv.test_goal_ids)):
        env = control.make_env(args, 4, 0, goals)
        drawn = env.rollout(12, break_when_any_done=False)["next", "goal_id"].unique().tolist()
        assert set(drawn) <= set(ids), (goals, drawn)


def _load_reward_fit():
    return _load_benchmark("reacher_reward_fit")


def test_reward_fit_states_match_the_env_reward():
    """benchmarks/reacher_reward_fit.py: its states are the centred hard observation, its
    reward the env's (-||hand - goal||), and a short fit beats the constant predictor."""
    fit = _load_reward_fit()
    obs, reward = fit.states(64, torch.Generator().manual_seed(0))
    hand, goal = obs[:, :3] * 0.2 + fit.CENTRE, obs[:, 3:6] * 0.2 + fit.CENTRE
    torch.testing.assert_close(reward, -(hand - goal).norm(dim=-1))
    torch.testing.assert_close(
        fit.GOALS, torch.as_tensor(GOAL_POSITIONS[list(TRAIN_GOAL_IDS)]).float()
    )
    assert fit.fit(8, 1.0, False, 300, 0) < 0.5 * reward.pow(2).mean().sqrt().item()


def test_task_id_is_the_goal_id_for_multi_task_models():
    """``task_id`` (what model.num_policies reads) follows ``goal_id`` through resets and
    auto-resets, and its spec counts the 8 goals."""
    from torchrl_sosf.experiments.builders import num_task_ids

    env = ReacherEnv((4,), "easy", "train", seed=1, max_steps=3)
    assert num_task_ids(env) == 8
    td = env.reset(goal_id=torch.tensor([0, 5, 2, 7]))
    assert td["task_id"].tolist() == [0, 5, 2, 7] and td["task_id"].dtype == torch.int64
    out = env.rollout(7, break_when_any_done=False)  # episodes end at 3 steps: new goals drawn
    assert torch.equal(out["task_id"], out["goal_id"])
    assert torch.equal(out["next", "task_id"], out["next", "goal_id"])
    assert set(out["next", "task_id"].unique().tolist()) <= set(ReacherEnv.train_goal_ids)
