"""What a Doom checkpoint has learned: the reward at the goal, and what its greedy policy does.

Probes of ``runs/<run>/checkpoint.pt`` (``examples/train_doom.py``):

0. **Reward fit on the replay buffer** saved with the checkpoint (if its folder is there):
   the model's predicted reward ``r(phi(s'))`` of every stored goal step (reward > 1) and of
   ``--buffer-others`` other stored steps drawn at random.
1. **Reward fit on fresh play.** Random play with the goal spawned near the agent (the spawn
   curriculum's first limit, ``env.goal_distance_start``, else the full map), and the
   model's predicted reward ``r(phi(s'))`` of every step, split into goal steps (reward
   > 1) and the others. A model whose reward never learned the goal predicts ~-0.01 at
   the goal steps too (the `preset=cpu` run with the old terminal frame: -0.0095).
2. **Greedy policy.** ``eval_steps`` greedy steps on the full task (``--greedy-spawn
   near``: with the goal spawned near the agent, as in probe 1; ``--epsilon``: a random
   action instead of the greedy one with that probability, as in training): the
   goal-reached count and the episodes that ended, the share of each action, and the
   spread of Q over actions and time (a flat Q, the same for every action and state, has
   learned nothing to act on); and, for the non-goal steps of the episodes that reached the
   goal and of those that timed out, the mean chosen Q, its lead over the second-best
   action, its first-order part ``psi^T o`` and the predicted reward ``r(phi(s'))``.

    python benchmarks/doom_checkpoint_probe.py runs/doom_cpu_so_seed0/checkpoint.pt
"""

from __future__ import annotations

import json
import os
import pathlib
import statistics
import sys

# benchmarks/ is no package: _common is found there, also when this file is loaded by path
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import add_seed, make_parser  # noqa: E402


def main(argv=None) -> dict:
    p = make_parser(__doc__)
    p.add_argument("checkpoint")
    p.add_argument("--games", type=int, default=4)
    p.add_argument("--random-steps", type=int, default=1000, help="steps per game, probe 1")
    p.add_argument("--eval-steps", type=int, default=300, help="steps per game, probe 2")
    p.add_argument("--buffer-others", type=int, default=2000)
    p.add_argument(
        "--greedy-spawn",
        choices=("full", "near"),
        default="full",
        help="probe 2: the full task, or the goal near the agent (the curriculum's start)",
    )
    add_seed(p, 7)
    p.add_argument("--epsilon", type=float, default=0.0, help="probe 2: epsilon-greedy (0: greedy)")
    args = p.parse_args(argv)
    if not 0.0 <= args.epsilon <= 1.0:
        p.error(f"--epsilon must be in [0, 1], got {args.epsilon}")

    import torch
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_sosf.envs.doom import ACTIONS
    from torchrl_sosf.experiments import builders
    from torchrl_sosf.experiments.checkpoint import load_checkpoint
    from torchrl_sosf.experiments.loop import to_config

    torch.set_num_threads(1)
    state = load_checkpoint(args.checkpoint)
    cfg = to_config(state["config"])
    if cfg.env.name != "doom":
        raise SystemExit(f"checkpoint must be a Doom run, got env.name={cfg.env.name!r}")
    env = builders.make_env(cfg.env, num_envs=args.games, seed=args.seed)
    model = builders.make_model(cfg, env)
    model.load_state_dict(state["model"])
    model.eval()
    n = args.games
    out: dict = {"checkpoint": args.checkpoint, "frames": state.get("frames")}

    def summary(values):
        if not values:
            return {"steps": 0}
        return {
            "steps": len(values),
            "mean": round(statistics.mean(values), 4),
            "max": round(max(values), 4),
        }

    # 0. reward fit on the stored transitions
    folder = state.get("replay_buffer_dir")
    stored = pathlib.Path(args.checkpoint).parent / folder / "storage" if folder else None
    if stored is not None and stored.is_dir():
        if cfg.buffer.frame_once:  # the frames sit beside the storage: the buffer rebuilds s'
            from torchrl_sosf.experiments.checkpoint import _load_buffer

            buffer = builders.make_replay_buffer(cfg)
            _load_buffer(buffer, stored.parent)
            rows = buffer.storage[:]

            def next_pixels(index: torch.Tensor) -> torch.Tensor:
                return buffer[index]["next", "pixels"]
        else:
            rows = TensorDict.load_memmap(stored)

            def next_pixels(index: torch.Tensor) -> torch.Tensor:
                return rows["next", "pixels"][index]

        rewards = rows["next", "reward"].reshape(-1)
        goal_rows = (rewards > 1).nonzero().squeeze(-1)
        gen = torch.Generator().manual_seed(args.seed)
        others = (rewards <= 1).nonzero().squeeze(-1)
        others = others[torch.randperm(others.numel(), generator=gen)[: args.buffer_others]]

        def predicted(index: torch.Tensor) -> list[float]:
            values: list[float] = []
            if index.numel() == 0:  # e.g. no goal step stored
                return values
            with torch.no_grad():
                for chunk in index.split(256):
                    phi = model.features(next_pixels(chunk))
                    values += model.reward(phi, cfg.model.beta).reshape(-1).tolist()
            return values

        out["buffer_transitions"] = int(rewards.numel())
        out["buffer_reward_goal_steps"] = summary(predicted(goal_rows))
        out["buffer_reward_other_steps"] = summary(predicted(others))
    try:
        # 1. reward fit on random play, the goal near the agent
        limit = builders.apply_spawn_curriculum(cfg.env, env, 0)
        out["goal_distance_limit"] = limit
        gen = torch.Generator().manual_seed(args.seed)
        goal, other = [], []
        td = env.reset()
        with torch.no_grad():
            for _ in range(args.random_steps):
                action = torch.randint(len(ACTIONS), (n,), generator=gen)
                td["action"] = torch.nn.functional.one_hot(action, len(ACTIONS)).bool()
                step, td = env.step_and_maybe_reset(td)
                phi = model.features(step["next", "pixels"])
                predicted = model.reward(phi, cfg.model.beta).reshape(n).tolist()
                for r, r_hat in zip(step["next", "reward"].reshape(n).tolist(), predicted):
                    (goal if r > 1 else other).append(r_hat)

        out["predicted_reward_goal_steps"] = summary(goal)
        out["predicted_reward_other_steps"] = summary(other)

        # 2. the greedy policy on the full task (or, --greedy-spawn near, on the near one)
        if args.greedy_spawn == "full":
            builders.apply_spawn_curriculum(cfg.env, env, cfg.env.goal_distance_frames)
        out["greedy_spawn"], out["greedy_epsilon"] = args.greedy_spawn, args.epsilon
        counts = torch.zeros(len(ACTIONS), dtype=torch.int64)
        values, reached, ended = [], 0, 0
        # per game, the steps of its current episode; then of each ended one, by outcome
        episode: list[list[tuple[float, ...]]] = [[] for _ in range(n)]
        by_outcome: dict[str, list[tuple[float, ...]]] = {"reached": [], "timed_out": []}
        td = env.reset()
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            for _ in range(args.eval_steps):
                td = model(td)
                explore = torch.rand(n, generator=gen) < args.epsilon
                if explore.any():  # epsilon-greedy: a uniform action in those games
                    action = torch.randint(len(ACTIONS), (n,), generator=gen)
                    random = torch.nn.functional.one_hot(action, len(ACTIONS)).bool()
                    td["action"] = torch.where(explore[:, None], random, td["action"])
                chosen = td["action"].long().argmax(-1)
                counts += torch.bincount(chosen, minlength=len(ACTIONS))
                q_now = td["action_value"]
                values.append(q_now)
                top2 = q_now.topk(2, -1).values
                first_order = (td["psi"] * model.reward.o).sum(-1)  # psi^T o, per action
                step, td = env.step_and_maybe_reset(td)
                reward = step["next", "reward"].reshape(n)
                r_hat = model.reward(model.features(step["next", "pixels"]), cfg.model.beta)
                reached += int((reward > 1).sum())
                ended += int(step["next", "done"].sum())
                for i in range(n):
                    if reward[i] <= 1:  # the goal step's own values are not the loop's
                        q_i = float(q_now[i, chosen[i]])
                        episode[i].append(
                            (
                                q_i,
                                float(top2[i, 0] - top2[i, 1]),
                                float(first_order[i, chosen[i]]),
                                float(r_hat.reshape(n)[i]),
                            )
                        )
                    if bool(step["next", "done"][i]):
                        by_outcome["reached" if reward[i] > 1 else "timed_out"] += episode[i]
                        episode[i] = []
        q = torch.stack(values)  # [time, games, actions]
        out["greedy_goals_reached"] = reached
        out["greedy_episodes_ended"] = ended
        out["greedy_action_share"] = {
            a: round(c / counts.sum().item(), 3) for a, c in zip(ACTIONS, counts.tolist())
        }
        out["greedy_q_mean_per_action"] = [round(v, 3) for v in q.mean((0, 1)).tolist()]
        out["greedy_q_std_over_time"] = round(q.std(0).mean().item(), 3)
        out["greedy_q_gap_best_vs_worst"] = round(
            (q.max(-1).values - q.min(-1).values).mean().item(), 3
        )
        # the non-goal steps of the ended episodes, split by how the episode ended: the
        # chosen Q, its lead over the second-best action, its first-order part psi^T o,
        # and the predicted reward r(phi(s')) (true: the step's -0.01)
        for outcome, steps in by_outcome.items():
            columns = list(zip(*steps)) if steps else [[] for _ in range(4)]
            out[f"greedy_{outcome}_steps"] = {
                "steps": len(steps),
                **{
                    name: round(statistics.mean(col), 4) if col else None
                    for name, col in zip(("q", "q_lead", "psi_o", "r_hat"), columns)
                },
            }
    finally:
        env.close()
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
