"""Learner updates/s of ``examples/train_doom.py``'s presets (the update of the training loop).

Usage::

    python benchmarks/bench_doom_learner.py                          # both presets, CPU, 1 thread
    python benchmarks/bench_doom_learner.py --presets cpu --updates 20
    python benchmarks/bench_doom_learner.py --presets paper --device cuda --batch-size 32

Each preset's config is composed as ``train_doom.py`` composes it (``preset=...``
plus any ``--override``), so the model, loss, optimiser and batch size are the
preset's. A replay buffer (the loop's, with ``PixelReplayTransform``) is filled with
``--frames`` real frames from the preset's env and a random policy; then the loop's
update runs (sample -> ``SecondOrderSFLoss`` -> backward -> grad clipping -> Adam ->
target update), ``--warmup`` times untimed and ``--updates`` times timed.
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


def bench(preset: str, args) -> dict:
    import torch

    from torchrl_sosf.experiments import builders
    from torchrl_sosf.modules import count_parameters

    overrides = [f"device={args.device}", "env.num_envs=1", *args.override]
    if args.batch_size is not None:
        overrides.append(f"optim.batch_size={args.batch_size}")
    cfg = compose(preset, overrides)
    cfg.buffer.size = max(args.frames, cfg.optim.batch_size)
    torch.manual_seed(0)
    device = builders.resolve_device(cfg.device)
    env = builders.make_env(cfg.env, seed=0)
    model = builders.make_model(cfg, env).to(device)
    loss = builders.make_loss(cfg, model)
    optimizers = builders.make_optimizers(cfg, loss, cfg.optim.lr)
    target_updater = builders.make_target_updater(cfg, loss)
    groups = loss.parameter_groups()
    group_losses = {name: loss.GROUP_LOSSES.get(name) for name in optimizers}
    clip_groups = {
        name: list(groups.values()) if name == "all" else [groups[name]] for name in optimizers
    }
    policy, _ = builders.make_exploration(cfg, model)
    with torch.no_grad():
        data = env.rollout(args.frames, policy, break_when_any_done=False)
    env.close()
    buffer = builders.make_replay_buffer(cfg)
    buffer.extend(data)

    updates = 0

    def update():
        nonlocal updates
        batch = buffer.sample().to(device)
        loss.diagnostics = False
        out = loss(batch)
        name = list(optimizers)[updates % len(optimizers)]
        keys = group_losses[name] or [k for k in out.keys() if k.startswith("loss_")]
        total = sum(out[k] for k in keys if k in out.keys())
        optim = optimizers[name]
        optim.zero_grad(set_to_none=True)
        total.backward()
        if cfg.optim.max_grad_norm is not None:
            for params in clip_groups[name]:
                torch.nn.utils.clip_grad_norm_(params, cfg.optim.max_grad_norm)
        optim.step()
        target_updater.step()
        updates += 1
        return total

    for _ in range(args.warmup):
        update()
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    sync()
    t0 = time.perf_counter()
    for _ in range(args.updates):
        update()
    sync()
    dt = time.perf_counter() - t0
    return {
        "preset": preset,
        "model": f"{cfg.model.name} z={cfg.model.feature_dim} z_factor={cfg.model.z_factor}",
        "parameters": count_parameters(model),
        "batch": cfg.optim.batch_size,
        "scheme": cfg.optim.update_scheme,
        "updates/s": args.updates / dt,
        "s/update": dt / args.updates,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--presets", nargs="+", default=["cpu", "paper"])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--batch-size", type=int, default=None, help="default: the preset's")
    parser.add_argument("--frames", type=int, default=256, help="frames in the replay buffer")
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--updates", type=int, default=10)
    parser.add_argument("--override", nargs="*", default=[], help="extra Hydra overrides")
    args = parser.parse_args(argv)

    import torch

    torch.set_num_threads(args.threads)
    rows = [bench(p, args) for p in args.presets]
    print(
        f"Doom learner benchmark: device {args.device}, torch threads {args.threads}, "
        f"{args.warmup} warm-up + {args.updates} timed updates, {os.cpu_count()} CPUs, "
        f"load average {os.getloadavg()[0]:.1f}"
    )
    print()
    print("| preset | model | parameters | batch | updates | updates/s | s/update |")
    print("|---|---|---:|---:|---|---:|---:|")
    for r in rows:
        print(
            f"| {r['preset']} | {r['model']} | {r['parameters']:,} | {r['batch']} | "
            f"{r['scheme']} | {r['updates/s']:.2f} | {r['s/update']:.3f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
