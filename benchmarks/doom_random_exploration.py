"""How far does random exploration get on the four-room Doom task? Rooms visited per episode.

Plays ``--episodes`` episodes of ``--steps`` agent steps of the full task (random agent and
goal spawns, no curriculum, action repeat 5) with policies that ignore the screen:

* ``uniform``: a uniform random action at every step (epsilon-greedy at epsilon 1);
* ``ez mu=M``: :class:`~torchrl_sosf.modules.EzGreedyModule` at epsilon 1, a random
  action held for ``n ~ zeta(M)`` steps (``--mu``, one row each).

and prints, per policy, the share of episodes that reached the goal, that left the room
the agent spawned in, and the mean number of rooms visited (positions from the env's
``"position"`` entry, rooms from :meth:`FourRoomsLayout.room_of`). With ``--metric path
--limit D`` the goal spawns within ``D`` units of walk (the curriculum's spawns); with
``--door-mode none`` the rooms are joined by open doorways (a control for the doors).

    python benchmarks/doom_random_exploration.py --episodes 30
    python benchmarks/doom_random_exploration.py --episodes 30 --metric path --limit 450
    python benchmarks/doom_random_exploration.py --episodes 30 --door-mode none
"""

from __future__ import annotations

import os
import sys
import time

import torch
from tensordict import TensorDict
from torchrl.data import OneHot
from torchrl.modules import EGreedyModule

from torchrl_sosf.envs.doom import DOOR_MODES, DoomEnv, four_rooms_layout
from torchrl_sosf.envs.options import GOAL_DISTANCE_METRICS
from torchrl_sosf.modules import EzGreedyModule

# benchmarks/ is no package: _common is found there, also when this file is loaded by path
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import add_seed, make_parser  # noqa: E402


def play(env: DoomEnv, explore, episodes: int, steps: int) -> dict[str, float]:
    """Episodes of ``explore`` at epsilon 1; goal reached, start room left, rooms visited."""
    layout = env.layout
    greedy = torch.nn.functional.one_hot(torch.tensor([0]), 4)  # replaced at epsilon 1
    reached = left = rooms_total = 0
    for _ in range(episodes):
        td = env.reset()
        start = layout.room_of(*td["position"][:2].tolist())
        rooms = {start}
        for _ in range(steps):
            td["action"] = explore(TensorDict(action=greedy.clone(), batch_size=[1]))["action"][0]
            nxt = env.step(td)["next"]
            rooms.add(layout.room_of(*nxt["position"][:2].tolist()))
            if nxt["done"].item():
                reached += bool(nxt["terminated"].item())
                break
            td = nxt
        rooms.discard(None)  # steps inside a door sector
        left += len(rooms) > 1
        rooms_total += len(rooms)
    return {
        "goal_reached": reached / episodes,
        "left_start_room": left / episodes,
        "mean_rooms": rooms_total / episodes,
    }


def main() -> None:
    parser = make_parser(__doc__)
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--steps", type=int, default=300, help="agent steps per episode")
    parser.add_argument("--mu", type=float, nargs="*", default=[2.0, 1.5])
    parser.add_argument("--metric", choices=GOAL_DISTANCE_METRICS, default="euclidean")
    parser.add_argument("--limit", type=float, default=None, help="max goal distance")
    parser.add_argument("--door-mode", choices=DOOR_MODES, default="raise")
    add_seed(parser, 0)
    args = parser.parse_args()

    env = DoomEnv(
        seed=args.seed,
        terminal_frame="black",
        goal_distance_metric=args.metric,
        max_goal_distance=args.limit,
        layout=four_rooms_layout(door_mode=args.door_mode),
    )
    policies = [("uniform", EGreedyModule(OneHot(4), eps_init=1.0, eps_end=1.0))]
    for mu in args.mu:
        policies.append(
            (f"ez mu={mu:g}", EzGreedyModule(OneHot(4), eps_init=1.0, eps_end=1.0, mu=mu))
        )
    print(
        f"{args.episodes} episodes of {args.steps} steps, metric {args.metric}, limit "
        f"{args.limit}, doors {args.door_mode}"
    )
    print("| policy | goal reached | left the start room | rooms visited (mean) | wall |")
    print("|---|---:|---:|---:|---:|")
    try:
        for name, explore in policies:
            torch.manual_seed(args.seed)
            t0 = time.perf_counter()
            r = play(env, explore, args.episodes, args.steps)
            print(
                f"| {name} | {r['goal_reached']:.0%} | {r['left_start_room']:.0%} | "
                f"{r['mean_rooms']:.2f} | {time.perf_counter() - t0:.0f} s |",
                flush=True,
            )
    finally:
        env.close()


if __name__ == "__main__":
    main()
