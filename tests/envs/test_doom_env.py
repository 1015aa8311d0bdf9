"""Tests of the Doom environment: scenario generator, DoomEnv, transforms."""

from __future__ import annotations

import math
import re
import struct
import sys

import pytest
import torch

vizdoom = pytest.importorskip("vizdoom", reason="needs the doom extra")

from torchrl.envs import EnvBase, SerialEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from torchrl_sosf.envs.doom import (  # noqa: E402
    GOAL_CLASS,
    DoomEnv,
    DoomStackEnv,
    TorchResize,
    build_textmap,
    four_rooms_layout,
    generate_four_rooms_wad,
    make_doom_env,
)

torch.set_num_threads(1)

FORWARD, LEFT, RIGHT, USE = range(4)
MY_WAY_HOME = vizdoom.scenarios_path + "/my_way_home.wad"


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    # Keep generated WADs out of the user's cache.
    monkeypatch.setenv("TORCHRL_SOSF_DOOM_CACHE", str(tmp_path_factory.getbasetemp() / "doom"))


def _one_hot(a: int) -> torch.Tensor:
    return torch.nn.functional.one_hot(torch.tensor(a), 4).bool()


def _act(env, td, a: int):
    td = td.clone(False)
    td["action"] = _one_hot(a)
    return env.step(td)["next"]


def _pos(env) -> tuple[float, float]:
    V = vizdoom.GameVariable
    return env.game.get_game_variable(V.POSITION_X), env.game.get_game_variable(V.POSITION_Y)


def _read_wad(path):
    data = open(path, "rb").read()
    magic, n, table = struct.unpack("<4sii", data[:12])
    lumps = {}
    order = []
    for k in range(n):
        pos, size, name = struct.unpack("<ii8s", data[table + 16 * k : table + 16 * k + 16])
        name = name.rstrip(b"\0").decode()
        order.append(name)
        lumps[name] = data[pos : pos + size]
    return magic, order, lumps


def _parse_udmf(text: str) -> dict[str, list[dict]]:
    blocks: dict[str, list[dict]] = {}
    for kind, body in re.findall(r"(\w+) // \d+\n\{\n(.*?)\n\}", text, flags=re.S):
        fields = {}
        for key, value in re.findall(r"(\w+) = (.*?);", body):
            fields[key] = value.strip('"')
        blocks.setdefault(kind, []).append(fields)
    return blocks


# ---------------------------------------------------------------------------
# scenario generator
# ---------------------------------------------------------------------------
def test_wad_is_deterministic_and_cached(tmp_path):
    a = generate_four_rooms_wad(cache_dir=tmp_path / "a")
    b = generate_four_rooms_wad(cache_dir=tmp_path / "b")
    assert a.name == b.name and a.read_bytes() == b.read_bytes()
    assert generate_four_rooms_wad(cache_dir=tmp_path / "a") == a  # reused
    open_doors = four_rooms_layout(door_mode="open")
    c = generate_four_rooms_wad(cache_dir=tmp_path / "a", layout=open_doors)
    assert c != a and c.read_bytes() != a.read_bytes()
    magic, order, lumps = _read_wad(a)
    assert magic == b"PWAD"
    assert order == ["DECORATE", "MAP01", "TEXTMAP", "ENDMAP"]
    assert f"ACTOR {GOAL_CLASS} : CustomInventory" in lumps["DECORATE"].decode()
    assert "Exit_Normal" in lumps["DECORATE"].decode()
    assert lumps["TEXTMAP"].decode().startswith('namespace = "zdoom";')


def test_cache_dir_env_var(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCHRL_SOSF_DOOM_CACHE", str(tmp_path / "x"))
    path = generate_four_rooms_wad()
    assert path.parent == tmp_path / "x" and path.is_file()


def test_doors_face_both_rooms():
    layout = four_rooms_layout()
    m = _parse_udmf(build_textmap(layout))
    verts = [(float(v["x"]), float(v["y"])) for v in m["vertex"]]
    sides, sectors = m["sidedef"], m["sector"]
    n_rooms = len(layout.rooms)
    door_lines = [ln for ln in m["linedef"] if ln.get("special") == "12"]
    assert len(door_lines) == 2 * len(layout.doors)
    seen = set()
    for ln in door_lines:
        assert ln["playeruse"] == "true" and ln["repeatspecial"] == "true"
        assert ln["arg0"] == "0"  # acts on the sector behind the line
        front = int(sides[int(ln["sidefront"])]["sector"])
        back = int(sides[int(ln["sideback"])]["sector"])
        assert front < n_rooms <= back, "front side in a room, back side in a door"
        assert sectors[back]["heightceiling"] == "0"  # closed
        # The front side is on the right of v1 -> v2: that point lies in the room.
        (x1, y1), (x2, y2) = verts[int(ln["v1"])], verts[int(ln["v2"])]
        length = math.hypot(x2 - x1, y2 - y1)
        nx, ny = (y2 - y1) / length, -(x2 - x1) / length  # right-hand normal
        mx, my = (x1 + x2) / 2 + 4 * nx, (y1 + y2) / 2 + 4 * ny
        assert layout.room_of(mx, my) == front
        door = back - n_rooms
        assert front in layout.doors[door].rooms
        seen.add((door, front))
    assert seen == {(d.index, r) for d in layout.doors for r in d.rooms}


def test_spawn_regions_inside_rooms():
    layout = four_rooms_layout()
    assert len(layout.spawn_regions) == 4
    for room, region in zip(layout.rooms, layout.spawn_regions):
        m = layout.spawn_margin
        assert region.x0 == room.rect.x0 + m and region.x1 == room.rect.x1 - m
        assert region.y0 == room.rect.y0 + m and region.y1 == room.rect.y1 - m
        for door in layout.doors:
            assert not (
                door.rect.x0 < region.x1
                and region.x0 < door.rect.x1
                and door.rect.y0 < region.y1
                and region.y0 < door.rect.y1
            )
    with pytest.raises(ValueError, match="door_mode must be one of 'raise', 'open', 'none'"):
        four_rooms_layout(door_mode="slide")
    with pytest.raises(ValueError, match="spawn_margin"):
        four_rooms_layout(spawn_margin=10)


# ---------------------------------------------------------------------------
# DoomEnv
# ---------------------------------------------------------------------------
def test_wad_loads_and_specs():
    torch.manual_seed(0)  # the random actions of rollout()
    env = DoomEnv(seed=0)
    try:
        td = env.reset()
        assert td["pixels"].shape == (120, 160, 3) and td["pixels"].dtype == torch.uint8
        assert td["pixels"].float().std() > 10  # walls, floor, ceiling rendered
        assert td["position"].shape == (3,) and td["position"].dtype == torch.float32
        check_env_specs(env)
        ro = env.rollout(5)
        assert torch.allclose(ro["next", "reward"], torch.full((5, 1), -0.01))
        assert not ro["next", "done"].any()
    finally:
        env.close()
    assert env.game is None and env.is_closed


def test_door_opens_both_ways():
    # The map's player start: centre of room 0, facing east, towards door 0.
    env = DoomEnv(agent_spawn="map", goal_spawn="map", seed=0)
    layout = env.layout
    try:
        td = env.reset()
        assert layout.room_of(*_pos(env)) == 0
        for _ in range(12):
            td = _act(env, td, FORWARD)
        x, _ = _pos(env)
        assert layout.room_of(*_pos(env)) == 0 and x < layout.doors[0].rect.x0  # door shut
        td = _act(env, td, USE)
        for _ in range(12):
            td = _act(env, td, FORWARD)
        assert layout.room_of(*_pos(env)) == 1, _pos(env)
        # Back again from room 1's side (a fresh, closed door).
        td = env.reset()
        x1 = layout.rooms[1].rect.x0 + 100
        env.place_agent(x1, layout.doors[0].rect.center[1], angle=180.0)
        for _ in range(6):
            td = _act(env, td, FORWARD)
        assert layout.room_of(*_pos(env)) == 1  # blocked by the closed door
        td = _act(env, td, USE)
        for _ in range(12):
            td = _act(env, td, FORWARD)
        assert layout.room_of(*_pos(env)) == 0, _pos(env)
    finally:
        env.close()


def test_doorway_needs_no_use():
    """door_mode='none': open doorways, no door line to use; walking east from the map's
    start crosses into room 1 without USE (the paper's closed door stops it, above)."""
    layout = four_rooms_layout(door_mode="none")
    m = _parse_udmf(build_textmap(layout))
    assert not [ln for ln in m["linedef"] if "special" in ln or "playeruse" in ln]
    door_sectors = m["sector"][len(layout.rooms) :]
    assert [s["heightceiling"] for s in door_sectors] == [str(layout.ceiling)] * 4
    env = DoomEnv(agent_spawn="map", goal_spawn="map", layout=layout, seed=0)
    try:
        td = env.reset()
        assert layout.room_of(*_pos(env)) == 0
        for _ in range(12):
            td = _act(env, td, FORWARD)
        assert layout.room_of(*_pos(env)) == 1, _pos(env)
    finally:
        env.close()


@pytest.mark.parametrize("goal", ["exit", "item_count", ("game_variable", "ITEMCOUNT")])
def test_goal_pickup_rewards_and_terminates(goal):
    env = DoomEnv(goal=goal, seed=1)
    try:
        td = env.reset()
        x, y, _ = td["position"].tolist()
        assert math.dist((x, y), env.goal_position) >= env.min_goal_distance
        # Agent in the middle of room 0 facing east, a fresh goal 80 units ahead
        # (the random goal is elsewhere).
        cx, cy = env.layout.rooms[0].rect.center
        env.place_agent(cx, cy, angle=0.0)
        env.place_goal(cx + 80, cy)
        rewards = []
        for _ in range(8):
            td = _act(env, td, FORWARD)
            rewards.append(td["reward"].item())
            if td["done"].item():
                break
        assert td["done"].item() and td["terminated"].item() and not td["truncated"].item()
        assert rewards[-1] == pytest.approx(50.0 - 0.01)
        assert all(r == pytest.approx(-0.01) for r in rewards[:-1])
        assert td["pixels"].shape == (120, 160, 3)  # last frame kept at the end
        with pytest.raises(RuntimeError, match="reset"):
            _act(env, td, FORWARD)  # no second +50 from a finished episode
        td = env.reset()  # a new episode works after the goal
        assert not td["done"].item()
    finally:
        env.close()


@pytest.mark.parametrize("terminal_frame", ["last", "black"])
def test_terminal_frame_of_the_goal_step(terminal_frame):
    """``"last"`` repeats the frame before the goal (the engine renders none after the
    exit), ``"black"`` ends on zeros; the stacked env's newest frame follows."""
    env = DoomStackEnv(seed=1, pixels_dtype=torch.uint8, terminal_frame=terminal_frame)
    try:
        td = env.reset()
        cx, cy = env.layout.rooms[0].rect.center
        env.place_agent(cx, cy, angle=0.0)
        env.place_goal(cx + 80, cy)
        frames = [td["pixels"]]
        for _ in range(8):
            td["action"] = _one_hot(FORWARD)
            td = env.step(td)["next"]
            frames.append(td["pixels"])
            if td["done"].item():
                break
        assert td["terminated"].item() and td["reward"].item() == pytest.approx(49.99)
        newest, before = frames[-1][9:], frames[-2][9:]
        assert frames[-1][:9].equal(frames[-2][3:])  # the stack shifted as on any step
        if terminal_frame == "last":
            assert newest.equal(before)
        else:
            assert newest.eq(0).all() and before.float().mean() > 10
            assert all(f[9:].float().mean() > 10 for f in frames[:-1])  # never black in play
    finally:
        env.close()


def test_terminal_frame_is_checked():
    with pytest.raises(ValueError, match=r"terminal_frame must be one of \('last', 'black'\)"):
        DoomEnv(terminal_frame="zeros")


def test_spawns_random_and_seeded():
    env = DoomEnv(seed=0, objects_info=True)

    def spawns(seed, n=4):
        env.set_seed(seed)
        out = []
        for _ in range(n):
            env.reset()
            objects = {o.name: (o.position_x, o.position_y) for o in env.game.get_state().objects}
            # The goal item is where the env says it put it.
            assert math.dist(objects[GOAL_CLASS], env.goal_position) < 3.0
            x, y, a = env.agent_start
            assert any(r.contains(x, y, tol=1.0) for r in env.spawn_regions)
            assert any(r.contains(*env.goal_position) for r in env.spawn_regions)
            assert math.dist((x, y), env.goal_position) >= env.min_goal_distance
            out.append((round(x), round(y), round(a), *(round(v) for v in env.goal_position)))
        return out

    try:
        a, b, c = spawns(7), spawns(7), spawns(8)
        assert a == b
        assert a != c
        assert len(set(a)) == len(a)  # differ across resets
        rooms = {env.layout.room_of(s[0], s[1]) for s in spawns(9, n=12)}
        assert len(rooms) >= 2
    finally:
        env.close()


def test_transformed_env_and_serial():
    torch.manual_seed(0)
    env = make_doom_env(max_steps=6, seed=0)
    try:
        td = env.reset()
        assert td["pixels"].shape == (12, 84, 84) and td["pixels"].dtype == torch.float32
        assert 0.0 <= td["pixels"].min() and td["pixels"].max() <= 1.0
        # At reset CatFrames repeats the first frame.
        assert torch.equal(td["pixels"][:3], td["pixels"][9:])
        check_env_specs(env)
        ro = env.rollout(10, break_when_any_done=False)
        assert ro["next", "pixels"].shape == (10, 12, 84, 84)
        assert ro["next", "truncated"][5].item() and not ro["next", "terminated"].any()
        assert ro["next", "episode_reward"][5].item() == pytest.approx(-0.06, abs=1e-5)
        # The newest frame is the last 3 channels; the older ones shift forward.
        assert torch.equal(ro["next", "pixels"][1, :9], ro["next", "pixels"][0, 3:])
    finally:
        env.close()
    senv = SerialEnv(2, lambda: make_doom_env(max_steps=20))
    try:
        senv.set_seed(3)
        check_env_specs(senv)
        ro = senv.rollout(4)
        assert ro["next", "pixels"].shape == (2, 4, 12, 84, 84)
    finally:
        senv.close()


def test_uint8_pixels_option():
    env = make_doom_env(seed=2, pixels_dtype=torch.uint8, max_steps=5)
    try:
        td = env.reset()
        assert td["pixels"].shape == (12, 84, 84) and td["pixels"].dtype == torch.uint8
        assert td["pixels"].max() > 1  # not scaled
        check_env_specs(env)
    finally:
        env.close()


def test_float_resize_path_matches_uint8_path():
    a = make_doom_env(seed=5, resize_uint8=True, reward_sum=False)
    b = make_doom_env(seed=5, resize_uint8=False, reward_sum=False)
    try:
        pa, pb = a.reset()["pixels"], b.reset()["pixels"]
        assert pa.shape == pb.shape == (12, 84, 84)
        assert (pa - pb).abs().max() <= 1.5 / 255
    finally:
        a.close()
        b.close()


def test_custom_wad_my_way_home():
    env = DoomEnv(MY_WAY_HOME, seed=0)
    try:
        assert env.agent_spawn == "map" and env.goal_spawn == "map" and env.layout is None
        check_env_specs(env)
        starts = []
        for seed in (0, 0, 1):
            env.set_seed(seed)
            starts.append(tuple(env.reset()["position"].tolist()))
        assert starts[0] == starts[1]  # the map's ACS spawn follows the env seed
        ro = env.rollout(5)
        assert ro["next", "pixels"].shape == (5, 120, 160, 3)
        # The green armour (1040, -352) exits the map: goal="exit" pays +50.
        td = env.reset()
        env.place_agent(1000.0, -352.0, angle=0.0)
        for _ in range(3):
            td = _act(env, td, FORWARD)
            if td["done"].item():
                break
        assert td["terminated"].item() and td["reward"].item() == pytest.approx(49.99)
    finally:
        env.close()
    env = make_doom_env(MY_WAY_HOME, goal=("game_variable", "ARMOR"), max_steps=10, seed=0)
    try:
        assert env.reset()["pixels"].shape == (12, 84, 84)
        assert env.base_env.goal == ("game_variable", "ARMOR")
    finally:
        env.close()


def test_custom_wad_random_spawn_regions():
    # Our own WAD used as a "custom" one: random agent spawns need spawn_regions.
    path = generate_four_rooms_wad()
    region = (100.0, 100.0, 400.0, 400.0)
    env = DoomEnv(path, spawn_regions=[region], seed=0)
    try:
        assert env.agent_spawn == "random" and env.goal_spawn == "map"
        env.reset()
        x, y, _ = env.agent_start
        assert 99 <= x <= 401 and 99 <= y <= 401
    finally:
        env.close()


# ---------------------------------------------------------------------------
# DoomStackEnv (make_doom_env(fast=True)) against the transform stack
# ---------------------------------------------------------------------------
def _episode(env, actions, goal_at: int):
    """Steps through ``actions`` (auto-resetting); before step ``goal_at`` the goal is
    put right in front of the agent, so that an episode ends with the +50."""
    out = []
    td = env.reset()
    out.append(td.clone())
    for t, a in enumerate(actions):
        if t == goal_at:
            cx, cy = env.layout.rooms[0].rect.center
            env.place_agent(cx, cy, angle=0.0)
            env.place_goal(cx + 60, cy)
        td["action"] = _one_hot(a)
        full, td = env.step_and_maybe_reset(td)
        out.append(full.clone())
    return torch.stack(out[1:]), out[0]


@pytest.mark.parametrize(
    "dtype, mode",
    [(torch.uint8, "bilinear"), (torch.float32, "bilinear"), (torch.uint8, "nearest")],
)
def test_stack_env_equals_transform_stack(dtype, mode):
    kw = dict(seed=4, max_steps=12, pixels_dtype=dtype, resize_mode=mode)
    ref, fast = make_doom_env(**kw), make_doom_env(fast=True, **kw)
    try:
        assert isinstance(fast, DoomStackEnv) and not hasattr(fast, "transform")
        for name in (
            "full_observation_spec",
            "full_state_spec",
            "full_action_spec",
            "full_reward_spec",
            "full_done_spec",
        ):
            assert getattr(fast, name) == getattr(ref, name), name
        g = torch.Generator().manual_seed(0)
        # forward-heavy random actions: 30 steps, truncations at 12 and 24 ...
        actions = torch.multinomial(torch.tensor([4.0, 1, 1, 1]), 30, True, generator=g).tolist()
        (a, a0), (b, b0) = _episode(ref, actions, 26), _episode(fast, actions, 26)
        assert set(a.keys(True, True)) == set(b.keys(True, True))
        assert (a0 == b0).all()
        for key in a.keys(True, True):
            assert a[key].dtype == b[key].dtype, key
            assert torch.equal(a[key], b[key]), key  # bit for bit
        # ... and the goal, which pays +50 and terminates
        assert a["next", "terminated"].any() and a["next", "truncated"].sum() == 2
        assert a["next", "episode_reward"].max() > 49
        assert torch.unique(b["next", "pixels"]).numel() > 20  # real images, not blank
    finally:
        ref.close()
        fast.close()


def test_stack_env_reset_specs_and_stack():
    env = DoomStackEnv(seed=1, max_steps=5, pixels_dtype=torch.uint8)
    try:
        check_env_specs(env)
        td = env.reset()
        px = td["pixels"]
        assert px.shape == (12, 84, 84) and px.dtype == torch.uint8
        # CatFrames at reset: the first frame, four times
        assert all(torch.equal(px[:3], px[3 * k : 3 * k + 3]) for k in range(4))
        assert td["step_count"].item() == 0 and td["episode_reward"].item() == 0.0
        ro = env.rollout(7, break_when_any_done=False)
        assert ro["next", "step_count"].squeeze(-1).tolist() == [1, 2, 3, 4, 5, 1, 2]
        assert ro["next", "truncated"].squeeze(-1).tolist() == [0, 0, 0, 0, 1, 0, 0]
        assert torch.equal(ro["next", "done"], ro["next", "truncated"])
        # the newest frame is the last 3 channels; older frames move forward; the
        # outputs own their memory (the env's buffer is reused)
        assert torch.equal(ro["next", "pixels"][1, :9], ro["next", "pixels"][0, 3:])
        assert ro["next", "pixels"][1].data_ptr() != ro["next", "pixels"][0].data_ptr()
        # without "step_count" in the input a step fails, as with StepCounter
        bad = env.reset().exclude("step_count")
        bad["action"] = _one_hot(FORWARD)
        with pytest.raises(KeyError, match="step_count"):
            env.step(bad)
    finally:
        env.close()


def test_stack_proc_data_is_noop():
    """DoomStackEnv skips EnvBase's output post-processing: it must have nothing to do."""
    env = DoomStackEnv(seed=2, reward_sum=False)
    try:
        outs = [env._reset(None)]
        td = outs[0].clone()
        td["action"] = _one_hot(LEFT)
        outs.append(env._step(td))
        assert "episode_reward" not in outs[1].keys()
        for out in outs:
            ref = out.clone()
            EnvBase._complete_done(env.full_done_spec, ref)
            assert set(ref.keys()) == set(out.keys())
            assert (ref == out).all()
        assert torch.equal(
            EnvBase._step_proc_data(env, outs[1].clone())["reward"], outs[1]["reward"]
        )
    finally:
        env.close()


def test_stack_env_serial_equals_transform_stack():
    # A batched env passes the state entries ("step_count", "episode_reward") to _step.
    def make(fast):
        return SerialEnv(
            1, lambda: make_doom_env(seed=7, max_steps=3, fast=fast, pixels_dtype=torch.uint8)
        )

    ro = []
    for fast in (False, True):
        env = make(fast)
        try:
            torch.manual_seed(0)
            ro.append(env.rollout(5, break_when_any_done=False))
        finally:
            env.close()
    assert ro[1]["next", "step_count"][0].squeeze(-1).tolist() == [1, 2, 3, 1, 2]
    assert (ro[0] == ro[1]).all()


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"scenario": "five_rooms"}, "scenario"),
        ({"scenario": "/nonexistent/x.wad"}, "scenario"),
        ({"goal": "treasure"}, "goal"),
        ({"goal": ("game_variable", "NOT_A_VARIABLE")}, "NAME"),
        ({"map_name": "LEVEL1"}, "map_name"),
        ({"frame_skip": 0}, "frame_skip"),
        ({"screen_resolution": (100, 100)}, "screen_resolution"),
        ({"step_reward": float("nan")}, "step_reward"),
        ({"doom_skill": 7}, "doom_skill"),
        ({"agent_spawn": "somewhere"}, "agent_spawn"),
        ({"scenario": MY_WAY_HOME, "agent_spawn": "random"}, "agent_spawn"),
        ({"scenario": MY_WAY_HOME, "layout": four_rooms_layout()}, "layout"),
        ({"spawn_regions": [(0, 0, -1, 5)]}, "spawn_regions"),
        ({"goal_item": "not a class"}, "goal_item"),
    ],
)
def test_bad_arguments(kwargs, field):
    with pytest.raises(ValueError, match=field):
        DoomEnv(**kwargs)


def test_bad_factory_arguments():
    with pytest.raises(ValueError, match="max_steps"):
        make_doom_env(max_steps=0)
    with pytest.raises(ValueError, match="frame_stack"):
        make_doom_env(frame_stack=0)
    with pytest.raises(ValueError, match="pixels_dtype"):
        make_doom_env(pixels_dtype=torch.float16)
    with pytest.raises(ValueError, match="pixels_dtype"):
        make_doom_env(pixels_dtype=torch.uint8, resize_uint8=False)
    with pytest.raises(ValueError, match="resize_uint8"):
        make_doom_env(fast=True, resize_uint8=False)
    for kwargs, field in (
        ({"max_steps": 0}, "max_steps"),
        ({"frame_stack": 1.5}, "frame_stack"),
        ({"pixels_dtype": torch.int32}, "pixels_dtype"),
        ({"resize_mode": "lanczos"}, "mode"),
        ({"size": 0}, "w"),
    ):
        with pytest.raises(ValueError, match=field):
            DoomStackEnv(**kwargs)


def test_missing_vizdoom_message(monkeypatch):
    monkeypatch.setitem(sys.modules, "vizdoom", None)
    with pytest.raises(ImportError, match=r"pip install 'torchrl-sosf\[doom\]'"):
        DoomEnv()


# ---------------------------------------------------------------------------
# TorchResize
# ---------------------------------------------------------------------------
def test_torch_resize():
    img = torch.randint(0, 256, (2, 120, 160, 3), dtype=torch.uint8)
    hwc = TorchResize(84, layout="HWC")._apply_transform(img)
    assert hwc.shape == (2, 84, 84, 3) and hwc.dtype == torch.uint8
    chw = TorchResize(84)._apply_transform(img.permute(0, 3, 1, 2).float() / 255)
    assert chw.shape == (2, 3, 84, 84) and chw.dtype == torch.float32
    assert (hwc.permute(0, 3, 1, 2).float() / 255 - chw).abs().max() <= 1.5 / 255
    flat = torch.linspace(0, 1, 160).expand(3, 120, 160)
    out = TorchResize(w=40, h=30)._apply_transform(flat)
    assert out.shape == (3, 30, 40)
    assert torch.all(out[..., 1:] >= out[..., :-1])  # a ramp stays a ramp
    with pytest.raises(ValueError, match="mode"):
        TorchResize(84, mode="lanczos")
    with pytest.raises(ValueError, match="layout"):
        TorchResize(84, layout="CWH")
