"""Renders the Reacher environment: a still picture of the 8 goals and/or a GIF of a reach.

Usage::

    python examples/rendering/render_reacher.py --out docs/images/reacher.png
    python examples/rendering/render_reacher.py --gif docs/images/reacher_reach.gif --goal 1
    python examples/rendering/render_reacher.py --out a.png --camera corner   # a Metaworld camera
    python examples/rendering/render_reacher.py --gif trained.gif --goal 1 \
        --checkpoint docs/results/reacher/runs/hard_second_order_seed0_train/checkpoint.pt

Train goals are green balls, test goals red; the current goal also carries a translucent
sphere of radius ``goal_tolerance`` (7 cm). The GIF follows the scripted greedy policy
(:meth:`ReacherEnv.greedy_action`: step along the axis of largest error) until the episode
ends, or with ``--checkpoint`` the greedy policy of a trained model (a ``checkpoint.pt`` of
``examples/train.py`` / ``examples/reproduce.py`` on Reacher; its variant is used). Headless machines: ``MUJOCO_GL=egl`` is set by default (before mujoco is imported).
"""

from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")


def env_kwargs(env_cfg) -> dict:
    """ReacherEnv keyword arguments of a run's ``env`` config (variant and learnability options)."""
    return {
        "variant": env_cfg.variant,
        "action_repeat": env_cfg.action_repeat,
        "action_scale": env_cfg.action_scale,
        "observation_norm": env_cfg.observation_norm,
        "observe_mocap": env_cfg.observe_mocap,
    }


def load_policy(path: str):
    """(greedy SF operator, ReacherEnv keyword arguments) of a trained Reacher run's checkpoint."""

    from torchrl_sosf.envs.reacher import ReacherEnv
    from torchrl_sosf.experiments import builders
    from torchrl_sosf.experiments.loop import load_checkpoint, to_config

    state = load_checkpoint(path)
    cfg = to_config(state["config"])
    if cfg.env.name != "reacher":
        raise SystemExit(f"--checkpoint must be a Reacher run, got env.name={cfg.env.name!r}")
    kwargs = env_kwargs(cfg.env)
    model = builders.make_model(cfg, ReacherEnv((), seed=0, **kwargs))
    model.load_state_dict(state["model"])
    return model.eval(), kwargs


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default=None, help="PNG path for the still picture")
    parser.add_argument("--gif", default=None, help="GIF path for a scripted reach")
    parser.add_argument("--goal", type=int, default=1, help="goal id (0-7) for the GIF / picture")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--gif-width", type=int, default=320)
    parser.add_argument("--gif-height", type=int, default=240)
    parser.add_argument(
        "--every", type=int, default=2, help="GIF: keep one frame in this many steps"
    )
    parser.add_argument("--fps", type=int, default=15)
    parser.add_argument(
        "--camera", default=None, help="Metaworld camera name (default: free camera)"
    )
    parser.add_argument(
        "--checkpoint",
        default=None,
        help="GIF: follow the greedy policy of this trained Reacher model instead of the script",
    )
    args = parser.parse_args(argv)
    if args.out is None and args.gif is None:
        args.out = "docs/images/reacher.png"
    if not 0 <= args.goal < 8:
        parser.error(f"--goal must be in 0..7, got {args.goal}")

    import torch
    from PIL import Image
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_sosf.envs.reacher import ReacherEnv

    torch.set_num_threads(1)
    policy, kwargs = None, {"variant": "hard"}
    if args.checkpoint:
        policy, kwargs = load_policy(args.checkpoint)
    env = ReacherEnv((), seed=0, **kwargs)

    if args.out:
        td = env.reset(goal_id=args.goal)
        for _ in range(12):  # a few greedy steps so the arm is caught in motion
            td["action"] = env.greedy_action()
            td = env.step(td)["next"]
        img = env.render(width=args.width, height=args.height, camera=args.camera)
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        Image.fromarray(img).save(args.out)
        print(f"wrote {args.out} ({img.shape[1]}x{img.shape[0]})")

    if args.gif:
        td = env.reset(goal_id=args.goal)
        frames = [env.render(width=args.gif_width, height=args.gif_height, camera=args.camera)]
        t = 0
        for t in range(1, env.max_steps + 1):
            if policy is None:
                td["action"] = env.greedy_action()
            else:
                with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
                    td = policy(td)
            nxt = env.step(td)["next"]
            if t % args.every == 0 or nxt["done"].item():
                frames.append(
                    env.render(width=args.gif_width, height=args.gif_height, camera=args.camera)
                )
            if nxt["done"].item():
                break
            td = nxt
        frames += [frames[-1]] * args.fps  # hold the last frame for a second
        images = [
            Image.fromarray(f).quantize(colors=128, method=Image.Quantize.MEDIANCUT) for f in frames
        ]
        os.makedirs(os.path.dirname(os.path.abspath(args.gif)), exist_ok=True)
        images[0].save(
            args.gif,
            save_all=True,
            append_images=images[1:],
            duration=int(1000 / args.fps),
            loop=0,
            optimize=True,
        )
        reached = "reached" if nxt["terminated"].item() else "did not reach"
        who = f"trained model {args.checkpoint}" if policy is not None else "scripted policy"
        size = os.path.getsize(args.gif) / 1e6
        print(
            f"wrote {args.gif}: {len(frames)} frames, {size:.2f} MB; {who} {reached} goal "
            f"{args.goal} in {t} steps (final distance {-nxt['reward'].item():.3f} m)"
        )
    env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
