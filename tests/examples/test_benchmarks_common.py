"""benchmarks/_common.py: the options and the load-average header the benchmarks share."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _common():
    spec = importlib.util.spec_from_file_location("_common", ROOT / "benchmarks" / "_common.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_load_header_is_the_benchmarks_line(monkeypatch):
    """The text bench_doom_env.py / bench_doom_learner.py printed before they shared it."""
    common = _common()
    loads = iter([(4.2, 3.5, 3.0), (5.0, 3.6, 3.1), (5.5, 3.7, 3.2), (6.0, 3.8, 3.3)])
    monkeypatch.setattr(os, "getloadavg", lambda: next(loads))
    load = common.LoadAverage()
    load.round()
    load.round()
    load.stop()
    cpus = os.cpu_count()
    assert load.header() == (
        f"{cpus} CPUs, load average (1, 5, 15 min) before 4.2 3.5 3.0, after 6.0 3.8 3.3"
    )
    assert load.header(rounds=True) == (
        f"{cpus} CPUs, load average (1, 5, 15 min) before 4.2 3.5 3.0, after 6.0 3.8 3.3; "
        "1-min load after each round: 5.0 5.5"
    )


def test_parser_options():
    common = _common()
    p = common.make_parser("First line.\n\nMore.")
    common.add_seed(p, 7)
    common.add_threads(p, None)
    common.add_repeats(p, 3, "rounds", name="--rounds")
    assert p.description == "First line."
    assert vars(p.parse_args([])) == {"seed": 7, "threads": None, "rounds": 3}
    assert vars(p.parse_args(["--seed", "1", "--threads", "2", "--rounds", "5"])) == {
        "seed": 1,
        "threads": 2,
        "rounds": 5,
    }


def test_a_benchmark_loaded_by_path_finds_it():
    """benchmarks/ is no package: a script imported by path (as the tests and
    torchrl_sosf.paper.transfer_benchmark do) still imports _common, from a foreign cwd."""
    code = (
        "import importlib.util, sys\n"
        f"spec = importlib.util.spec_from_file_location('m', {str(ROOT / 'benchmarks' / 'reacher_reward_fit.py')!r})\n"
        "m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m)\n"
        "print(m.make_parser.__module__)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd="/", capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "_common"
