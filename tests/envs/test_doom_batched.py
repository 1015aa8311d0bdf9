"""DoomBatchEnv: several ViZDoom games in one env, against separate DoomStackEnv games."""

from __future__ import annotations

import os

import pytest
import torch

pytest.importorskip("vizdoom", reason="needs the doom extra")

from torchrl.envs import EnvBase  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from torchrl_sosf.envs.doom import DoomBatchEnv, DoomStackEnv  # noqa: E402

torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("TORCHRL_SOSF_DOOM_CACHE", str(tmp_path_factory.getbasetemp() / "doom"))


def _goal_in_front(game) -> None:
    """Puts game's agent in room 0 facing a fresh goal 60 units ahead: its next step
    forward reaches the goal (+50, terminated)."""
    cx, cy = game.layout.rooms[0].rect.center
    game.place_agent(cx, cy, angle=0.0)
    game.place_goal(cx + 60, cy)


def _run(games, actions, goal_at: dict[int, int], step):
    """Steps ``games`` (a list of the games behind ``step``) through ``actions``
    ``(T, N)``; before step ``t`` of ``goal_at = {t: i}`` game ``i`` gets the goal."""
    out = []
    for t in range(actions.shape[0]):
        if t in goal_at:
            _goal_in_front(games[goal_at[t]])
        out.append(step(t))
    return torch.stack(out)


@pytest.mark.parametrize(
    "dtype, mode, threads",
    [
        (torch.uint8, "bilinear", 3),
        (torch.uint8, "bilinear", 1),
        (torch.float32, "bilinear", 2),
        (torch.uint8, "nearest", None),
    ],
)
def test_batch_equals_separate_games(dtype, mode, threads):
    """A seeded rollout of DoomBatchEnv(3) equals 3 DoomStackEnv(seed + i) rollouts bit for
    bit: truncations (max_steps 9), a goal in game 1 at step 5 and in game 2 at step 14
    (so the games reset at different steps: partial "_reset" masks), random actions; with
    the games played one after the other (threads=1) or at once (2, 3, the default)."""
    n, seed, T = 3, 11, 24
    kw = dict(max_steps=9, pixels_dtype=dtype, resize_mode=mode)
    g = torch.Generator().manual_seed(0)
    idx = torch.multinomial(torch.tensor([4.0, 1, 1, 1]), T * n, True, generator=g).view(T, n)
    goal_at = {4: 1, 13: 2}
    for t, i in goal_at.items():  # two steps forward into the goal (the second reaches it)
        idx[t : t + 2, i] = 0
    actions = torch.nn.functional.one_hot(idx, 4).bool()
    batch = DoomBatchEnv(n, seed=seed, threads=threads, **kw)
    singles = [DoomStackEnv(seed=seed + i, **kw) for i in range(n)]
    try:
        expected = min(n, len(os.sched_getaffinity(0))) if threads is None else threads
        assert batch.threads == expected and f"threads={expected}" in repr(batch)
        for name in ("full_observation_spec", "full_state_spec", "full_action_spec"):
            assert getattr(batch, name) == getattr(singles[0], name).expand(n), name
        td_b = batch.reset()
        tds = [s.reset() for s in singles]
        assert torch.equal(td_b["pixels"], torch.stack([t["pixels"] for t in tds]))

        def step_batch(t):
            nonlocal td_b
            td_b["action"] = actions[t]
            full, td_b = batch.step_and_maybe_reset(td_b)
            return full.clone()

        def step_singles(t):
            fulls = []
            for i, s in enumerate(singles):
                tds[i]["action"] = actions[t, i]
                full, tds[i] = s.step_and_maybe_reset(tds[i])
                fulls.append(full.clone())
            return torch.stack(fulls)

        a = _run(batch.games, actions, goal_at, step_batch).transpose(0, 1)  # [N, T]
        b = _run(singles, actions, goal_at, step_singles).transpose(0, 1)
        assert set(a.keys(True, True)) == set(b.keys(True, True))
        for key in b.keys(True, True):
            assert a[key].dtype == b[key].dtype, key
            assert torch.equal(a[key], b[key]), key  # bit for bit
        term = a["next", "terminated"].squeeze(-1)
        # the goals ended game 1 and game 2 at different steps; game 0 only truncated
        assert term[1, 5] and term[2, 14] and term.sum() == 2
        assert a["next", "episode_reward"][1, 5].item() > 49
        assert a["next", "truncated"][0].sum() == T // 9
        assert torch.unique(a["next", "pixels"]).numel() > 20  # real images
    finally:
        batch.close()
        for s in singles:
            s.close()


@pytest.mark.parametrize("dtype", [torch.uint8, torch.float32])
def test_every_path_makes_the_observation_from_the_raw_screens(dtype):
    """The three envs of the stacked observation (the transform stack, DoomStackEnv,
    DoomBatchEnv, the last two through one FramePipeline) give, bit for bit, what the
    definition makes of DoomEnv's raw screens: each screen resized by F.interpolate
    (uint8, bilinear, antialias), channels first, the last 4 stacked oldest first, the
    first one 4 times at reset (float32: / 255)."""
    import torch.nn.functional as F

    from torchrl_sosf.envs.doom import DoomEnv, make_doom_env

    seed, T = 9, 16
    g = torch.Generator().manual_seed(1)
    idx = torch.multinomial(torch.tensor([3.0, 1, 1, 1]), T, True, generator=g)
    actions = torch.nn.functional.one_hot(idx, 4).bool()
    raw = DoomEnv(seed=seed)
    try:  # the raw screens of a seeded episode: reset, then T steps
        td = raw.reset()
        screens = [td["pixels"]]
        for t in range(T):
            td["action"] = actions[t]
            td = raw.step(td)["next"]
            assert not td["done"].item()
            screens.append(td["pixels"])
    finally:
        raw.close()
    small = F.interpolate(  # uint8 (T + 1, 3, 84, 84)
        torch.stack(screens).permute(0, 3, 1, 2), size=(84, 84), mode="bilinear", antialias=True
    )
    history = torch.cat([small[:1].expand(3, -1, -1, -1), small])  # reset: the first, 4 times
    expected = torch.stack([history[t : t + 4].reshape(12, 84, 84) for t in range(T + 1)])
    if dtype == torch.float32:
        expected = expected.div(255)
    assert torch.unique(expected).numel() > 20 and not torch.equal(expected[0], expected[-1])

    def observations(env, batch: bool):
        td = env.reset()
        out = [td["pixels"]]
        for t in range(T):
            td["action"] = actions[t].expand(2, 4) if batch else actions[t]
            td = env.step(td)["next"]
            out.append(td["pixels"])
        return torch.stack(out)

    kw = dict(seed=seed, max_steps=T + 1, pixels_dtype=dtype)
    envs = {
        "make_doom_env": (make_doom_env(**kw), False),
        "DoomStackEnv": (DoomStackEnv(**kw), False),
        "DoomBatchEnv": (DoomBatchEnv(2, **kw), True),
    }
    try:
        for name, (env, batch) in envs.items():
            got = observations(env, batch)
            got = got[:, 0] if batch else got  # game 0 is seeded `seed`, as the raw env
            assert got.dtype == dtype, name
            assert torch.equal(got, expected), name
    finally:
        for env, _ in envs.values():
            env.close()


def test_batch_specs_seed_collector_and_reset_mask():
    from torchrl.collectors import Collector

    env = DoomBatchEnv(2, seed=3, max_steps=4, pixels_dtype=torch.uint8)
    try:
        check_env_specs(env)
        # set_seed(s) re-seeds game i with s + i: the same spawns as a fresh env
        env.set_seed(3)
        first = env.reset()["position"]
        env.set_seed(3)
        assert torch.equal(env.reset()["position"], first)
        assert not torch.equal(first[0], first[1])  # each game its own seed
        # a partial reset starts a new episode only where "_reset" is set
        td = env.reset()
        td["action"] = torch.nn.functional.one_hot(torch.tensor([0, 0]), 4).bool()
        td = env.step(td)["next"]
        td["_reset"] = torch.tensor([[False], [True]])
        out = env.reset(td)
        assert out["step_count"].squeeze(-1).tolist() == [1, 0]
        # a stock TorchRL collector: 2 games x 6 steps, truncated at 4, then reset
        collector = Collector(env, None, frames_per_batch=12, total_frames=12)
        data = next(iter(collector))
        assert data.batch_size == (2, 6)
        assert data["next", "step_count"].squeeze(-1).tolist()[0] == [1, 2, 3, 4, 1, 2]
        collector.shutdown(close_env=False)
    finally:
        env.close()


def test_batch_proc_data_is_noop_and_errors():
    env = DoomBatchEnv(2, seed=5, reward_sum=False)
    try:
        outs = [env._reset(None)]
        td = outs[0].clone()
        td["action"] = torch.nn.functional.one_hot(torch.tensor([1, 2]), 4).bool()
        outs.append(env._step(td))
        for out in outs:
            ref = out.clone()
            EnvBase._complete_done(env.full_done_spec, ref)
            assert set(ref.keys()) == set(out.keys()) and (ref == out).all()
        with pytest.raises(KeyError, match="step_count"):
            env._step(td.exclude("step_count"))
    finally:
        env.close()
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="num_envs must be a positive int, got"):
            DoomBatchEnv(bad)
    with pytest.raises(ValueError, match="max_steps"):
        DoomBatchEnv(2, max_steps=0)
    for bad in (0, 3, 2.0):
        with pytest.raises(ValueError, match=r"threads must be an int in \[1, 2\], got"):
            DoomBatchEnv(2, threads=bad)


def test_max_goal_distance_limits_spawns_and_keeps_the_default_stream():
    import math

    from torchrl_sosf.envs.doom import DoomEnv

    near, ref, free = (DoomEnv(seed=7, **kw) for kw in ({"max_goal_distance": 180.0}, {}, {}))
    try:
        dists, ref_spawns = [], []
        for _ in range(6):
            near.reset()
            dists.append(math.dist(near.agent_start[:2], near.goal_position))
            ref.reset()
            ref_spawns.append(ref.goal_position)
        assert all(128.0 <= d <= 180.0 + 1e-6 for d in dists)
        # without a limit the goal lands anywhere (here: farther than 180 at least once)
        far = []
        for _ in range(6):
            free.reset()
            far.append(math.dist(free.agent_start[:2], free.goal_position))
        assert max(far) > 180.0
        # the limit lifted: the same RNG stream as an env that never had one
        ref2 = DoomEnv(seed=7, max_goal_distance=300.0)
        ref2.set_max_goal_distance(None)
        try:
            spawns = []
            for _ in range(6):
                ref2.reset()
                spawns.append(ref2.goal_position)
            assert spawns == ref_spawns
        finally:
            ref2.close()
        for bad in (100.0, -1, float("inf"), "near", True):
            with pytest.raises(ValueError, match="max_goal_distance must be None"):
                near.set_max_goal_distance(bad)
    finally:
        for e in (near, ref, free):
            e.close()


def test_path_distance_closed_forms():
    """FourRoomsLayout.path_distance: a straight line in a room, else via door centres."""
    import math

    from torchrl_sosf.envs.doom import four_rooms_layout

    layout = four_rooms_layout()
    centre = {d.rooms: d.rect.center for d in layout.doors}
    a, b = (100.0, 480.0), (800.0, 800.0)  # room 0 near the door to room 2; room 3
    assert layout.path_distance(a, (300.0, 200.0)) == math.dist(a, (300.0, 200.0))
    # adjacent rooms: through the one door between them, not through the wall
    c = (700.0, 100.0)  # room 1
    assert layout.path_distance(a, c) == pytest.approx(
        math.dist(a, centre[(0, 1)]) + math.dist(centre[(0, 1)], c)
    )
    # diagonal rooms: the shorter of the two routes (via room 2 here: a is by its door)
    via_2 = math.dist(a, centre[(0, 2)]) + math.dist(centre[(0, 2)], centre[(2, 3)])
    via_2 += math.dist(centre[(2, 3)], b)
    via_1 = math.dist(a, centre[(0, 1)]) + math.dist(centre[(0, 1)], centre[(1, 3)])
    via_1 += math.dist(centre[(1, 3)], b)
    assert via_2 < via_1
    assert layout.path_distance(a, b) == pytest.approx(via_2)
    assert layout.path_distance(b, a) == pytest.approx(via_2)
    with pytest.raises(ValueError, match="is in no room"):
        layout.path_distance((528.0, 256.0), a)  # inside a door


def test_path_metric_limits_the_walk_to_the_goal():
    """goal_distance_metric='path': the spawn limits measure the walk through the doors,
    so under a small limit the goal is in the agent's room or just behind a door."""
    from torchrl_sosf.envs.doom import DoomEnv

    with pytest.raises(ValueError, match="goal_distance_metric must be one of"):
        DoomEnv(seed=0, goal_distance_metric="manhattan")
    env = DoomEnv(seed=3, goal_distance_metric="path", max_goal_distance=450.0)
    try:
        layout, crossed = env.layout, 0
        for _ in range(40):
            env.reset()
            agent, goal = env.agent_start[:2], env.goal_position
            # a straight-line limit of 450 would put some goals behind a wall, > 450 away
            # (agent_start is the engine's position, within a unit of the drawn one)
            assert 127.0 <= layout.path_distance(agent, goal) <= 451.0
            crossed += layout.room_of(*agent) != layout.room_of(*goal)
        assert crossed > 0  # the goal may be behind a door, if the agent is near it
    finally:
        env.close()


def test_path_metric_needs_the_generated_layout(tmp_path):
    from torchrl_sosf.envs.doom import DoomEnv, generate_four_rooms_wad

    wad = generate_four_rooms_wad(tmp_path)
    with pytest.raises(ValueError, match="needs the generated 'four_rooms' layout"):
        DoomEnv(wad, seed=0, goal_distance_metric="path", spawn_regions=[(64, 64, 448, 448)])
