"""Doom scenarios users bring (issue 16): WAD checks, goals, engine processes, train_doom.py.

The "custom" map of these tests is a third-party-style WAD built here: the four-room
geometry of the generator, without the project's DECORATE goal item, with ammo clips
(class ``Clip``, doomednum 2007) as the map's own pickups and nothing that exits.
"""

from __future__ import annotations

import gc
import json
import os
import signal
import struct
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import pytest
import torch

vizdoom = pytest.importorskip("vizdoom", reason="needs the doom extra")

from torchrl_sosf.envs.doom import DoomEnv, build_textmap, four_rooms_layout  # noqa: E402
from torchrl_sosf.envs.doom.scenario import build_wad_bytes  # noqa: E402

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[2]
FORWARD = 0
CLIP = 2007
LAYOUT = four_rooms_layout()
REGIONS = [tuple(r) for r in ((64, 64, 448, 448), (608, 64, 992, 448))]


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("TORCHRL_SOSF_DOOM_CACHE", str(tmp_path_factory.getbasetemp() / "doom"))


def custom_wad(path: Path, clips=((400.0, 256.0),), map_name: str = "MAP01") -> Path:
    """A PWAD with the four-room geometry, a clip at each of ``clips``, no exit."""
    things = "".join(
        f"thing {{ x = {x:.1f}; y = {y:.1f}; type = {CLIP}; skill1 = true; skill2 = true; "
        f"skill3 = true; skill4 = true; skill5 = true; single = true; }}\n"
        for x, y in clips
    )
    textmap = build_textmap(LAYOUT) + "\n" + things
    path.write_bytes(
        build_wad_bytes([(map_name, b""), ("TEXTMAP", textmap.encode()), ("ENDMAP", b"")])
    )
    return path


def _act(env, td, a: int = FORWARD):
    td = td.clone(False)
    td["action"] = torch.nn.functional.one_hot(torch.tensor(a), 4).bool()
    return env.step(td)["next"]


def _children(pid: int) -> list[int]:
    out = []
    for p in os.listdir("/proc"):
        if p.isdigit():
            try:
                stat = open(f"/proc/{p}/stat").read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(stat[1]) == pid and stat[0] != "Z":
                out.append(int(p))
    return out


def _alive(pid: int) -> bool:
    try:
        return open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _wait_gone(pid: int, seconds: float = 10.0) -> bool:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if not _alive(pid):
            return True
        time.sleep(0.05)
    return False


# ---------------------------------------------------------------------------
# WAD validation: each of these played the IWAD's map, hung or crashed before
# ---------------------------------------------------------------------------
def test_text_file_and_empty_file_are_not_wads(tmp_path):
    text = tmp_path / "x.wad"
    text.write_text("This is a text file, not a Doom map.\n")
    with pytest.raises(ValueError, match=r"x\.wad: scenario is not a WAD file \(header b'This'"):
        DoomEnv(text)
    empty = tmp_path / "empty.wad"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match=r"empty\.wad: scenario is not a WAD file \(0 bytes"):
        DoomEnv(empty)


def test_broken_lump_directory(tmp_path):
    good = custom_wad(tmp_path / "good.wad").read_bytes()
    magic, count, table = struct.unpack("<4sii", good[:12])
    bad = tmp_path / "bad_dir.wad"
    bad.write_bytes(struct.pack("<4sii", magic, count + 50, table) + good[12:])
    with pytest.raises(ValueError, match=r"bad_dir\.wad: scenario: broken lump directory \(53"):
        DoomEnv(bad)
    lump = tmp_path / "bad_lump.wad"  # TEXTMAP's size points past the end of the file
    data = bytearray(good)
    struct.pack_into("<i", data, table + 16 + 4, 10**7)
    lump.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"lump 1 \('TEXTMAP'\) lies outside the file"):
        DoomEnv(lump)


def test_missing_map_lists_the_maps(tmp_path):
    wad = custom_wad(tmp_path / "m.wad", map_name="MAP03")
    with pytest.raises(
        ValueError, match=r"m\.wad: map_name 'MAP01' is not in this WAD; its maps: MAP03"
    ):
        DoomEnv(wad)
    with pytest.raises(ValueError, match="map_name 'MAP07' is not in this WAD; its maps: MAP03"):
        DoomEnv(wad, map_name="MAP07", goal="item")


def test_bad_iwad(tmp_path):
    pwad = custom_wad(tmp_path / "p.wad")
    with pytest.raises(ValueError, match=r"p\.wad: iwad must be an IWAD .* this file is a PWAD"):
        DoomEnv(iwad=pwad)
    # a text file as iwad segfaulted the process: run it in a child to see a clean error
    text = tmp_path / "i.wad"
    text.write_text("not an iwad at all")
    code = f"from torchrl_sosf.envs.doom import DoomEnv\nDoomEnv(iwad={str(text)!r})"
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert proc.returncode == 1, (proc.returncode, proc.stderr[-2000:])
    assert "i.wad: iwad is not a WAD file (header b'not '" in proc.stderr


def test_unknown_goal_item_raises_and_known_one_works(tmp_path):
    wad = custom_wad(tmp_path / "c.wad")
    with pytest.raises(
        ValueError, match=r"goal_item 'Clipp' is not an actor class .*did you mean clip"
    ):
        DoomEnv(wad, goal="item", goal_spawn="random", spawn_regions=REGIONS, goal_item="Clipp")
    with pytest.raises(ValueError, match="goal_item 'NoSuchThing' is not an actor class"):
        DoomEnv(goal_item="NoSuchThing")  # four_rooms summons its goal item


def test_exit_goal_without_exit_warns(tmp_path):
    wad = custom_wad(tmp_path / "c.wad")
    with pytest.warns(UserWarning, match=r"c\.wad: goal='exit' but nothing in MAP01 exits the map"):
        DoomEnv(wad, seed=0).close()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the stock scenarios and four_rooms can exit: silent
        DoomEnv(seed=0).close()
        DoomEnv(vizdoom.scenarios_path + "/my_way_home.wad", seed=0).close()
        DoomEnv(wad, goal="variable:AMMO2", seed=0).close()  # not an exit goal


# ---------------------------------------------------------------------------
# goals and rewards
# ---------------------------------------------------------------------------
def test_goal_spellings():
    for goal, canonical in (
        ("item", "item_count"),
        ("variable:ammo2", ("game_variable", "AMMO2")),
        (("game_variable", "ARMOR"), ("game_variable", "ARMOR")),
    ):
        env = DoomEnv(goal=goal, seed=0)
        try:
            assert env.goal == canonical
        finally:
            env.close()
    with pytest.raises(
        ValueError, match=r"NAME must be a ViZDoom GameVariable \(did you mean AMMO2"
    ):
        DoomEnv(goal="variable:AMMO22")
    with pytest.raises(
        ValueError, match="goal_reward='delta' .* needs goal='item' or 'variable:NAME'"
    ):
        DoomEnv(goal_reward="delta")  # goal="exit" has no variable
    with pytest.raises(
        ValueError, match=r"goal_reward must be a finite number or one of \('fixed', 'delta'\)"
    ):
        DoomEnv(goal_reward="double")


@pytest.mark.parametrize(
    "goal_reward, skill, bonus",
    [("delta", 3, 10.0), ("delta", 1, 20.0), ("fixed", 3, 50.0), (7.5, 3, 7.5)],
)
def test_variable_goal_reward(tmp_path, goal_reward, skill, bonus):
    """The clip in front of the agent gives 10 bullets (20 at doom_skill 1, Doom's double
    ammo): 'delta' pays that, a number or 'fixed' (50) pays itself; the step stays -0.01."""
    wad = custom_wad(tmp_path / "c.wad", clips=((400.0, 256.0),))
    env = DoomEnv(wad, goal="variable:AMMO2", goal_reward=goal_reward, doom_skill=skill, seed=0)
    try:
        td = env.reset()
        env.place_agent(256.0, 256.0, angle=0.0)  # 144 units west of the clip, facing it
        rewards = []
        for _ in range(8):
            td = _act(env, td)
            rewards.append(td["reward"].item())
            if td["done"].item():
                break
        assert td["terminated"].item()
        assert rewards[-1] == pytest.approx(-0.01 + bonus)
        assert all(r == pytest.approx(-0.01) for r in rewards[:-1]) and len(rewards) > 1
    finally:
        env.close()


def test_remove_map_pickups(tmp_path):
    """A random goal item replaces the map's own pickups: no Clip but the summoned one."""
    wad = custom_wad(tmp_path / "c.wad", clips=((100.0, 100.0), (700.0, 100.0), (300.0, 300.0)))
    kwargs = dict(
        goal="item",
        agent_spawn="random",
        goal_spawn="random",
        spawn_regions=REGIONS,
        goal_item="Clip",
        goal_item_radius=20.0,
        objects_info=True,
        seed=0,
    )
    counts = []
    for remove in (False, True):
        env = DoomEnv(wad, remove_map_pickups=remove, **kwargs)
        try:
            env.reset()
            clips = [o for o in env.game.get_state().objects if o.name == "Clip"]
            counts.append(len(clips))
            if remove:
                assert env.wad_path != str(wad)  # a stripped copy, in the cache
                (clip,) = clips
                assert abs(clip.position_x - env.goal_position[0]) < 3.0
        finally:
            env.close()
    assert counts == [4, 1]  # 3 of the map + the summoned one; then the summoned one only
    with pytest.raises(ValueError, match="remove_map_pickups=True .* needs goal_spawn='random'"):
        DoomEnv(wad, goal="item", remove_map_pickups=True)


def test_rarely_used_options():
    """categorical actions, no position, a custom step reward, an explicit iwad."""
    iwad = os.path.join(os.path.dirname(vizdoom.__file__), "freedoom2.wad")
    env = DoomEnv(
        categorical_action_encoding=True, return_position=False, step_reward=-0.5, iwad=iwad, seed=0
    )
    try:
        assert "position" not in env.observation_spec.keys()
        assert env.action_spec.shape == () and env.action_spec.n == 4
        td = env.rollout(3)
        assert td["action"].dtype == torch.int64 and "position" not in td["next"].keys()
        assert td["next", "reward"].flatten().tolist() == [-0.5, -0.5, -0.5]
    finally:
        env.close()


# ---------------------------------------------------------------------------
# engine process: timeouts, process group, files, cleanup
# ---------------------------------------------------------------------------
_HANG_SCRIPT = """
import json, os, sys, time
from torchrl_sosf.envs.doom import DoomEnv, engine
from torchrl_sosf.envs.restart import EnvHangError

def state(pid):
    return open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0]

out = {}
# 1. an engine that never answers: game.init() hangs
real_init = engine.EngineLeash.__init__
engine.EngineLeash.__init__ = lambda self, engine=None, root=None: real_init(self, sys.argv[1], root)
start = time.monotonic()
try:
    DoomEnv(engine_timeout=2.0)
except EnvHangError as err:
    out["init_error"], out["init_s"] = str(err), time.monotonic() - start
engine.EngineLeash.__init__ = real_init
stuck = [int(p) for p in os.listdir("/proc") if p.isdigit() and os.path.exists(f"/proc/{p}/stat")
         and open(f"/proc/{p}/stat").read().rsplit(")", 1)[1].split()[1] == str(os.getpid())]
out["init_pids"], out["init_states"] = stuck, [state(p) for p in stuck]
# 2. a game whose new_episode() never returns
env = DoomEnv(seed=0, engine_timeout=2.0)
game, pid = env.game, env._leash.pid

class Stuck:
    def __getattr__(self, name):
        return getattr(game, name)

    def new_episode(self):
        time.sleep(60)

env.game = Stuck()
try:
    env.reset()
except EnvHangError as err:
    out["reset_error"] = str(err)
out["reset_pid"], out["reset_state"], out["game"] = pid, state(pid), repr(env.game)
env.close()
print(json.dumps(out), flush=True)
"""


def test_engine_timeouts_raise(tmp_path):
    """A hung game.init() / new_episode() raises EnvHangError; the engine dies with us.

    Killing an engine while ViZDoom's init() waits on it segfaults the process, so
    the hung engine is stopped (state T) and killed by the kernel when we exit.
    """
    stuck = tmp_path / "stuck_engine"
    stuck.write_text("#!/bin/sh\nexec sleep 300\n")
    stuck.chmod(0o755)
    proc = subprocess.run(
        [sys.executable, "-c", _HANG_SCRIPT, str(stuck)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-3000:])
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert "game.init() took more than engine_timeout=2.0 s" in out["init_error"]
    assert out["init_s"] < 30
    assert len(out["init_pids"]) == 1 and out["init_states"] == ["T"]
    assert "new_episode() took more than engine_timeout=2.0 s" in out["reset_error"]
    assert out["reset_state"] == "T" and out["game"] == "None"
    for pid in out["init_pids"] + [out["reset_pid"]]:
        assert _wait_gone(pid), f"engine {pid} outlived its parent"


def test_engine_process_group_close_and_gc():
    env = DoomEnv(seed=0)
    pid = env._leash.pid
    assert pid in _children(os.getpid())
    assert os.getpgid(pid) == pid != os.getpgid(0)  # its own process group
    scratch = env._leash.scratch
    env.close()
    assert _wait_gone(pid) and not os.path.exists(scratch)
    env = DoomEnv(seed=0)
    pid, scratch = env._leash.pid, env._leash.scratch
    del env
    gc.collect()
    assert _wait_gone(pid) and not os.path.exists(scratch)


def test_no_files_in_the_working_directory(tmp_path):
    code = "from torchrl_sosf.envs.doom import DoomEnv\nenv = DoomEnv(seed=0)\nenv.rollout(3)\nenv.close()\n"
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert sorted(os.listdir(tmp_path)) == []  # no _vizdoom.ini, no _vizdoom/


def test_sigkill_parent_leaves_no_orphan(tmp_path):
    code = textwrap.dedent(
        """
        import time
        from torchrl_sosf.envs.doom import DoomEnv
        env = DoomEnv(seed=0)
        env.rollout(2)
        print("ready", flush=True)
        time.sleep(300)
        """
    )
    parent = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, cwd=tmp_path
    )
    try:
        assert parent.stdout.readline().strip() == "ready"
        engines = [
            p for p in _children(parent.pid) if "vizdoom" in open(f"/proc/{p}/cmdline").read()
        ]
        assert len(engines) == 1
    finally:
        parent.send_signal(signal.SIGKILL)
        parent.wait(30)
    assert _wait_gone(engines[0]), "the ViZDoom engine outlived its SIGKILLed parent"


# ---------------------------------------------------------------------------
# train_doom.py on a custom WAD
# ---------------------------------------------------------------------------
TINY = [
    "preset=cpu",
    "collector.total_frames=256",
    "collector.frames_per_batch=64",
    "collector.init_random_frames=192",
    "optim.updates_per_batch=1",
    "buffer.size=512",
    "eval.steps=20",
    "progress=false",
]


def test_train_doom_custom_wad(tmp_path, train_doom):
    wad = custom_wad(tmp_path / "my_map.wad", clips=((256.0, 400.0), (800.0, 256.0)))
    out = tmp_path / "run"
    regions = "[[64,64,448,448],[608,64,992,448]]"
    proc = train_doom(
        *TINY,
        f"env.scenario={wad}",
        "env.goal=variable:AMMO2",
        "env.goal_reward=delta",
        "env.agent_spawn=random",
        f"env.spawn_regions={regions}",
        f"output_dir={out}",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 256
    env = summary["env"]
    assert env["scenario"] == str(wad) and env["goal"] == "variable:AMMO2"
    assert env["goal_reward"] == "delta" and env["spawn_regions"][1] == [608, 64, 992, 448]
    config = (out / "config.yaml").read_text()
    assert f"scenario: {wad}" in config and "goal: variable:AMMO2" in config


@pytest.mark.slow
def test_train_doom_cpu_preset_trains_on_a_map_of_ones_own(tmp_path, train_doom):
    """Issue 34: a user's map with preset=cpu as it is, no spawn regions (the map's own
    spawn and clips): its spawn curriculum has no goal to place and leaves the run alone
    (it raised ``max() arg is an empty sequence`` before the first batch)."""
    wad = custom_wad(tmp_path / "my_map.wad", clips=((256.0, 400.0), (800.0, 256.0)))
    out = tmp_path / "run"
    proc = train_doom(
        "preset=cpu",
        f"env.scenario={wad}",
        "env.goal=variable:AMMO2",
        "collector.total_frames=2048",  # a few thousand frames: updates from frame 1024 on
        "collector.init_random_frames=1024",
        "optim.updates_per_batch=1",
        "buffer.size=2048",
        "eval.steps=50",
        "progress=false",
        f"output_dir={out}",
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 2048 and summary["updates"] > 0
    env = summary["env"]
    assert env["scenario"] == str(wad) and env["spawn_regions"] is None
    assert env["goal_distance_start"] == 192.0  # the preset's curriculum stayed on
    assert env["agent_spawn"] is None and env["goal_spawn"] is None  # the map's own spawns


def test_train_doom_bad_scenario_keys(tmp_path, train_doom):
    proc = train_doom(*TINY, "env.scenarioo=x.wad")  # unknown key
    assert proc.returncode != 0 and "scenarioo" in proc.stderr
    text = tmp_path / "x.wad"
    text.write_text("not a map")
    proc = train_doom(*TINY, f"env.scenario={text}")
    assert proc.returncode == 2 and "scenario is not a WAD file" in proc.stderr
    expected = f"env.scenario must be 'four_rooms' or the path of a WAD file, got '{text}'"
    assert expected in proc.stderr
    proc = train_doom(*TINY, "env.goal=treasure")
    assert proc.returncode != 0 and "env.goal must be one of 'exit', 'item'" in proc.stderr


def test_builder_passes_the_scenario(tmp_path):
    from torchrl_sosf.experiments import builders
    from torchrl_sosf.experiments.config import DoomEnvConfig

    wad = custom_wad(tmp_path / "b.wad")
    cfg = DoomEnvConfig(
        num_envs=1,
        max_steps=7,
        scenario=str(wad),
        goal="variable:AMMO2",
        goal_reward="delta",
        agent_spawn="random",
        spawn_regions=[list(r) for r in REGIONS],
        min_goal_distance=64.0,
    )
    env = builders.make_env(cfg, seed=0)
    try:
        game = env.base_env
        assert game.wad_path == str(wad) and game.goal == ("game_variable", "AMMO2")
        assert game.goal_reward == "delta" and game.agent_spawn == "random"
        assert game.spawn_regions[1].x0 == 608 and game.min_goal_distance == 64.0
        assert env.reset()["pixels"].shape == (12, 84, 84)
    finally:
        env.close()


# ---------------------------------------------------------------------------
# The scenario registry: a built-in scenario is one entry of SCENARIOS
# ---------------------------------------------------------------------------
@pytest.fixture
def small_rooms(monkeypatch):
    """A built-in scenario of four 256-unit rooms, registered for one test only."""
    from torchrl_sosf.envs.doom import SCENARIOS, BuiltinScenario

    entry = BuiltinScenario(
        four_rooms_layout,
        defaults={"room_size": 256, "door_width": 96, "spawn_margin": 56},
        options=("door_mode",),
    )
    monkeypatch.setitem(SCENARIOS, "small_rooms", entry)  # removed after the test
    return entry


def test_a_new_builtin_scenario_is_one_registry_entry(small_rooms, tmp_path):
    """One SCENARIOS entry, nothing else: the config accepts the name (and its door_mode),
    names it among the allowed values, and builders.make_env plays its generated map."""
    import dataclasses

    from torchrl_sosf.envs.doom import generate_four_rooms_wad
    from torchrl_sosf.experiments import builders
    from torchrl_sosf.experiments.config import ConfigError, DoomEnvConfig, TrainConfig, validate

    cfg = DoomEnvConfig(num_envs=1, max_steps=7, scenario="small_rooms", door_mode="open")
    validate(TrainConfig(env=cfg))
    wad = str(tmp_path / "none.wad")
    for bad, message in (
        (
            {"scenario": wad},
            "door_mode must be 'raise' unless env.scenario is 'four_rooms' or 'small_rooms'",
        ),
        (
            {"scenario": wad, "door_mode": "raise"},
            "env.scenario must be 'four_rooms', 'small_rooms' or the path of an existing .wad file",
        ),
        ({"map_name": "E1M1"}, "env.map_name must be like 'MAP01', got"),
    ):
        with pytest.raises(ConfigError, match=message):
            validate(TrainConfig(env=dataclasses.replace(cfg, **bad)))
    with pytest.raises(
        ValueError, match=r"scenario must be one of \('four_rooms', 'small_rooms'\)"
    ):
        DoomEnv("tiny_rooms")
    env = builders.make_env(cfg, seed=0)
    try:
        game = env.base_env
        layout = small_rooms.layout(door_mode="open")
        assert game.layout == layout and layout.room_size == 256
        assert game.wad_path == str(generate_four_rooms_wad(layout=layout))  # its own map
        assert game.agent_spawn == game.goal_spawn == "random"
        bounds = layout.bounds  # 544 x 544: the paper's map is 1056 x 1056
        for _ in range(3):
            assert env.reset()["pixels"].shape == (12, 84, 84)
            assert bounds.contains(*game.agent_start[:2]) and bounds.contains(*game.goal_position)
            assert layout.room_of(*game.agent_start[:2]) is not None
    finally:
        env.close()
