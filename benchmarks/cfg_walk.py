"""The config walk of a run: which modules a ``cfg`` passes through, and how often it comes back.

    python benchmarks/cfg_walk.py [--case train|resume|transfer] [--show] [key=value ...]

Traces ``experiments.loop.run`` on a tiny Axes run of one batch (``key=value``: config
overrides). A *cfg frame* is a call, in ``torchrl_sosf``, that receives a config object (a
``TrainConfig`` or one of its sections, or a dataclass holding one, such as a run's
set-up), as an argument or as ``self``; a dataclass's generated ``__init__`` / ``__eq__``
is none. Two walks, consecutive repeats merged: ``calls``, the modules of the cfg frames in
call order (cfg handed on); ``stack``, the module of the innermost cfg frame at each call
and each return (the return to a caller counts too). A *return* is a step of a walk into a
module it has already left. ``resume`` and ``transfer`` first train an untraced run, then
trace the resumed run or a ``transfer.mode=finetune`` run from its checkpoint.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import sys
import tempfile
from pathlib import Path

from omegaconf import OmegaConf

from torchrl_sosf.experiments import config as config_module
from torchrl_sosf.experiments.loop import run, to_config

CONFIG_TYPES = tuple(
    obj
    for obj in vars(config_module).values()
    if isinstance(obj, type)
    and dataclasses.is_dataclass(obj)
    and obj.__module__ == config_module.__name__
)
TINY = {
    "env": {"num_envs": 8},
    "collector": {"total_frames": 256, "frames_per_batch": 256, "init_random_frames": 128},
    "optim": {"batch_size": 32, "updates_per_batch": 1},
    "buffer": {"size": 1024},
    "eval": {"interval_frames": 0, "num_envs": 8, "steps": 5},
    "logger": {"backend": "none"},
    "metric_window": 100,
    "progress": False,
}


def _holds_config(value) -> bool:
    """A config, or a dataclass with a config field (a run's set-up)."""
    if isinstance(value, CONFIG_TYPES):
        return True
    return dataclasses.is_dataclass(value) and any(
        isinstance(getattr(value, f.name, None), CONFIG_TYPES) for f in dataclasses.fields(value)
    )


def trace_walks(cfg) -> tuple[list[str], list[str]]:
    """Two walks of ``run(cfg)`` (module names, consecutive repeats merged): the modules
    of the cfg frames in call order (``calls``), and the module of the innermost cfg frame
    at each call and return (``stack``: the return to a caller counts too)."""
    stack: list[str | None] = []  # one entry per traced frame: its module if a cfg frame
    calls: list[str] = []
    tops: list[str] = []

    def add(walk: list[str], module: str | None) -> None:
        if module is not None and (not walk or walk[-1] != module):
            walk.append(module)

    def top() -> str | None:
        return next((m for m in reversed(stack) if m is not None), None)

    def tracer(frame, event, arg):
        if event != "call":
            return None
        module = frame.f_globals.get("__name__", "")
        if not module.startswith("torchrl_sosf") or frame.f_code.co_filename == "<string>":
            return None  # outside the package, or a dataclass's generated __init__ / __eq__
        code = frame.f_code
        names = code.co_varnames[: code.co_argcount + code.co_kwonlyargcount]
        gets_cfg = any(_holds_config(frame.f_locals.get(n)) for n in names)
        stack.append(module.removeprefix("torchrl_sosf.") if gets_cfg else None)
        add(calls, stack[-1])
        add(tops, top())

        def local(frame, event, arg):
            if event == "return":
                stack.pop()
                add(tops, top())
            return local

        return local

    sys.settrace(tracer)
    try:
        run(cfg)
    finally:
        sys.settrace(None)
    return calls, tops


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--case", choices=("train", "resume", "transfer"), default="train")
    parser.add_argument("--show", action="store_true", help="print the walk itself")
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    base = OmegaConf.merge(TINY, OmegaConf.from_dotlist(args.overrides))
    folder = Path(tempfile.mkdtemp())
    if args.case != "train":
        run(to_config(OmegaConf.merge(base, {"output_dir": str(folder / "trained")})))
    extra = {
        "train": {"output_dir": str(folder / "run")},
        "resume": {
            "output_dir": str(folder / "trained"),
            "resume": True,
            "collector": {"total_frames": 512},
        },
        "transfer": {
            "output_dir": str(folder / "run"),
            "mode": "transfer",
            "env": {"goals": "test"},
            "transfer": {
                "checkpoint": str(folder / "trained" / "checkpoint.pt"),
                "mode": "finetune",
            },
        },
    }[args.case]
    walks = trace_walks(to_config(OmegaConf.merge(base, extra)))
    for name, walk in zip(("calls", "stack"), walks):
        visits = collections.Counter(walk)
        print(
            f"{args.case}, {name}: {len(visits)} modules, {len(walk)} visits, "
            f"{len(walk) - len(visits)} returns to a module already left "
            f"({', '.join(f'{m} {n}' for m, n in visits.most_common())})"
        )
        if args.show:
            print("  " + " -> ".join(walk))


if __name__ == "__main__":
    main()
