"""Learner updates/s of ``examples/train_doom.py``'s presets (the update of the training loop).

Usage::

    python benchmarks/bench_doom_learner.py                          # both presets, CPU, 1 thread
    python benchmarks/bench_doom_learner.py --presets cpu --updates 20
    python benchmarks/bench_doom_learner.py --presets paper --device cuda --batch-size 32
    python benchmarks/bench_doom_learner.py --presets cpu --rounds 5 \
        --variants "" "model.channels_last=true" "model.reconstruction=false"
    python benchmarks/bench_doom_learner.py --presets cpu --rounds 5 --variants "" "loss.n_steps=8"

Each preset's config is composed as ``train_doom.py`` composes it (``preset=...``
plus any ``--override``), so the model, loss, optimiser and batch size are the
preset's. A replay buffer (the loop's, with ``PixelReplayTransform``) is filled with
``--frames`` real frames from the preset's env and a random policy; then the loop's
update runs (the loop's :class:`~torchrl_sosf.experiments.update.Updater`: sample ->
``SecondOrderSFLoss`` -> backward -> grad clipping -> Adam -> target update),
``--warmup`` times untimed (``torch.compile`` compiles there) and ``--updates`` times
timed per round. ``--variants`` compares override groups side by side (each with its
own model, same seed and data); the variants take turns round after round, and each
is reported against the first variant of the same round.
Reported: updates/s, seconds per update, and parameter count. Sampling is
included (it is part of an update in the loop); collection is not.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def compose(preset: str, overrides: list[str]):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    sys.path.insert(0, str(ROOT / "examples"))
    import train_doom  # noqa: F401 - registers the presets with Hydra's ConfigStore

    from torchrl_sosf.experiments.loop import to_config

    with initialize_config_dir(str(ROOT / "examples" / "configs"), version_base="1.3"):
        cfg = hydra_compose("train_doom", overrides=[f"preset={preset}", *overrides])
    return to_config(cfg)


def setup(preset: str, variant: str, args) -> dict:
    """The preset's model, loss, optimisers and a filled replay buffer; ``variant`` is a
    space-separated list of extra Hydra overrides (``""``: the preset as it is)."""
    import torch

    from torchrl_sosf.experiments import builders
    from torchrl_sosf.experiments.update import Updater
    from torchrl_sosf.modules import count_parameters

    overrides = [f"device={args.device}", "env.num_envs=1", *args.override, *variant.split()]
    if args.batch_size is not None:
        overrides.append(f"optim.batch_size={args.batch_size}")
    cfg = compose(preset, overrides)
    cfg.buffer.size = max(args.frames, cfg.optim.batch_size)
    torch.manual_seed(0)
    device = builders.resolve_device(cfg.device)
    env = builders.make_env(cfg.env, seed=0)
    model = builders.make_model(cfg, env).to(device)
    loss = builders.make_loss(cfg, model)
    # the loop's own update (examples/train_doom.py -> experiments.loop.run)
    update = Updater(
        loss,
        builders.make_optimizers(cfg, loss, cfg.optim.lr),
        max_grad_norm=cfg.optim.max_grad_norm,
        target_updater=builders.make_target_updater(cfg, loss),
        compile=cfg.optim.compile,
    )
    policy, _ = builders.make_exploration(cfg, model)
    with torch.no_grad():
        data = env.rollout(args.frames, policy, break_when_any_done=False)
    env.close()
    n_step = builders.make_n_step_returns(cfg, model)  # loss.n_steps > 1: what loss_q reads
    if n_step is not None:
        data = n_step(data)
    buffer = builders.make_replay_buffer(cfg)
    buffer.extend(data.exclude(*[k for k in model.out_keys if k != "action"]))
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    state = {"updates": 0}

    def run(n: int) -> float:
        sync()
        t0 = time.perf_counter()
        for _ in range(n):
            update(buffer.sample().to(device), step=state["updates"])
            state["updates"] += 1
        sync()
        return time.perf_counter() - t0

    t0 = time.perf_counter()
    run(args.warmup)  # torch.compile compiles here
    return {
        "preset": preset,
        "variant": variant or "as is",
        "model": f"{cfg.model.name} z={cfg.model.feature_dim} z_factor={cfg.model.z_factor}",
        "parameters": count_parameters(model),
        "batch": cfg.optim.batch_size,
        "scheme": cfg.optim.update_scheme,
        "warmup_s": time.perf_counter() - t0,
        "run": run,
        "rates": [],
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--presets", nargs="+", default=["cpu", "paper"])
    parser.add_argument(
        "--variants",
        nargs="+",
        default=[""],
        help="override groups compared side by side ('' = the preset as is), e.g. "
        "'' 'model.channels_last=true' 'optim.compile=true'",
    )
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--batch-size", type=int, default=None, help="default: the preset's")
    parser.add_argument("--frames", type=int, default=256, help="frames in the replay buffer")
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--updates", type=int, default=10, help="timed updates per round")
    parser.add_argument("--rounds", type=int, default=1, help="rounds (variants take turns)")
    parser.add_argument("--override", nargs="*", default=[], help="extra Hydra overrides")
    args = parser.parse_args(argv)

    import statistics

    import torch

    torch.set_num_threads(args.threads)
    load_before = os.getloadavg()
    rows = [setup(p, v, args) for p in args.presets for v in args.variants]
    loads = []
    for _ in range(args.rounds):  # A/B/A/B: other load hits every variant alike
        for r in rows:
            r["rates"].append(args.updates / r["run"](args.updates))
        loads.append(os.getloadavg()[0])
    load_after = os.getloadavg()
    print(
        f"Doom learner benchmark: device {args.device}, torch threads {args.threads}, "
        f"{args.warmup} warm-up + {args.updates} timed updates x {args.rounds} rounds, "
        f"{os.cpu_count()} CPUs, load average (1, 5, 15 min) before {load_before[0]:.1f} "
        f"{load_before[1]:.1f} {load_before[2]:.1f}, after {load_after[0]:.1f} "
        f"{load_after[1]:.1f} {load_after[2]:.1f}; 1-min load after each round: "
        f"{' '.join(f'{v:.1f}' for v in loads)}"
    )
    print()
    print(
        "| preset | model | parameters | batch | updates | variant | updates/s (median) "
        "| updates/s (best) | s/update | vs first variant (per round) | warm-up s |"
    )
    print("|---|---|---:|---:|---|---|---:|---:|---:|---|---:|")
    for r in rows:
        base = next(b for b in rows if b["preset"] == r["preset"])
        ratios = [a / b for a, b in zip(r["rates"], base["rates"])]
        med = statistics.median(r["rates"])
        print(
            f"| {r['preset']} | {r['model']} | {r['parameters']:,} | {r['batch']} | "
            f"{r['scheme']} | {r['variant']} | {med:.2f} | {max(r['rates']):.2f} | "
            f"{1 / med:.3f} | {statistics.median(ratios):.2f}x "
            f"({' '.join(f'{x:.2f}' for x in ratios)}) | {r['warmup_s']:.1f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
