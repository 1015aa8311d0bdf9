"""Env steps/s of the Doom pipeline vs a raw ViZDoom ``make_action`` loop, in one run.

Usage::

    python benchmarks/bench_doom_env.py                 # both parts: one game, then 8 games
    python benchmarks/bench_doom_env.py --cpu 0         # pin the process (and ViZDoom) to CPU 0
    python benchmarks/bench_doom_env.py --only batch --num-envs 8 --batch-steps 400 --repeats 5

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

**Batched part** (``--num-envs N`` games, ``--only batch`` runs it alone): agent
steps/s (``N`` x steps / wall time) of

* ``raw N games, same task``: a plain loop over the ``N`` games of the batched env,
  ``make_action`` + ``get_state().screen_buffer`` each, and at an episode end the
  task's own new episode (random agent and goal spawns, ``DoomEnv.start_episode``, no
  TorchRL); each round starts from freshly spawned episodes. The baseline: the
  engines render the same kind of scenes as in the env (an agent in a room, the goal
  item somewhere) and do the same resets;
* ``raw N games, map start``: the same loop started with ``new_episode()`` only (the
  map's own player start, no goal item, as the one-game ``raw`` above); it renders
  cheaper scenes, so it is faster than the task itself;
* ``raw N games, same task, T threads``: the same loop with the ``N`` games of each
  step played at once by a pool of ``T`` threads (``T``: ``DoomBatchEnv``'s default, one
  per game up to the CPUs): the baseline of the threaded env;
* ``DoomBatchEnv(N, pixels_dtype=torch.uint8)`` (its default ``threads``, the games of a
  step played at once) and ``DoomBatchEnv(..., threads=1)`` (one after the other):
  ``step_and_maybe_reset`` in a loop, observations ``(N, 12, 84, 84)``;
* ``SerialEnv(N, DoomStackEnv)``: TorchRL's own batching of ``N`` one-game envs (what
  ``env.num_envs > 1`` built before ``DoomBatchEnv``).

Reported: steps/s (best and median round), the ratio to ``raw`` (of the best rounds,
and the median of the per-round ratios), CPU time per step of this process and of the
ViZDoom process (from /proc), which is less sensitive to other load than wall time,
and the load average before and after.
"""

from __future__ import annotations

import functools
import os
import statistics
import sys
import time

# benchmarks/ is no package: _common is found there, also when this file is loaded by path
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import LoadAverage, add_repeats, add_seed, make_parser  # noqa: E402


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
    parser = make_parser(__doc__)
    parser.add_argument("--steps", type=int, default=2000, help="agent steps per round")
    add_repeats(parser, 3, "rounds")
    parser.add_argument("--resolution", default="160x120")
    parser.add_argument("--cpu", type=int, default=None, help="pin to this CPU (with ViZDoom)")
    add_seed(parser, 0)
    parser.add_argument("--num-envs", type=int, default=8, help="games of the batched part")
    parser.add_argument("--batch-steps", type=int, default=300, help="batched steps per round")
    parser.add_argument("--only", choices=("all", "single", "batch"), default="all")
    args = parser.parse_args(argv)
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})  # ViZDoom's process inherits it
    if args.only in ("all", "single"):
        single(args)
    if args.only in ("all", "batch"):
        batch(args)
    return 0


def _table(rates: dict, cpu: dict, raw_name: str, unit: str = "steps/s") -> None:
    raw_best = max(rates[raw_name])

    def paired(name):  # median over rounds of (variant / raw of the same round)
        return statistics.median(a / b for a, b in zip(rates[name], rates[raw_name]))

    print(
        f"| variant | {unit} best | {unit} median | vs raw (best) | vs raw (per round) "
        "| per-round ratios | python CPU us/step |"
    )
    print("|---|---:|---:|---:|---:|---|---:|")
    for name in rates:
        py = statistics.median(cpu[name])
        rounds = " ".join(f"{a / b:.2f}" for a, b in zip(rates[name], rates[raw_name]))
        print(
            f"| {name} | {max(rates[name]):,.0f} | {statistics.median(rates[name]):,.0f} | "
            f"{max(rates[name]) / raw_best:.2f}x | {paired(name):.2f}x | {rounds} | {py:.0f} |"
        )


def batch(args) -> None:
    """The batched part: N raw games in a loop against DoomBatchEnv(N) and SerialEnv(N)."""
    from concurrent.futures import ThreadPoolExecutor

    import numpy as np
    import torch
    import torch.nn.functional as F
    from torchrl.envs import SerialEnv

    from torchrl_sosf.envs.doom import DoomBatchEnv, DoomStackEnv

    torch.set_num_threads(1)
    n, steps = args.num_envs, args.batch_steps
    w, h = (int(v) for v in args.resolution.lower().split("x"))
    kw = dict(screen_resolution=(w, h), pixels_dtype=torch.uint8)
    load = LoadAverage()
    env = DoomBatchEnv(n, seed=args.seed, **kw)  # the default: its games at once
    threads = env.threads
    env_serial = DoomBatchEnv(n, seed=args.seed + 50, threads=1, **kw)
    serial = SerialEnv(
        n,
        [functools.partial(DoomStackEnv, seed=args.seed + 100 + i, **kw) for i in range(n)],
    )
    serial.reset()
    games = env.games
    buttons = games[0]._actions
    rng = np.random.default_rng(args.seed)
    idx = rng.integers(0, 4, size=(steps, n))
    one_hot = F.one_hot(torch.as_tensor(idx), 4).bool()
    pool = ThreadPoolExecutor(threads)

    def raw(task: bool, at_once: bool = False):
        def prepare():
            for g in games:
                g.start_episode() if task else g.game.new_episode()

        def play(k, i):
            g = games[i]
            game = g.game
            game.make_action(buttons[idx[k, i]], 5)
            if game.is_episode_finished():
                g.start_episode() if task else game.new_episode()
            game.get_state().screen_buffer  # noqa: B018

        def run():
            for k in range(steps):
                if at_once:
                    list(pool.map(play, [k] * n, range(n)))
                else:
                    for i in range(n):
                        play(k, i)

        return prepare, run

    def loop(e):
        state = {}

        def prepare():
            state["td"] = e.reset()

        def run():
            td = state["td"]
            for k in range(steps):
                td.set("action", one_hot[k])
                _, td = e.step_and_maybe_reset(td)

        return prepare, run

    base = f"raw {n} games, same task (baseline)"
    base_at_once = f"raw {n} games, same task, {threads} threads"
    batched = f"DoomBatchEnv({n}, pixels_dtype=torch.uint8) (threads={threads})"
    batched_serial = f"DoomBatchEnv({n}, pixels_dtype=torch.uint8, threads=1)"
    variants = {
        base: raw(True),
        base_at_once: raw(True, at_once=True),
        f"raw {n} games, map start": raw(False),
        batched: loop(env),
        batched_serial: loop(env_serial),
        f"SerialEnv({n}, DoomStackEnv(pixels_dtype=torch.uint8))": loop(serial),
    }
    for prepare, run in variants.values():  # warm-up
        prepare()
        run()
    rates = {name: [] for name in variants}
    cpu = {name: [] for name in variants}
    for _ in range(args.repeats):
        for name, (prepare, run) in variants.items():
            prepare()
            c0, t0 = time.process_time(), time.perf_counter()
            run()
            dt = time.perf_counter() - t0
            cpu[name].append((time.process_time() - c0) / (n * steps) * 1e6)
            rates[name].append(n * steps / dt)
        load.round()
    load.stop()
    print(
        f"Doom batched env benchmark: {n} games, {args.resolution} RGB, action repeat 5, "
        f"{steps} batched steps ({n * steps} agent steps) x {args.repeats} rounds, torch "
        f"threads 1, cpu pin {args.cpu}, {load.header(rounds=True)}"
    )
    print()
    _table(rates, cpu, base, unit="agent steps/s")
    print()
    for name, ref in ((batched_serial, base), (batched, base), (batched, base_at_once)):
        med = statistics.median(a / b for a, b in zip(rates[name], rates[ref]))
        print(
            f"{name} / {ref}: {med:.2f}x (median of the per-round ratios); "
            f"target >= 0.85x: {'met' if med >= 0.85 else 'NOT met'}"
        )
    pool.shutdown()
    env.close()
    env_serial.close()
    serial.close()


def single(args) -> None:
    """The one-game part: raw make_action against DoomEnv and the two pixel pipelines."""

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

    load = LoadAverage()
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

    load.stop()
    raw_name = variants[0][0]
    raw_best = max(rates[raw_name])

    def paired(name):  # median over rounds of (variant / raw of the same round)
        return statistics.median(a / b for a, b in zip(rates[name], rates[raw_name]))

    print(
        f"Doom env benchmark: {args.resolution} RGB, action repeat 5, {n} steps x "
        f"{args.repeats} rounds, torch threads 1, cpu pin {args.cpu}, {load.header()}"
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


if __name__ == "__main__":
    sys.exit(main())
