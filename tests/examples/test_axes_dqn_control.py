"""``benchmarks/axes_dqn_control.py``: the stock-TorchRL DQN baseline on Axes.

Its metric against closed-form policies (the shortest path reaches every goal, walking up
never reaches a diagonal one), the easy variant's task-id input, the summary's structure,
and one short learning check on the hard train goals.
"""

from __future__ import annotations

import importlib.util
import json
import pathlib

import pytest
import torch


def _control():
    """``benchmarks/axes_dqn_control.py`` as a module (benchmarks/ is not a package)."""
    path = pathlib.Path(__file__).parents[2] / "benchmarks" / "axes_dqn_control.py"
    spec = importlib.util.spec_from_file_location("axes_dqn_control", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def control():
    return _control()


def test_eval_counts_reached_goals(control):
    """Shortest path: every episode reaches its goal within 25 steps (at most 8 moves from
    the 3x3 start, so >= 12 episodes of each of the 16 envs end in 100 steps); always "up":
    no diagonal test goal is on the path, so every episode is truncated."""
    env = control.make_axes_env("hard", "test", "paper", 16, seed=0)
    optimal = lambda td: td.set("action", env.optimal_action(td))  # noqa: E731
    up = lambda td: td.set("action", torch.nn.functional.one_hot(torch.zeros(16).long(), 4))  # noqa: E731
    rate, ret, _ = control.greedy_eval(optimal, env, steps=100)
    assert rate == 1.0 and -8 * 4.5 < ret < 0  # at most 8 moves, each ending < 4.5 from the goal
    assert control.balanced_eval(optimal, env, (4, 5, 6, 7)) == {4: 1.0, 5: 1.0, 6: 1.0, 7: 1.0}
    rate, ret, _ = control.greedy_eval(up, env, steps=100)
    assert rate == 0.0 and ret < -25 * 1.0  # 25 steps, none within one step of its goal
    assert control.balanced_eval(up, env, (4, 5, 6, 7)) == {4: 0.0, 5: 0.0, 6: 0.0, 7: 0.0}


def test_easy_paper_observation_reads_the_task_id(control):
    """Easy R^8 does not say which goal is active: the Q-net reads a one-hot of task_id."""
    env = control.make_axes_env("easy", "test", "paper", 4, seed=0)
    actor = control.make_q_actor(env, "easy", "paper", hidden=64)
    assert list(actor.in_keys) == ["observation", "task_id"]
    td = env.reset()
    same = td.clone().set("observation", td["observation"][:1].expand(4, 8).clone())
    same["task_id"] = torch.tensor([4, 5, 6, 7])  # one state, four tasks: four Q-vectors
    q = actor(same)["action_value"]
    assert not torch.allclose(q[0], q[1])
    contextual = control.make_axes_env("easy", "test", "contextual", 4, seed=0)
    assert list(control.make_q_actor(contextual, "easy", "contextual", 64).in_keys) == [
        "observation"
    ]


@pytest.mark.parametrize("variant", ["hard", "easy"])
def test_script_summary(control, capsys, variant):
    """A tiny run of the CLI: one evaluation per 1,024 frames, rates in [0, 1], a
    JSON summary line that train_dqn's keys fill."""
    out = control.main(
        f"--variant {variant} --frames 3072 --eval-every 1024 --init-random-frames 1024 "
        "--updates-per-batch 4".split()
    )
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-1].startswith("SUMMARY ")
    summary = json.loads(lines[-1][len("SUMMARY ") :])
    assert summary == json.loads(json.dumps(out))
    assert sum(line.startswith("frames ") for line in lines) == 3
    frames = [row[0] for row in summary["curve"]]
    assert frames == [1024, 2048, 3072]
    assert all(0.0 <= row[1] <= 1.0 and row[2] < 0 for row in summary["curve"])
    assert [row[0] for row in summary["curve_balanced"]] == frames
    assert summary["frames_to_80"] in (None, *frames)
    assert summary["final_goal_reached"] == summary["curve"][-1][1]
    assert summary["final_return"] == summary["curve"][-1][2]
    assert sorted(summary["final_per_goal"]) == ["4", "5", "6", "7"]
    assert summary["wall_s"] > 0 and summary["settings"]["variant"] == variant


def test_bad_arguments_name_the_field(control):
    with pytest.raises(ValueError, match=r"variant must be one of \('easy', 'hard'\)"):
        control.train_dqn(variant="medium")
    with pytest.raises(ValueError, match=r"frames_per_batch must be a multiple of num_envs"):
        control.train_dqn(frames_per_batch=1000)


def test_dqn_learns_the_hard_train_goals(control):
    """20k frames (epsilon 1 -> 0.1 over them) take the greedy goal-reached rate well
    above the random policy's (~0.1 on this metric); seeds 0-5 gave 0.64 to 1.0."""
    out = control.train_dqn(
        "hard", "train", frames=20_480, seed=0, eval_every=10_240, anneal_frames=20_000, log=None
    )
    assert out["final_goal_reached"] >= 0.5
    assert out["curve_balanced"][-1][1] >= 0.4
