"""Renders the four-room Doom scenario: the agent's view, a top-down map and an episode GIF.

Usage::

    python examples/rendering/render_doom.py                      # all three into docs/images/
    python examples/rendering/render_doom.py --out-dir /tmp/doom --seed 3 --only map

Writes, into ``--out-dir`` (default ``docs/images``):

* ``doom_view.png``: what the agent sees at the start of an episode, at the env's
  native 160x120 (left, scaled up) and the four stacked 84x84 frames of
  :func:`make_doom_env` after a few steps (right, oldest first);
* ``doom_map.png``: the generated geometry drawn with matplotlib: the rooms, the
  doors, the spawn regions, sampled agent/goal spawns and the GIF's trajectory;
* ``doom_episode.gif``: a scripted agent (it knows where the goal is) opening doors
  until it picks the goal up.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

FORWARD, LEFT, RIGHT, USE = range(4)


class ScriptedNavigator:
    """Walks to the goal room by room through the doors, pressing USE at each door.

    Uses the ``"position"`` entry and the layout; a demo policy, not an agent.
    """

    def __init__(self, layout, goal):
        self.layout = layout
        self.goal = goal
        self.goal_room = layout.room_of(*goal)
        self.door = None  # door being crossed
        self.used = 0  # steps since USE was pressed at self.door

    def _next_room(self, room):
        for door in self.layout.doors:  # adjacent: go straight there
            if set(door.rooms) == {room, self.goal_room}:
                return door
        for door in self.layout.doors:  # diagonal: any door out of this room
            if room in door.rooms:
                return door
        raise RuntimeError("no door out of room")

    def _steer(self, x, y, a, tx, ty, tol=10.0):
        want = math.degrees(math.atan2(ty - y, tx - x))
        diff = (want - a + 180.0) % 360.0 - 180.0
        if diff > tol:
            return LEFT
        if diff < -tol:
            return RIGHT
        return FORWARD

    def __call__(self, position):
        x, y, a = position
        room = self.layout.room_of(x, y)
        if room is None:  # inside a door sector: keep going
            return FORWARD
        if room == self.goal_room:
            self.door = None
            return self._steer(x, y, a, *self.goal)
        door = self._next_room(room)
        if self.door is not door:
            self.door, self.used = door, 0
        other = door.rooms[1] if door.rooms[0] == room else door.rooms[0]
        cx, cy = door.rect.center
        # Unit vector from this room through the door.
        if door.axis == "x":
            ux, uy = (1.0, 0.0) if self.layout.rooms[other].rect.x0 > cx else (-1.0, 0.0)
        else:
            ux, uy = (0.0, 1.0) if self.layout.rooms[other].rect.y0 > cy else (0.0, -1.0)
        half = self.layout.wall / 2
        ax, ay = cx - ux * (half + 40), cy - uy * (half + 40)  # in front of the door
        if self.used == 0:
            if math.dist((x, y), (ax, ay)) > 20:
                return self._steer(x, y, a, ax, ay, tol=15.0)
            act = self._steer(x, y, a, cx + ux * 200, cy + uy * 200, tol=10.0)
            if act != FORWARD:
                return act
            self.used = 1
            return USE
        self.used += 1
        if self.used > 25:  # the door shut again before we got through
            self.used = 0
        return self._steer(x, y, a, cx + ux * 200, cy + uy * 200, tol=10.0)


def run_episode(env, max_steps):
    """Scripted episode; returns (frames uint8 HWC, positions, total reward, reached)."""
    import torch

    td = env.reset()
    nav = ScriptedNavigator(env.layout, env.goal_position)
    frames, positions, total = [td["pixels"].numpy().copy()], [td["position"].tolist()], 0.0
    for _ in range(max_steps):
        td["action"] = torch.nn.functional.one_hot(
            torch.tensor(nav(td["position"].tolist())), 4
        ).bool()
        td = env.step(td)["next"]
        frames.append(td["pixels"].numpy().copy())
        positions.append(td["position"].tolist())
        total += td["reward"].item()
        if td["done"].item():
            return frames, positions, total, True
    return frames, positions, total, False


def draw_map(env, path, trajectory=None, n_samples=40, seed=0):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    layout = env.layout
    colors = ["#c8b48a", "#9c7a5b", "#a0a0a0", "#7d8c7a"]  # STARTAN3, BROWN1, GRAY1, STONE2
    fig, ax = plt.subplots(figsize=(6.4, 6.4), dpi=100)
    b = layout.bounds
    ax.add_patch(Rectangle((b.x0 - 32, b.y0 - 32), b.width + 64, b.height + 64, color="#303030"))
    for room in layout.rooms:
        r = room.rect
        ax.add_patch(Rectangle((r.x0, r.y0), r.width, r.height, color=colors[room.index], zorder=1))
        s = room.spawn
        ax.add_patch(
            Rectangle(
                (s.x0, s.y0), s.width, s.height, fill=False, ls="--", lw=1, ec="white", zorder=2
            )
        )
        label = f"room {room.index}\n{room.wall_texture}"
        ax.text(r.x0 + 12, r.y1 - 30, label, fontsize=8, zorder=5)
    for door in layout.doors:
        d = door.rect
        ax.add_patch(Rectangle((d.x0, d.y0), d.width, d.height, color="#e07b00", zorder=3))
    # Spawn samples from the env's own RNG.
    env.set_seed(seed + 1000)
    for k in range(n_samples):
        agent, goal = env._draw_spawns()
        x, y, a = agent
        dx, dy = 18 * math.cos(math.radians(a)), 18 * math.sin(math.radians(a))
        ax.arrow(
            x,
            y,
            dx,
            dy,
            head_width=10,
            color="#1f4fd1",
            alpha=0.6,
            zorder=4,
            label="agent spawns" if k == 0 else None,
        )
        ax.plot(
            *goal,
            marker="*",
            color="#00c0ff",
            ms=8,
            mec="k",
            mew=0.4,
            alpha=0.8,
            zorder=4,
            ls="none",
            label="goal spawns" if k == 0 else None,
        )
    if trajectory is not None:
        xs, ys = [p[0] for p in trajectory["positions"]], [p[1] for p in trajectory["positions"]]
        ax.plot(xs, ys, color="red", lw=2, zorder=6, label="scripted episode")
        ax.plot(xs[0], ys[0], "o", color="red", ms=6, zorder=6)
        ax.plot(
            *trajectory["goal"],
            marker="*",
            color="yellow",
            ms=18,
            mec="k",
            zorder=7,
            ls="none",
            label="its goal",
        )
    ax.plot([], [], ls="--", color="0.35", label="spawn regions (white, dashed)")
    ax.add_patch(Rectangle((0, 0), 0, 0, color="#e07b00", label="doors (USE)"))
    ax.set_xlim(b.x0 - 32, b.x1 + 32)
    ax.set_ylim(b.y0 - 32, b.y1 + 32)
    ax.set_aspect("equal")
    ax.set_xlabel("x (map units)")
    ax.set_ylabel("y (map units)")
    ax.set_title("four_rooms: generated map (top-down)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3, fontsize=8, frameon=False)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def draw_view(seed, path):
    """Agent in room 0 looking at the goal item and the door to room 1."""
    import torch
    from PIL import Image

    from torchrl_sosf.envs.doom import make_doom_env

    env = make_doom_env(seed=seed)
    base = env.base_env
    td = env.reset()
    room = base.layout.rooms[0].rect
    base.place_agent(room.x0 + 90, room.y0 + 200, angle=10.0)
    base.place_goal(room.x0 + 380, room.y0 + 300)
    for a in (FORWARD, FORWARD, LEFT, FORWARD):  # fill the stack with 4 distinct frames
        td["action"] = torch.nn.functional.one_hot(torch.tensor(a), 4).bool()
        td = env.step(td)["next"]
    assert not td["done"].item()
    native = base._ep["last_frame"].copy()
    stack = td["pixels"].reshape(4, 3, 84, 84).permute(0, 2, 3, 1).mul(255).round().byte().numpy()
    env.close()
    left = Image.fromarray(native).resize((480, 360), Image.NEAREST)
    tiles = [Image.fromarray(f).resize((168, 168), Image.NEAREST) for f in stack]
    canvas = Image.new("RGB", (480 + 16 + 2 * 168 + 8, 360), "white")
    canvas.paste(left, (0, 0))
    for k, tile in enumerate(tiles):
        canvas.paste(tile, (496 + (k % 2) * 176, (k // 2) * 180 + 4))
    canvas.save(path)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out-dir", default="docs/images")
    parser.add_argument("--seed", type=int, default=6)
    parser.add_argument("--only", choices=("view", "map", "gif"), default=None)
    parser.add_argument("--max-steps", type=int, default=300)
    parser.add_argument("--gif-size", default="256x192", help="resolution of the GIF frames")
    parser.add_argument("--every", type=int, default=1, help="GIF: keep one frame in this many")
    parser.add_argument("--fps", type=int, default=12)
    args = parser.parse_args(argv)

    import torch
    from PIL import Image

    from torchrl_sosf.envs.doom import DoomEnv

    torch.set_num_threads(1)
    os.makedirs(args.out_dir, exist_ok=True)
    todo = {args.only} if args.only else {"view", "map", "gif"}

    if "view" in todo:
        path = os.path.join(args.out_dir, "doom_view.png")
        draw_view(args.seed, path)
        print("wrote", path)

    trajectory = None
    if todo & {"gif", "map"}:
        w, h = (int(v) for v in args.gif_size.lower().split("x"))
        env = DoomEnv(seed=args.seed, screen_resolution=(w, h))
        frames, positions, total, reached = run_episode(env, args.max_steps)
        trajectory = {"positions": positions, "goal": env.goal_position}
        print(
            f"scripted episode: {len(frames) - 1} steps, return {total:.2f}, "
            f"goal reached: {reached}"
        )
        if "gif" in todo:
            path = os.path.join(args.out_dir, "doom_episode.gif")
            images = [Image.fromarray(f) for f in frames[:: args.every]]
            images += [images[-1]] * args.fps  # hold the last frame a second
            images[0].save(
                path,
                save_all=True,
                append_images=images[1:],
                duration=int(1000 / args.fps),
                loop=0,
                optimize=True,
            )
            print("wrote", path, f"({os.path.getsize(path) / 1e6:.2f} MB, {len(images)} frames)")
        if "map" in todo:
            path = os.path.join(args.out_dir, "doom_map.png")
            draw_map(env, path, trajectory, seed=args.seed)
            print("wrote", path)
        env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
