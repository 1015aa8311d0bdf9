"""Env steps/s of the Doom pipeline vs a raw ViZDoom ``make_action`` loop, in one run.

Usage::

    python benchmarks/bench_doom_env.py                 # 2000 steps x 3 rounds
    python benchmarks/bench_doom_env.py --cpu 0         # pin the process (and ViZDoom) to CPU 0

Every variant plays the same generated four-room map at the same resolution
(160x120 RGB, action repeat 5, random actions) and the variants take turns, round
after round (A/B/A/B), so a noisy shared machine hits them alike:

* ``raw``: ``game.make_action(a, 5)`` + ``game.get_state().screen_buffer`` (and
  ``new_episode()`` when an episode ends): the engine alone;
* ``raw + torch preprocessing``: ``raw`` plus the same image work written by hand
  (uint8 resize to 84x84, to float in [0, 1], a 4-frame stack), no TorchRL;
* ``DoomEnv``: the TorchRL env, ``env.step_and_maybe_reset`` in a loop;
* ``make_doom_env``: the reference stack (TorchResize -> ToTensorImage -> CatFrames ->
  StepCounter -> RewardSum), observations ``(12, 84, 84)`` float;
* ``make_doom_env(pixels_dtype=torch.uint8)``: the stack kept in ``uint8``;
* ``make_doom_env(fast=True)`` / ``(fast=True, pixels_dtype=torch.uint8)``:
  :class:`DoomStackEnv`, the same observations built inside the env (the training
  builder's env is the ``uint8`` one);
* the last, with ``resize_mode="nearest"`` (a gather instead of the bilinear
  kernel), gives another image: it is there to show what the resize costs.

Reported: steps/s (best and median round), the ratio to ``raw`` (of the best rounds,
and the median of the per-round ratios), CPU time per step of this process and of the
ViZDoom process (from /proc), which is less sensitive to other load than wall time,
and the load average before and after.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time


def _children() -> set[int]:
    pids = set()
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/children") as f:
                pids.update(int(p) for p in f.read().split())
        except OSError:
            pass
    return pids


def _cpu(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=2000, help="agent steps per round")
    parser.add_argument("--repeats", type=int, default=3, help="rounds")
    parser.add_argument("--resolution", default="160x120")
    parser.add_argument("--cpu", type=int, default=None, help="pin to this CPU (with ViZDoom)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})  # ViZDoom's process inherits it

    import numpy as np
    import torch
    import torch.nn.functional as F

    from torchrl_sosf.envs.doom import DoomEnv, make_doom_env

    torch.set_num_threads(1)
    w, h = (int(v) for v in args.resolution.lower().split("x"))
    kw = dict(seed=args.seed, screen_resolution=(w, h))

    def build(factory):
        before = _children()
        env = factory()
        new = _children() - before
        return env, (new.pop() if len(new) == 1 else None)

    load_before = os.getloadavg()
    base, base_pid = build(lambda: DoomEnv(**kw))
    full, full_pid = build(lambda: make_doom_env(**kw))
    fullu, fullu_pid = build(lambda: make_doom_env(pixels_dtype=torch.uint8, **kw))
    fast, fast_pid = build(lambda: make_doom_env(fast=True, **kw))
    fastu, fastu_pid = build(lambda: make_doom_env(fast=True, pixels_dtype=torch.uint8, **kw))
    near, near_pid = build(
        lambda: make_doom_env(fast=True, pixels_dtype=torch.uint8, resize_mode="nearest", **kw)
    )
    game = base.game
    n = args.steps
    rng = np.random.default_rng(args.seed)
    idx = rng.integers(0, 4, size=n)
    buttons = base._actions  # [forward, turn left, turn right, use] button vectors
    one_hot = F.one_hot(torch.as_tensor(idx), 4).bool()

    def raw():
        game.new_episode()
        for k in range(n):
            game.make_action(buttons[idx[k]], 5)
            if game.is_episode_finished():
                game.new_episode()
            game.get_state().screen_buffer  # noqa: B018

    def raw_torch():
        game.new_episode()
        stack = None
        for k in range(n):
            game.make_action(buttons[idx[k]], 5)
            if game.is_episode_finished():
                game.new_episode()
                stack = None
            frame = torch.from_numpy(game.get_state().screen_buffer)
            small = F.interpolate(
                frame.permute(2, 0, 1)[None], size=(84, 84), mode="bilinear", antialias=True
            )[0]
            x = small.div(255).to(torch.float32)
            stack = torch.cat([x] * 4) if stack is None else torch.cat([stack[3:], x])

    def loop(env):
        def run():
            td = env.reset()
            for k in range(n):
                td.set("action", one_hot[k])
                _, td = env.step_and_maybe_reset(td)

        return run

    variants = [
        ("raw make_action loop", raw, base_pid),
        ("raw + torch preprocessing (no TorchRL)", raw_torch, base_pid),
        ("DoomEnv (TorchRL, no transforms)", loop(base), base_pid),
        ("make_doom_env (reference stack)", loop(full), full_pid),
        ("make_doom_env(pixels_dtype=torch.uint8)", loop(fullu), fullu_pid),
        ("make_doom_env(fast=True)", loop(fast), fast_pid),
        ("make_doom_env(fast=True, pixels_dtype=torch.uint8)", loop(fastu), fastu_pid),
        ("  same, resize_mode='nearest' (another image: the resize's share)", loop(near), near_pid),
    ]
    for _, fn, _ in variants:  # warm-up
        n_save, n = n, min(n, 200)
        fn()
        n = n_save
    rates = {name: [] for name, _, _ in variants}
    cpu = {name: [] for name, _, _ in variants}
    for _ in range(args.repeats):
        for name, fn, pid in variants:
            d0 = _cpu(pid) if pid else float("nan")
            c0, t0 = time.process_time(), time.perf_counter()
            fn()
            dt = time.perf_counter() - t0
            c1, d1 = time.process_time(), _cpu(pid) if pid else float("nan")
            rates[name].append(n / dt)
            cpu[name].append(((c1 - c0) / n * 1e6, (d1 - d0) / n * 1e6))

    load_after = os.getloadavg()
    raw_name = variants[0][0]
    raw_best = max(rates[raw_name])

    def paired(name):  # median over rounds of (variant / raw of the same round)
        return statistics.median(a / b for a, b in zip(rates[name], rates[raw_name]))

    print(
        f"Doom env benchmark: {args.resolution} RGB, action repeat 5, {n} steps x "
        f"{args.repeats} rounds, torch threads 1, cpu pin {args.cpu}, {os.cpu_count()} CPUs, "
        f"load average (1, 5, 15 min) before {load_before[0]:.1f} {load_before[1]:.1f} "
        f"{load_before[2]:.1f}, after {load_after[0]:.1f} {load_after[1]:.1f} {load_after[2]:.1f}"
    )
    print()
    print(
        "| variant | steps/s best | steps/s median | vs raw (best) | vs raw (per round) "
        "| python CPU us/step | ViZDoom CPU us/step |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, _, _ in variants:
        py = statistics.median(c[0] for c in cpu[name])
        dm = statistics.median(c[1] for c in cpu[name])
        print(
            f"| {name} | {max(rates[name]):,.0f} | {statistics.median(rates[name]):,.0f} | "
            f"{max(rates[name]) / raw_best:.2f}x | {paired(name):.2f}x | {py:.0f} | {dm:.0f} |"
        )
    print()
    for name in (variants[3][0], variants[5][0], variants[6][0]):
        ratio = max(rates[name]) / raw_best
        print(
            f"{name} / raw make_action: {ratio:.2f}x (best rounds), {paired(name):.2f}x "
            f"(median per round); target >= 0.7x: {'met' if ratio >= 0.7 else 'NOT met'}"
        )
    for env in (base, full, fullu, fast, fastu, near):
        env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
