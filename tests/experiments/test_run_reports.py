"""What a run tells its user: the final lines (score and goal-reached rate, also in train.log),
a finished run resumed, the progress bar's end, summary.json's env fields, the early goal rate."""

from __future__ import annotations

import csv
import json
import logging
import math
from pathlib import Path

from tiny_runs import set_fields

from torchrl_sosf.experiments.cli import run_from_cli
from torchrl_sosf.experiments.config import TrainConfig, settings
from torchrl_sosf.experiments.loop import run

logging.getLogger("torchrl").setLevel(logging.WARNING)


def _cfg(out: Path, **overrides) -> TrainConfig:
    cfg = TrainConfig()
    cfg.output_dir, cfg.progress, cfg.logger.backend = str(out), False, "none"
    cfg.env.num_envs, cfg.collector.frames_per_batch = 16, 128
    cfg.collector.total_frames, cfg.collector.init_random_frames = 1024, 256
    cfg.optim.updates_per_batch, cfg.optim.batch_size = 2, 32
    # 30 greedy steps of 4 envs: each ends an episode (time limit 25)
    cfg.eval.interval_frames, cfg.eval.num_envs, cfg.eval.steps = 0, 4, 30
    cfg.metric_window = 300
    set_fields(cfg, overrides)
    return cfg


def _percent(rate: float) -> str:
    return f"{100 * rate:.1f} %"


def test_the_final_line_gives_the_goal_rates_and_goes_into_train_log(tmp_path, capsys):
    run_from_cli(_cfg(tmp_path))
    out = capsys.readouterr().out
    summary = json.loads((tmp_path / "summary.json").read_text())
    train, greedy = summary["goal_reached_last_window"], summary["eval_goal_reached"]
    assert math.isfinite(train) and math.isfinite(greedy)
    (line,) = [x for x in out.splitlines() if x.startswith("score: ")]
    assert "over the last 300 steps" in line
    assert f"goal reached: {_percent(train)} of the episodes" in line
    assert f"(greedy eval: {_percent(greedy)})" in line
    assert "results written to" in out
    log = (tmp_path / "train.log").read_text()
    assert line in log and "results written to" in log


def test_a_run_shorter_than_its_window_says_how_many_steps_its_score_covers(tmp_path, capsys):
    run_from_cli(_cfg(tmp_path, metric_window=5000))  # 1,024 frames: 1,024 steps scored
    (line,) = [x for x in capsys.readouterr().out.splitlines() if x.startswith("score: ")]
    assert "over all 1,024 steps of the run (metric_window=5,000)" in line
    assert "5,000 steps" not in line and "last 5000" not in line
    assert "in the last 64 steps of each env" in line  # 1,024 frames / 16 envs
    assert json.loads((tmp_path / "summary.json").read_text())["score_steps"] == 1024


def test_resuming_a_finished_run_says_it_is_finished(tmp_path, capsys):
    run_from_cli(_cfg(tmp_path))
    first = [x for x in capsys.readouterr().out.splitlines() if x.startswith("score: ")]
    run_from_cli(_cfg(tmp_path, resume=True))
    out = capsys.readouterr().out
    assert "already finished (1,024 frames, collector.total_frames=1,024): nothing to train" in out
    assert [x for x in out.splitlines() if x.startswith("score: ")] == first
    assert "already finished" in (tmp_path / "train.log").read_text()


def test_the_progress_bar_ends_at_the_last_whole_batch_with_its_percentage(tmp_path, capsys):
    # 600 frames in batches of 128: the collector delivers 5 batches, 640 frames
    result = run(_cfg(tmp_path, progress=True, **{"collector.total_frames": 600}))
    assert result.frames == 640
    bar = capsys.readouterr().err.split("\r")[-1]
    assert "640/640" in bar and "100%" in bar, bar
    assert "/600" not in bar


def test_summary_lists_only_the_fields_of_its_env(tmp_path):
    run(_cfg(tmp_path, **{"collector.total_frames": 256}))
    env = json.loads((tmp_path / "summary.json").read_text())["env"]
    for name in ("scenario", "map_name", "goal_item", "action_repeat", "observation_norm"):
        assert name not in env, name  # Doom and Reacher options
    expected = {
        path.split(".", 1)[1]
        for path, spec in settings().items()
        if path.startswith("env.") and spec.only_env in (None, "axes")
    }
    assert set(env) == expected and {"observation", "arena_scale", "max_steps"} <= expected


def test_the_goal_rate_waits_until_an_episode_could_have_timed_out(tmp_path):
    # batches of 8 steps of each env, time limit 25: until frame 25 x 16 = 400 only episodes
    # that reached the goal can have ended, and their rate alone read 1.0
    run(_cfg(tmp_path, **{"collector.total_frames": 768}))
    with open(tmp_path / "metrics.csv", newline="") as f:
        rows = [(int(r["frames"]), float(r["train/goal_reached"])) for r in csv.DictReader(f)]
    assert [frames for frames, rate in rows if math.isnan(rate)] == [128, 256, 384]
    assert all(0 <= rate < 1 for frames, rate in rows if frames >= 400)
