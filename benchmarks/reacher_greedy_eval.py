"""Greedy goal-reached rate of a trained Reacher run (``examples/train.py env=reacher``).

Loads ``checkpoint.pt``, rebuilds ReacherEnv with the run's env settings and runs the SF model's
greedy policy on the train (or test) goals: from the reset state (one episode per goal, the env
is deterministic) and from starts nudged by 1-5 uniform random actions, as
``benchmarks/reacher_dqn_control.py`` does for stock DQN.

    MUJOCO_GL=egl python benchmarks/reacher_greedy_eval.py runs/<run>/checkpoint.pt
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import os
import pathlib
import sys

# benchmarks/ is no package: _common is found there, also when this file is loaded by path
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import add_seed, make_parser  # noqa: E402

os.environ.setdefault("MUJOCO_GL", "egl")


def _control():
    path = pathlib.Path(__file__).with_name("reacher_dqn_control.py")
    spec = importlib.util.spec_from_file_location("reacher_dqn_control", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def main(argv=None):
    p = make_parser(__doc__)
    p.add_argument("checkpoint")
    p.add_argument("--goals", default="train", choices=("train", "test"))
    p.add_argument("--nudged-episodes", type=int, default=32)
    add_seed(p, 0)
    args = p.parse_args(argv)

    import torch

    from torchrl_sosf.experiments import builders
    from torchrl_sosf.experiments.checkpoint import load_checkpoint
    from torchrl_sosf.experiments.loop import to_config

    torch.set_num_threads(1)
    state = load_checkpoint(args.checkpoint)
    cfg = to_config(state["config"])
    e = cfg.env
    if e.name != "reacher":
        raise SystemExit(f"checkpoint must be a Reacher run, got env.name={e.name!r}")

    # the run's env on the chosen goals; plain (max_restarts=0: no RestartingEnv around it)
    env_cfg = dataclasses.replace(e, goals=args.goals, max_restarts=0)

    def env(batch, seed):
        return builders.make_env(env_cfg, num_envs=batch, seed=seed)

    model = builders.make_model(cfg, env(1, 0))
    model.load_state_dict(state["model"])
    model.eval()
    control = _control()
    ids = control.goal_ids(args.goals)
    k = args.nudged_episodes
    nudged_goals, nudges = control.nudged_episodes(ids, k, args.seed)
    greedy_eval = control.greedy_eval
    r_reset, g_reset = greedy_eval(model, env(len(ids), 1000), ids, torch.zeros(len(ids)), 0)
    r_nudge, g_nudge = greedy_eval(model, env(k, 2000), nudged_goals, nudges, args.seed)
    out = {
        "checkpoint": args.checkpoint,
        "goals": args.goals,
        "frames": state.get("frames"),
        "greedy_reached_reset": r_reset,
        "greedy_return_reset": round(g_reset, 2),
        "greedy_reached_nudged": r_nudge,
        "greedy_return_nudged": round(g_nudge, 2),
    }
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
