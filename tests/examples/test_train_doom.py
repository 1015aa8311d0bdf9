"""Smoke tests of examples/train_doom.py: a few hundred Doom frames, 1-2 updates."""

from __future__ import annotations

import csv
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("vizdoom", reason="needs the doom extra")

import torch  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TINY = [
    "collector.total_frames=256",
    "collector.frames_per_batch=64",
    "collector.init_random_frames=192",  # updates after batches 3 and 4
    "optim.updates_per_batch=1",
    "buffer.size=512",
    "eval.steps=20",
    "progress=false",
]


def test_train_doom_cpu_preset(tmp_path, train_doom):
    out = tmp_path / "run"
    # two games in one DoomBatchEnv
    proc = train_doom("preset=cpu", *TINY, "env.num_envs=2", f"output_dir={out}", timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    # z = 32 second-order conv model with a 3-channel decoder (the newest frame), printed at start
    assert "360,547 parameters" in proc.stdout
    for name in ("metrics.csv", "checkpoint.pt", "summary.json", "config.yaml"):
        assert (out / name).is_file(), name
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert int(rows[-1]["frames"]) == 256 and int(rows[-1]["updates"]) == 2
    assert float(rows[-1]["train/loss_reconstruction"]) > 0
    assert float(rows[-1]["train/loss_q"]) > 0  # the preset's loss.q_td_weight=1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["env"]["name"] == "doom" and summary["model"]["feature_dim"] == 32
    ckpt = torch.load(out / "checkpoint.pt", weights_only=False)
    assert ckpt["model"]["encoder.conv.0.weight"].shape == (16, 12, 8, 8)  # 12 input channels
    assert ckpt["config"]["buffer"]["size"] == 512
    # the preset's frame-once buffer; its checkpoints leave the buffer out (checkpoint_buffer)
    assert ckpt["config"]["buffer"]["frame_once"] is True
    assert ckpt["config"]["checkpoint_buffer"] is False and ckpt["replay_buffer_dir"] is None
    assert not list(out.glob("replay_buffer-*"))
    # the checkpoint probe reads it back: reward predictions and the greedy policy's actions
    probe = _run_bench(
        "doom_checkpoint_probe.py",
        str(out / "checkpoint.pt"),
        "--games=2",
        "--random-steps=10",
        "--eval-steps=5",
        tmp_path=tmp_path,
    )
    report = json.loads(probe.strip().splitlines()[-1])
    assert report["frames"] == 256 and report["goal_distance_limit"] == 192.0
    shares = report["greedy_action_share"]
    assert list(shares) == ["forward", "turn_left", "turn_right", "use"]
    assert sum(shares.values()) == pytest.approx(1.0, abs=0.01)
    assert (
        report["predicted_reward_other_steps"]["steps"]
        + report["predicted_reward_goal_steps"]["steps"]
        == 20
    )
    assert len(report["greedy_q_mean_per_action"]) == 4
    # the per-outcome split counts only the steps of ended episodes
    split = report["greedy_reached_steps"]["steps"] + report["greedy_timed_out_steps"]["steps"]
    assert split <= 2 * 5 - report["greedy_goals_reached"]
    if report["greedy_episodes_ended"] == 0:
        assert split == 0 and report["greedy_timed_out_steps"]["q"] is None
    # the policy near the goal, epsilon-greedy: with epsilon 1 all 4 actions show up in 80
    # steps (missing one has probability ~4 * 0.75^80, about 4e-10)
    probe = _run_bench(
        "doom_checkpoint_probe.py",
        str(out / "checkpoint.pt"),
        "--games=2",
        "--random-steps=1",
        "--eval-steps=40",
        "--greedy-spawn=near",
        "--epsilon=1.0",
        tmp_path=tmp_path,
    )
    report = json.loads(probe.strip().splitlines()[-1])
    assert (report["greedy_spawn"], report["greedy_epsilon"]) == ("near", 1.0)
    assert all(share > 0 for share in report["greedy_action_share"].values())
    assert report["greedy_episodes_ended"] >= 0


def test_cpu_preset_is_the_documented_design():
    """preset=cpu: 4 games, the spawn curriculum, the newest-frame decoder; the `paper`
    preset keeps the paper's spawns (no curriculum) and its model as it was."""
    from omegaconf import OmegaConf

    presets = ROOT / "examples" / "configs" / "preset"
    cpu, paper = (
        OmegaConf.to_container(OmegaConf.load(presets / f"{p}.yaml")) for p in ("cpu", "paper")
    )
    assert cpu["env"]["num_envs"] == 4 and cpu["model"]["reconstruct"] == "newest"
    assert cpu["env"]["goal_distance_start"] == 192.0
    assert cpu["env"]["goal_distance_frames"] < cpu["collector"]["total_frames"]
    assert "goal_distance_start" not in paper["env"] and "model" not in paper
    # the goal's reward is learnable: a black terminal frame and goal steps in every batch
    assert cpu["env"]["terminal_frame"] == "black" and cpu["buffer"]["terminal_fraction"] > 0
    assert "terminal_frame" not in paper["env"] and "terminal_fraction" not in paper["buffer"]
    # loss_q trains the encoder in the cpu preset; the paper preset keeps the paper's routing
    assert cpu["loss"] == {"q_td_weight": 1.0, "double_q": True, "gamma": 0.95}
    assert "loss" not in paper
    # both store each frame once (FrameOnceReplayBuffer: the same samples, 1/7 the memory)
    assert cpu["buffer"]["frame_once"] and paper["buffer"]["frame_once"]


def test_compose_config_gives_the_resolved_presets():
    """compose_config composes as train_doom.py does: the preset over the defaults, its
    model choice, a model= override and dotted overrides on top (what the benchmarks use)."""
    from torchrl_sosf.experiments.cli import compose_config

    configs = ROOT / "examples" / "configs"
    cpu = compose_config(configs, "train_doom", [])  # preset=cpu is the default
    assert (cpu.env.name, cpu.model.feature_dim, cpu.model.reconstruct) == ("doom", 32, "newest")
    assert (cpu.loss.gamma, cpu.buffer.terminal_fraction, cpu.device) == (0.95, 0.125, "cpu")
    linear = compose_config(configs, "train_doom", ["preset=cpu", "model=doom_cpu_linear"])
    assert (linear.model.name, linear.model.feature_dim, linear.env.num_envs) == ("linear", 64, 4)
    paper = compose_config(configs, "train_doom", ["preset=paper", "seed=2"])
    assert (paper.model.feature_dim, paper.model.z_factor, paper.seed) == (256, 8, 2)
    assert (paper.target.period_frames, paper.env.goal_distance_start) == (25_000, None)


def test_train_doom_resumes_in_chunks(tmp_path, train_doom):
    """A run in two chunks: the second continues the first with resume=true (the way
    the 90-minute cpu run can be split), curriculum on; checkpoint_buffer=true: the
    second chunk replays the first one's buffer and updates from its first batch."""
    out = tmp_path / "run"
    common = ["preset=cpu", *TINY, "env.num_envs=2", f"output_dir={out}", "checkpoint_buffer=true"]
    first = train_doom(*common, "collector.total_frames=192", timeout=120)
    assert first.returncode == 0, first.stderr[-3000:]
    second = train_doom(*common, "collector.total_frames=256", "resume=true", timeout=120)
    assert second.returncode == 0, second.stderr[-3000:]
    assert "resumed from" in second.stdout and "at frame 192" in second.stdout
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert [int(r["frames"]) for r in rows] == [64, 128, 192, 256]
    assert int(rows[-1]["updates"]) == 2


def _folder_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def _printed_estimate(stdout: str) -> int:
    """The bytes of the run's "disk: the run folder will take about N MB" line."""
    match = re.search(r"disk: the run folder will take about ([\d.,]+) (GB|MB|kB) ", stdout)
    assert match, stdout[-2000:]
    return int(float(match[1].replace(",", "")) * {"GB": 1e9, "MB": 1e6, "kB": 1e3}[match[2]])


# 512 frames into a 1,024-transition frame-once buffer: its dump is ~11 MB (512 frames of
# 21,168 bytes), checkpoint.pt ~5.4 MB (the z=32 model, its target and Adam's moments)
SIZED = [*TINY, "collector.total_frames=512", "buffer.size=1024", "env.num_envs=2"]
SMALL_FOLDER = 8_000_000  # bytes: checkpoint.pt and logs, no buffer


def test_preset_run_folder_holds_no_buffer(tmp_path, train_doom):
    """preset=cpu (checkpoint_buffer=false): a 512-frame try leaves a folder under 8 MB,
    no replay-buffer dump in it, and the estimate printed before the first frame is
    within a factor 1.5 of it."""
    out = tmp_path / "run"
    proc = train_doom("preset=cpu", *SIZED, f"output_dir={out}", timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert not list(out.glob("replay_buffer-*"))
    ckpt = torch.load(out / "checkpoint.pt", weights_only=False)
    assert ckpt["replay_buffer_dir"] is None and "no replay buffer" in proc.stdout
    size = _folder_bytes(out)
    assert size < SMALL_FOLDER
    assert size / 1.5 < _printed_estimate(proc.stdout) < size * 1.5
    # printed before the first frame: it comes before the first batch's log lines
    assert proc.stdout.index("disk: the run folder") < proc.stdout.index("results written")


def test_checkpoint_buffer_true_keeps_the_buffer(tmp_path, train_doom):
    """checkpoint_buffer=true: the frame-once dump (frames beside the transitions) is in
    the folder, which is then over the bound of the preset's; the estimate counts it."""
    out = tmp_path / "run"
    proc = train_doom("preset=cpu", *SIZED, "checkpoint_buffer=true", f"output_dir={out}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len(list(out.glob("replay_buffer-*/frame_once.json"))) == 1
    ckpt = torch.load(out / "checkpoint.pt", weights_only=False)
    assert ckpt["replay_buffer_dir"] is not None
    size = _folder_bytes(out)
    assert size > SMALL_FOLDER + 8_000_000  # the buffer's 512 frames: ~11 MB
    assert size / 1.5 < _printed_estimate(proc.stdout) < size * 1.5
    assert "replay buffer 12.3 MB: 512 transitions" in proc.stdout


def test_resume_without_buffer_refills_it(tmp_path, train_doom):
    """A resume from a checkpoint without the buffer (the preset's) says so, refills the
    buffer and updates again once it holds collector.init_random_frames=192 transitions:
    no update at frames 256 and 320, one at 384."""
    out = tmp_path / "run"
    common = ["preset=cpu", *TINY, "env.num_envs=2", f"output_dir={out}"]
    first = train_doom(*common, "collector.total_frames=192", timeout=120)
    assert first.returncode == 0, first.stderr[-3000:]
    second = train_doom(*common, "collector.total_frames=384", "resume=true", timeout=120)
    assert second.returncode == 0, second.stderr[-3000:]
    assert "resumed from" in second.stdout and "at frame 192" in second.stdout
    assert "the checkpoint holds no replay buffer" in second.stdout
    assert "updates resume at frame 384" in second.stdout
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert [int(r["frames"]) for r in rows] == [64, 128, 192, 256, 320, 384]
    assert [int(r["updates"]) for r in rows] == [0, 0, 1, 1, 1, 2]


def test_train_doom_linear_model_choice(tmp_path, train_doom):
    """preset=cpu model=doom_cpu_linear: the 3-layer encoder, no Lambda head; a linear
    model explores with ez_greedy too (it needs no Lambda)."""
    out = tmp_path / "run"
    proc = train_doom(
        "preset=cpu",
        "model=doom_cpu_linear",
        *TINY,
        "collector.init_random_frames=128",
        "exploration.kind=ez_greedy",
        f"output_dir={out}",
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    ckpt = torch.load(out / "checkpoint.pt", weights_only=False)
    assert ckpt["config"]["model"]["beta"] == 0.0
    assert ckpt["config"]["exploration"]["kind"] == "ez_greedy"
    assert "encoder.conv.4.weight" in ckpt["model"]  # third conv layer
    assert not any(k.startswith("lambda_head") for k in ckpt["model"])


def test_builder_makes_stack_env(monkeypatch, tmp_path):
    """Training uses DoomStackEnv: the transform stack's uint8 observations, built in the env."""
    from torchrl_sosf.envs import RestartingEnv
    from torchrl_sosf.envs.doom import DoomStackEnv
    from torchrl_sosf.experiments import builders
    from torchrl_sosf.experiments.config import DoomEnvConfig

    monkeypatch.setenv("TORCHRL_SOSF_DOOM_CACHE", str(tmp_path / "doom_cache"))
    env = builders.make_env(DoomEnvConfig(num_envs=1, max_steps=7), seed=3)
    try:
        # the game runs inside a RestartingEnv (a crashed ViZDoom process is rebuilt)
        assert isinstance(env, RestartingEnv) and isinstance(env.base_env, DoomStackEnv)
        game = env.base_env
        assert game.max_steps == 7 and game.pixels_dtype == torch.uint8
        assert env.reset()["pixels"].shape == (12, 84, 84)
    finally:
        env.close()


def test_builder_passes_the_terminal_frame(monkeypatch, tmp_path):
    """env.terminal_frame reaches every game of the batched env (and its default is last)."""
    from torchrl_sosf.experiments import builders
    from torchrl_sosf.experiments.config import DoomEnvConfig

    monkeypatch.setenv("TORCHRL_SOSF_DOOM_CACHE", str(tmp_path / "doom_cache"))
    assert DoomEnvConfig().terminal_frame == "last"
    env = builders.make_env(DoomEnvConfig(num_envs=2, terminal_frame="black"), seed=3)
    try:
        assert [g.terminal_frame for g in env.base_env.games] == ["black", "black"]
    finally:
        env.close()


def test_builder_passes_the_door_mode(monkeypatch, tmp_path):
    """env.door_mode reaches every game's layout (default: the paper's closing doors);
    another map than the generated one refuses it by name."""
    from torchrl_sosf.envs.doom import DOOR_MODES
    from torchrl_sosf.experiments import builders
    from torchrl_sosf.experiments.config import (
        ConfigError,
        DoomEnvConfig,
        TrainConfig,
        _settings,
        validate,
    )

    monkeypatch.setenv("TORCHRL_SOSF_DOOM_CACHE", str(tmp_path / "doom_cache"))
    assert DoomEnvConfig().door_mode == "raise"
    assert _settings(TrainConfig)["env.door_mode"].choices == DOOR_MODES  # one list of modes
    env = builders.make_env(DoomEnvConfig(num_envs=2, door_mode="none"), seed=3)
    try:
        assert [g.layout.door_mode for g in env.base_env.games] == ["none", "none"]
    finally:
        env.close()
    cfg = TrainConfig(env=DoomEnvConfig(door_mode="none", scenario="my_map.wad"))
    with pytest.raises(ConfigError, match="env.door_mode must be 'raise' unless env.scenario"):
        validate(cfg)
    cfg = TrainConfig(env=DoomEnvConfig(door_mode="slide"))
    with pytest.raises(ConfigError, match="env.door_mode must be one of"):
        validate(cfg)


def _run_bench(name: str, *args: str, tmp_path: Path) -> str:
    env = dict(
        os.environ,
        PYTHONWARNINGS="ignore",
        OMP_NUM_THREADS="1",
        TORCHRL_SOSF_DOOM_CACHE=str(tmp_path / "doom_cache"),
    )
    proc = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / name), *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


@pytest.mark.slow
def test_doom_random_exploration_runs(tmp_path):
    """The random-exploration diagnostic: one step never leaves the spawn room (the spawn
    regions keep 64 units from the walls); the path-metric spawns and doorways run too."""
    out = _run_bench(
        "doom_random_exploration.py",
        *("--episodes", "3", "--steps", "1", "--mu", "2", "--metric", "path", "--limit", "300"),
        *("--door-mode", "none"),
        tmp_path=tmp_path,
    )
    assert "3 episodes of 1 steps, metric path, limit 300.0, doors none" in out
    rows = [line for line in out.splitlines() if line.startswith("| uniform") or "ez mu=2" in line]
    assert len(rows) == 2
    for row in rows:
        reached, left, rooms = (cell.strip() for cell in row.split("|")[2:5])
        assert (left, rooms) == ("0%", "1.00") and reached in ("0%", "33%", "67%", "100%")


@pytest.mark.slow
def test_bench_doom_env_runs(tmp_path):
    out = _run_bench(
        "bench_doom_env.py",
        *("--steps", "30", "--repeats", "1", "--num-envs", "2", "--batch-steps", "30"),
        tmp_path=tmp_path,
    )
    assert "| make_doom_env(fast=True, pixels_dtype=torch.uint8) |" in out
    assert "make_doom_env (reference stack) / raw make_action:" in out
    # the batched part: the env with its games at once and one after the other, the two baselines
    for row in ("raw 2 games, same task, ", "DoomBatchEnv(2, pixels_dtype=torch.uint8, threads=1)"):
        assert f"| {row}" in out
    assert out.count("target >= 0.85x") == 3


@pytest.mark.slow
def test_bench_doom_training_runs(tmp_path):
    """The end-to-end benchmark trains the SF agent and the DQN control and compares them."""
    out = _run_bench(
        "bench_doom_training.py",
        *("--frames", "256", "--init-frames", "128", "--repeats", "1"),
        *("--variants", "sf", "sf_subpixel", "dqn"),
        *("--override", "env.num_envs=2", "eval.num_envs=2", "eval.steps=20", "buffer.size=512"),
        tmp_path=tmp_path,
    )
    assert "Doom training benchmark: preset=cpu, 256 frames per run (128 random first)" in out
    rows = [line for line in out.splitlines() if line.startswith(("| sf", "| dqn |"))]
    assert [r.split(" |")[0] for r in rows] == ["| sf", "| sf_subpixel", "| dqn"]
    assert rows[-1].endswith("| 1.00x (1.00-1.00) |")
    assert "sf / dqn: " in out and "sf_subpixel / dqn: " in out and "target >= 0.8x" in out


@pytest.mark.slow
def test_bench_doom_learner_runs(tmp_path):
    out = _run_bench(
        "bench_doom_learner.py",
        "--presets",
        "cpu",
        "--frames",
        "64",
        "--warmup",
        "0",
        "--updates",
        "1",
        "--variants",
        "",
        "loss.n_steps=8",  # its buffer gets the n-step entries that loss_q reads
        "--dqn-control",  # the DQN control's update in the same rounds
        "--profile",
        "1",
        tmp_path=tmp_path,
    )
    assert "| cpu | second_order z=32 z_factor=2 | 360,547 | 32 | joint | as is |" in out
    assert "| joint | loss.n_steps=8 |" in out
    assert "| DQNLoss | DQN control (--dqn-net sf) |" in out
    assert "time per update / DQN control's: median (min-max) |" in out
    # the profile names the parts and the layers (the encoder's first conv on s and s')
    assert "| forward: encoder (online) |" in out and "| forward: decoder |" in out
    assert "| [64, 12, 84, 84] [16, 12, 8, 8] [16] | encoder conv.0 |" in out


@pytest.mark.slow
def test_doom_dqn_control_runs(tmp_path):
    """The stock-DQN control trains and evaluates on the preset=cpu env and budget."""
    out = _run_bench(
        "doom_dqn_control.py",
        "--final-eval-steps=21",  # 3 episodes of 7 steps per game, at least
        "--final-eval-games=2",
        "--final-eval-seeds",
        "0",
        "1",
        "--",
        "env.max_steps=7",
        "collector.total_frames=384",
        "collector.init_random_frames=256",
        "eval.interval_frames=192",
        "eval.steps=20",
        "buffer.size=512",
        "env.num_envs=2",
        "loss.n_steps=3",  # MultiStep on each batch
        "exploration.kind=ez_greedy",  # held random actions, as an SF run with this kind
        tmp_path=tmp_path,
    )
    lines = out.strip().splitlines()
    settings = json.loads(lines[0].removeprefix("settings "))
    assert settings["n_steps"] == 3 and settings["exploration"] == "ez_greedy"
    assert settings["terminal_frame"] == "black" and settings["terminal_fraction"] == 0.125
    assert settings["curriculum"] == [192.0, 120000] and settings["net"] == "sf"
    assert settings["gamma"] == 0.95 and settings["double_dqn"] is True  # the preset's loss
    summary = json.loads(lines[-1].removeprefix("summary "))
    # updates from the batch that reaches 256 frames on: 3 batches x 12; evaluations at 192, 384
    assert summary["frames"] == 384 and summary["updates"] == 36
    assert sum(line.startswith("frames ") for line in lines) == 2
    # the final greedy evaluation: 2 games x 2 seeds, each ending >= 3 episodes in 21 steps
    per_seed = summary["final_greedy_per_seed"]
    assert [r["seed"] for r in per_seed] == [0, 1] and all(r["ended"] >= 6 for r in per_seed)
    assert summary["final_greedy_ended"] == sum(r["ended"] for r in per_seed)
    assert 0 <= summary["final_greedy_reached"] <= summary["final_greedy_ended"]


def test_builder_batches_games_in_one_env(monkeypatch, tmp_path):
    """env.num_envs > 1: one DoomBatchEnv (game i seeded seed + i) inside a RestartingEnv."""
    from torchrl_sosf.envs import RestartingEnv
    from torchrl_sosf.envs.doom import DoomBatchEnv, DoomStackEnv
    from torchrl_sosf.experiments import builders
    from torchrl_sosf.experiments.config import DoomEnvConfig

    monkeypatch.setenv("TORCHRL_SOSF_DOOM_CACHE", str(tmp_path / "doom_cache"))
    env = builders.make_env(DoomEnvConfig(num_envs=2, max_steps=7), seed=3)
    single = DoomStackEnv(seed=4, max_steps=7, pixels_dtype=torch.uint8)
    try:
        assert isinstance(env, RestartingEnv) and isinstance(env.base_env, DoomBatchEnv)
        assert env.batch_size == (2,) and env.base_env.max_steps == 7
        # game 1 of the batch is the one-game env seeded seed + 1
        assert torch.equal(env.reset()["pixels"][1], single.reset()["pixels"])
    finally:
        env.close()
        single.close()


def test_spawn_curriculum_config_and_builder(monkeypatch, tmp_path):
    """env.goal_distance_start / goal_distance_frames: validated, and applied to the
    training env's games by builders.apply_spawn_curriculum as frames go by."""
    from torchrl_sosf.experiments import builders
    from torchrl_sosf.experiments.config import (
        ConfigError,
        DoomEnvConfig,
        TrainConfig,
        validate,
    )

    def cfg(**env):
        return TrainConfig(env=DoomEnvConfig(num_envs=1, max_steps=7, **env))

    validate(cfg(goal_distance_start=200.0, goal_distance_frames=1000))
    for env, field in (
        ({"goal_distance_frames": 5}, "env.goal_distance_frames must be 0 unless"),
        ({"goal_distance_start": 200.0}, "env.goal_distance_frames must be >= 1"),
        ({"goal_distance_start": 50.0, "goal_distance_frames": 9}, "env.min_goal_distance"),
        (
            {"goal_distance_start": 200.0, "goal_distance_frames": 9, "parallel": True},
            "collector.backend",
        ),
    ):
        with pytest.raises(ConfigError, match=field):
            validate(cfg(**env))
    monkeypatch.setenv("TORCHRL_SOSF_DOOM_CACHE", str(tmp_path / "doom_cache"))
    c = DoomEnvConfig(num_envs=2, max_steps=7, goal_distance_start=200.0)
    c.goal_distance_frames = 1000
    env = builders.make_env(c, seed=0)
    try:
        assert builders.apply_spawn_curriculum(c, env, 0) == 200.0
        assert env.base_env.max_goal_distance == 200.0
        mid = builders.apply_spawn_curriculum(c, env, 500)
        assert 200.0 < mid < 1400.0 and env.base_env.games[1].max_goal_distance == mid
        assert builders.apply_spawn_curriculum(c, env, 1000) is None
        assert env.base_env.max_goal_distance is None
    finally:
        env.close()
    # env.goal_distance_metric=path: the games measure the walk through the doors, and
    # the curriculum grows to the longest such walk between two spawn-region corners
    with pytest.raises(ConfigError, match="env.goal_distance_metric must be one of"):
        validate(cfg(goal_distance_metric="manhattan"))
    c.goal_distance_metric = "path"
    env = builders.make_env(c, seed=0)
    try:
        game = env.base_env.games[0]
        assert game.goal_distance_metric == "path"
        corners = [(x, y) for r in game.spawn_regions for x in (r.x0, r.x1) for y in (r.y0, r.y1)]
        full = max(game.layout.path_distance(a, b) for a in corners for b in corners)
        assert full > 1380.0  # the straight line across the map is 1,312
        mid = builders.apply_spawn_curriculum(c, env, 500)
        assert mid == pytest.approx(200.0 + (full - 200.0) / 2)
    finally:
        env.close()
