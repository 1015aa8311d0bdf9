"""Learner updates/s of ``examples/train_doom.py``'s presets (the update of the training loop).

Usage::

    python benchmarks/bench_doom_learner.py                          # both presets, CPU, 1 thread
    python benchmarks/bench_doom_learner.py --presets cpu --updates 20
    python benchmarks/bench_doom_learner.py --presets paper --device cuda --batch-size 32
    python benchmarks/bench_doom_learner.py --presets cpu --rounds 5 \
        --variants "" "model.channels_last=true" "model.reconstruction=false"
    python benchmarks/bench_doom_learner.py --presets cpu --rounds 5 --variants "" "loss.n_steps=8"
    python benchmarks/bench_doom_learner.py --presets cpu --rounds 5 --dqn-control \
        --variants "" "model=doom_cpu_linear"        # SF updates beside the DQN control's
    python benchmarks/bench_doom_learner.py --presets cpu --profile 20 --dqn-control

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
Every row replays the same frames (one random-policy rollout, reused).
``--dqn-control`` adds the update of ``benchmarks/doom_dqn_control.py`` (TorchRL's
``DQNLoss`` over its ``ConvNet`` + ``MLP``, ``--dqn-net``, built from the first preset's
config: batch size, gamma, Double DQN, lr, target period; its own buffer of the same frames,
its sampler): it takes its turn in every round, and each SF row's seconds per update are
divided by the control's of the same round (the median and range of that per-round ratio).
``--profile N`` then profiles ``N`` more updates of each row with ``torch.profiler``: the
forward of each part of the model (online and target encoder, decoder, psi and Lambda
heads, reward), the backward, the optimiser and the top operators with their shapes,
named after the layer whose weight they use.
Reported: updates/s, seconds per update, and parameter count. Sampling is
included (it is part of an update in the loop); collection is not.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

# benchmarks/ is no package: _common is found there, also when this file is loaded by path
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import LoadAverage, add_threads, make_parser  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def compose(preset: str, overrides: list[str]):
    """The resolved config of ``train_doom.py preset=<preset> <overrides>``."""
    from torchrl_sosf.experiments.cli import compose_config

    return compose_config(
        ROOT / "examples" / "configs", "train_doom", [f"preset={preset}", *overrides]
    )


def setup(preset: str, variant: str, args) -> dict:
    """The preset's model, loss, optimisers and a filled replay buffer; ``variant`` is a
    space-separated list of extra Hydra overrides (``""``: the preset as it is)."""
    import torch

    from torchrl_sosf.experiments import builders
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
    update = builders.make_updater(cfg, loss, model=model)
    if "data" not in _ROLLOUT:  # one rollout for every row: the same frames replayed
        policy, _ = builders.make_exploration(cfg, model)
        with torch.no_grad():
            data = env.rollout(args.frames, policy, break_when_any_done=False)
        _ROLLOUT["data"] = data.exclude(*[k for k in model.out_keys if k != "action"])
    data = _ROLLOUT["data"].clone()
    env.close()
    n_step = builders.make_n_step_returns(cfg, model)  # loss.n_steps > 1: what loss_q reads
    if n_step is not None:
        data = n_step(data)
    buffer = builders.make_replay_buffer(cfg)
    buffer.extend(data)
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    state = {"updates": 0}

    def run(n: int) -> float:
        sync()
        t0 = time.perf_counter()
        for _ in range(n):
            with torch.profiler.record_function("sample"):
                batch = buffer.sample().to(device)
            update(batch, step=state["updates"])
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
        "parts": _sf_parts(loss),
    }


_ROLLOUT: dict = {}  # the frames every row replays (filled by the first setup)


def _sf_parts(loss) -> dict:
    """The modules of an SF loss whose forward the profile times, by name."""
    online_target = [("encoder", "encoder_network"), ("psi head", "psi_network")]
    if loss.has_lambda:
        online_target.append(("Lambda head", "lambda_network"))
    parts = {}
    for label, name in online_target:
        parts[f"{label} (online)"] = getattr(loss, name)
        parts[f"{label} (target)"] = lambda name=name: loss._target(name)  # built on first use
    if loss.decoder is not None:
        parts["decoder"] = loss.decoder
    parts["reward (o, A)"] = loss.reward_model
    parts["loss forward (all)"] = loss
    return parts


def setup_dqn(preset: str, args) -> dict:
    """The DQN control's update (``benchmarks/doom_dqn_control.py``) on the first preset's
    config, replaying the same frames as the SF rows."""
    import torch

    sys.path.insert(0, str(ROOT / "benchmarks"))
    import doom_dqn_control as control
    from torchrl.data.postprocs import MultiStep

    from torchrl_sosf.experiments import builders
    from torchrl_sosf.modules import count_parameters

    overrides = ["device=cpu", "env.num_envs=1", *args.override]
    if args.batch_size is not None:
        overrides.append(f"optim.batch_size={args.batch_size}")
    cfg = compose(preset, overrides)
    cfg.buffer.size = max(args.frames, cfg.optim.batch_size)
    torch.manual_seed(0)
    env = builders.make_env(cfg.env, seed=0)
    actor, loss_fn, target, optim = control.build_learner(cfg, env, args.dqn_net)
    env.close()
    n_step = None if cfg.loss.n_steps == 1 else MultiStep(cfg.loss.gamma, cfg.loss.n_steps)
    buffer = control.build_buffer(cfg, cfg.buffer.terminal_fraction, n_step)
    data = _ROLLOUT["data"].clone()
    buffer.extend(control.to_buffer(data.reshape(-1), n_step, cfg.buffer.frame_once))

    def run(n: int) -> float:
        t0 = time.perf_counter()
        for _ in range(n):
            with torch.profiler.record_function("sample"):
                batch = buffer.sample()
            control.dqn_update(loss_fn, optim, target, batch, cfg.optim.max_grad_norm)
        return time.perf_counter() - t0

    t0 = time.perf_counter()
    run(args.warmup)
    return {
        "preset": preset,
        "variant": f"DQN control (--dqn-net {args.dqn_net})",
        "model": f"TorchRL DQNLoss, double_dqn={cfg.loss.double_q}",
        "parameters": count_parameters(actor),
        "batch": cfg.optim.batch_size,
        "scheme": "DQNLoss",
        "warmup_s": time.perf_counter() - t0,
        "run": run,
        "rates": [],
        "parts": {"Q network (online and target)": actor, "loss forward (all)": loss_fn},
        "dqn": True,
    }


def _layer(shapes: list[tuple], layers: dict) -> str:
    """The layer of a conv operator from its input shapes: the weight follows the input of
    the forward (``[B, C_in, H, W], weight``) or of the backward (``grad, input, weight``);
    a conv's weight is ``[C_out, C_in, k, k]``, a transposed conv's ``[C_in, C_out, k, k]``."""
    for before, weight in zip(shapes, shapes[1:]):
        if len(weight) == 4 and len(before) == 4:
            inp = before if before[1] in weight[:2] else None
            transposed = inp is not None and inp[1] == weight[0] and inp[1] != weight[1]
            found = layers.get((weight, transposed)) or layers.get((weight, not transposed))
            if found:
                return found
    return ""


def profile(row: dict, n: int) -> str:
    """A markdown profile of ``n`` updates of ``row``: ms per update of each part's forward
    (``row["parts"]``), of the backward, the optimiser and sampling, then the operators
    with the most self time, each with its input shapes and the layer whose weight it reads."""
    import torch
    from torch.profiler import ProfilerActivity, record_function

    handles, layers = [], {}
    for label, module in row["parts"].items():
        module = (
            module() if callable(module) and not isinstance(module, torch.nn.Module) else module
        )
        stack: list = []

        def pre(_m, _inp, label=label, stack=stack):
            stack.append(record_function(f"forward: {label}"))
            stack[-1].__enter__()

        def post(_m, _inp, _out, stack=stack):
            stack.pop().__exit__(None, None, None)

        handles += [module.register_forward_pre_hook(pre), module.register_forward_hook(post)]
        if label != "loss forward (all)":
            for name, sub in module.named_modules():
                if isinstance(sub, (torch.nn.Conv2d, torch.nn.ConvTranspose2d)):
                    transposed = isinstance(sub, torch.nn.ConvTranspose2d)
                    where = f"{label.split(' (')[0]} {name}"
                    layers.setdefault((tuple(sub.weight.shape), transposed), where)
    try:
        with torch.profiler.profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
            wall = row["run"](n)
    finally:
        for h in handles:
            h.remove()
    events = prof.events()
    ms = lambda us: us / 1e3 / n  # noqa: E731 - profiler microseconds -> ms per update
    total: dict[str, float] = {}
    for e in events:
        if e.name.startswith("forward: ") or e.name == "sample" or e.name.startswith("Optimizer."):
            total[e.name] = total.get(e.name, 0.0) + e.cpu_time_total
        elif e.name.startswith("autograd::engine::evaluate_function") and e.cpu_parent is None:
            total["backward (all)"] = total.get("backward (all)", 0.0) + e.cpu_time_total
    lines = [
        f"**{row['preset']} / {row['variant']}** ({row['model']}): {n} updates profiled, "
        f"{wall / n * 1e3:.1f} ms per update (wall, with the profiler)",
        "",
        "| part | ms per update |",
        "|---|---:|",
    ]
    lines += [f"| {k} | {ms(v):.1f} |" for k, v in sorted(total.items(), key=lambda kv: -kv[1])]
    lines += ["", "| operator | input shapes | layer | self ms per update | calls per update |"]
    lines += ["|---|---|---|---:|---:|"]
    averages = sorted(
        prof.key_averages(group_by_input_shape=True), key=lambda a: -a.self_cpu_time_total
    )
    for a in averages[:12]:
        shapes = [tuple(x) for x in a.input_shapes if isinstance(x, (list, tuple)) and x]
        layer = _layer(shapes, layers)
        lines.append(
            f"| `{a.key}` | {' '.join(str(list(x)) for x in shapes)} | {layer} | "
            f"{ms(a.self_cpu_time_total):.1f} | {a.count / n:g} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = make_parser(__doc__)
    parser.add_argument("--presets", nargs="+", default=["cpu", "paper"])
    parser.add_argument(
        "--variants",
        nargs="+",
        default=[""],
        help="override groups compared side by side ('' = the preset as is), e.g. "
        "'' 'model.channels_last=true' 'optim.compile=true'",
    )
    parser.add_argument("--device", default="cpu")
    add_threads(parser, 1)
    parser.add_argument("--batch-size", type=int, default=None, help="default: the preset's")
    parser.add_argument("--frames", type=int, default=256, help="frames in the replay buffer")
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--updates", type=int, default=10, help="timed updates per round")
    parser.add_argument("--rounds", type=int, default=1, help="rounds (variants take turns)")
    parser.add_argument("--override", nargs="*", default=[], help="extra Hydra overrides")
    parser.add_argument(
        "--dqn-control",
        action="store_true",
        help="also time benchmarks/doom_dqn_control.py's update on the same frames (CPU)",
    )
    parser.add_argument("--dqn-net", default="sf", help="the control's --net (sf, nature, ...)")
    parser.add_argument(
        "--profile", type=int, default=0, help="then profile this many updates of each row"
    )
    parser.add_argument("--profile-out", default=None, help="also write the profile here (.md)")
    args = parser.parse_args(argv)

    import statistics

    import torch

    torch.set_num_threads(args.threads)
    load = LoadAverage()
    rows = [setup(p, v, args) for p in args.presets for v in args.variants]
    if args.dqn_control:
        rows.append(setup_dqn(args.presets[0], args))
    for _ in range(args.rounds):  # A/B/A/B: other load hits every variant alike
        for r in rows:
            r["rates"].append(args.updates / r["run"](args.updates))
        load.round()
    load.stop()
    print(
        f"Doom learner benchmark: device {args.device}, torch threads {args.threads}, "
        f"{args.warmup} warm-up + {args.updates} timed updates x {args.rounds} rounds, "
        f"{load.header(rounds=True)}"
    )
    print()
    print(
        "| preset | model | parameters | batch | updates | variant | updates/s (median) "
        "| updates/s (best) | s/update | vs first variant (per round) | warm-up s |"
        + (" time per update / DQN control's: median (min-max) |" if args.dqn_control else "")
    )
    print(
        "|---|---|---:|---:|---|---|---:|---:|---:|---|---:|" + ("---|" if args.dqn_control else "")
    )
    dqn = rows[-1] if args.dqn_control else None
    for r in rows:
        base = next(b for b in rows if b["preset"] == r["preset"])
        ratios = [a / b for a, b in zip(r["rates"], base["rates"])]
        med = statistics.median(r["rates"])
        line = (
            f"| {r['preset']} | {r['model']} | {r['parameters']:,} | {r['batch']} | "
            f"{r['scheme']} | {r['variant']} | {med:.2f} | {max(r['rates']):.2f} | "
            f"{1 / med:.3f} | {statistics.median(ratios):.2f}x "
            f"({' '.join(f'{x:.2f}' for x in ratios)}) | {r['warmup_s']:.1f} |"
        )
        if dqn is not None:  # seconds per update over the control's, round by round
            slower = [d / a for a, d in zip(r["rates"], dqn["rates"])]
            line += f" {statistics.median(slower):.2f}x ({min(slower):.2f}-{max(slower):.2f}) |"
        print(line)
    if args.profile:
        text = "\n\n".join(profile(r, args.profile) for r in rows)
        print(f"\nProfile ({args.profile} updates per row, after the timed rounds):\n\n{text}")
        if args.profile_out:
            Path(args.profile_out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
