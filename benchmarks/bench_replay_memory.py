"""Replay memory per transition of ``examples/train_doom.py``'s buffer, with and without
``buffer.frame_once``, measured on real Doom frames; and what ``preset=paper``'s 50k
transitions take.

Usage::

    python benchmarks/bench_replay_memory.py                       # preset=cpu, 2,000 transitions
    python benchmarks/bench_replay_memory.py --size 5000 --frames 12000 loss.n_steps=8

Both buffers are built by ``builders.make_replay_buffer`` from the ``preset=cpu`` config
(Hydra compose, plus any dotted overrides), with ``buffer.size=--size``, and filled with
the same ``--frames`` transitions of the preset's env (``DoomBatchEnv``, random actions,
its episode length) through a TorchRL collector, so the ring wraps. Reported per
transition: the bytes each buffer allocates (its storage at full capacity plus, frame
once, its frame ring: ``replay_nbytes``), the frames the frame-once buffer keeps, the time of
an ``extend`` (the frame-once buffer compares the stacks' bytes) and the sampling time
of a batch (``optim.batch_size``; the stacks rebuilt vs. read), after
checking that both buffers hold the same transitions. The ``paper`` line scales the
measured bytes per transition to ``preset=paper``'s ``buffer.size`` (its observation is
the same ``uint8 (12, 84, 84)``).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from _common import make_parser  # noqa: E402
from bench_doom_learner import compose  # noqa: E402 - the resolved train_doom preset


def sample_seconds(buffer, repeats: int) -> float:
    import torch

    torch.manual_seed(0)
    buffer.sample()  # warm up
    t0 = time.perf_counter()
    for _ in range(repeats):
        buffer.sample()
    return (time.perf_counter() - t0) / repeats


def main(argv=None) -> dict:
    p = make_parser(__doc__)
    p.add_argument("--size", type=int, default=2000, help="buffer.size of both buffers")
    p.add_argument("--frames", type=int, default=4096, help="transitions collected")
    p.add_argument("--samples", type=int, default=50, help="timed batches per buffer")
    p.add_argument("overrides", nargs="*", help="dotted preset=cpu overrides")
    args = p.parse_args(argv)

    import logging

    import torch
    from torchrl.collectors import Collector
    from torchrl.modules import RandomPolicy

    from torchrl_sosf.data import NStepReturns
    from torchrl_sosf.data.frame_once import replay_nbytes
    from torchrl_sosf.experiments import builders

    logging.getLogger("torchrl").setLevel(logging.WARNING)
    torch.set_num_threads(1)
    cfg = compose("cpu", [f"buffer.size={args.size}", *args.overrides])
    sizes = {preset: compose(preset, []).buffer.size for preset in ("cpu", "paper")}
    buffers = {}
    for frame_once in (False, True):
        cfg.buffer.frame_once = frame_once
        buffers[frame_once] = builders.make_replay_buffer(cfg)
    env = builders.make_env(cfg.env, seed=0)
    torch.manual_seed(0)
    n = cfg.loss.n_steps
    collector = Collector(
        env,
        RandomPolicy(env.action_spec),
        frames_per_batch=cfg.collector.frames_per_batch,
        total_frames=args.frames,
        postproc=None if n == 1 else NStepReturns(n, cfg.loss.gamma, observation_keys=["pixels"]),
    )
    starts, batches = 0, 0
    extend = {k: 0.0 for k in buffers}
    for data in collector:
        for key, buffer in buffers.items():
            t0 = time.perf_counter()
            buffer.extend(data.reshape(-1))
            extend[key] += time.perf_counter() - t0
        starts += int((data["step_count"] == 0).sum())
        batches += 1
    collector.shutdown()
    env.close()
    stacks, once = buffers[False], buffers[True]
    every = torch.arange(len(once))
    assert (stacks[every] == once[every]).all(), "the two buffers differ"
    per = {k: replay_nbytes(b) / b.storage.max_size for k, b in buffers.items()}
    seconds = {k: sample_seconds(b, args.samples) for k, b in buffers.items()}
    frames = once.frames_stored / len(once)
    print(
        f"preset=cpu buffer.size={args.size}, {args.frames} Doom transitions ({starts} episode "
        f"starts), loss.n_steps={n}; both buffers hold the same {len(once)} transitions"
    )
    print(
        "| buffer | bytes / transition | frames kept / transition | extend (ms / batch of "
        f"{cfg.collector.frames_per_batch}) | sample (ms / batch of {cfg.optim.batch_size}) |"
    )
    print("|---|---:|---:|---:|---:|")
    ms = {k: 1e3 * v / batches for k, v in extend.items()}
    stacked = 8 if n == 1 else 12  # s, s' (and s_{t+k}): 4 frames each
    print(
        f"| stacks (TensorDictReplayBuffer) | {per[False]:,.0f} | {stacked:.3f} | {ms[False]:.2f} | "
        f"{1e3 * seconds[False]:.2f} |"
    )
    print(
        f"| frame once (FrameOnceReplayBuffer) | {per[True]:,.0f} | {frames:.3f} | {ms[True]:.2f} | "
        f"{1e3 * seconds[True]:.2f} |"
    )
    ratio = per[True] / per[False]
    print(
        f"frame once / stacks: {ratio:.3f} of the bytes (1/{1 / ratio:.1f}), "
        f"{ms[True] / ms[False]:.2f}x the extend time, {seconds[True] / seconds[False]:.2f}x the "
        "sampling time"
    )
    for preset, size in sizes.items():
        print(
            f"preset={preset}: {size:,} transitions: {size * per[False] / 1e9:.2f} GB with "
            f"stacks, {size * per[True] / 1e9:.2f} GB frame once"
        )
    return {"ratio": ratio, "per_transition": per, "frames_per_transition": frames}


if __name__ == "__main__":
    main()
