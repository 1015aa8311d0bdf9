"""What the benchmark scripts share: their command line's common options, the load header.

A benchmark imports it after putting its own folder first on ``sys.path`` (``benchmarks/``
is no package; a script run as ``python benchmarks/x.py`` has it there already, a loader by
path, such as the tests, does not)::

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _common import LoadAverage, add_seed, make_parser  # noqa: E402

Examples:
    >>> p = make_parser(__doc__)
    >>> add_seed(p); add_threads(p); add_repeats(p, 3, "rounds")
    >>> p.description
    "What the benchmark scripts share: their command line's common options, the load header."
    >>> vars(p.parse_args(["--seed", "1"]))
    {'seed': 1, 'threads': 1, 'repeats': 3}
    >>> load = LoadAverage()
    >>> load.round(); load.stop()
    >>> load.header(rounds=True).startswith(f"{os.cpu_count()} CPUs, load average (1, 5, 15 min)")
    True
"""

from __future__ import annotations

import argparse
import os

__all__ = ["LoadAverage", "add_repeats", "add_seed", "add_threads", "make_parser"]


def make_parser(doc: str | None, **kwargs) -> argparse.ArgumentParser:
    """An ``ArgumentParser`` described by the first line of the script's docstring."""
    return argparse.ArgumentParser(description=(doc or "").split("\n")[0], **kwargs)


def add_seed(parser: argparse.ArgumentParser, default: int = 0, help: str | None = None) -> None:
    """``--seed`` (an int)."""
    parser.add_argument("--seed", type=int, default=default, help=help)


def add_threads(
    parser: argparse.ArgumentParser, default: int | None = 1, help: str = "torch.set_num_threads"
) -> None:
    """``--threads``: the value for ``torch.set_num_threads``."""
    parser.add_argument("--threads", type=int, default=default, help=help)


def add_repeats(
    parser: argparse.ArgumentParser, default: int, help: str | None = None, name: str = "--repeats"
) -> None:
    """``--repeats`` (or ``name``): how many rounds the variants take turns for."""
    parser.add_argument(name, type=int, default=default, help=help)


class LoadAverage:
    """The machine's load average before a benchmark, after each round and after it.

    Other work on a shared machine slows every variant; the header says how much there was.
    Built when the measurement starts; :meth:`round` after each round, :meth:`stop` at the end.
    """

    def __init__(self) -> None:
        self.before = os.getloadavg()
        self.rounds: list[float] = []
        self.after: tuple[float, float, float] | None = None

    def round(self) -> None:
        """Records the 1-minute load after a round."""
        self.rounds.append(os.getloadavg()[0])

    def stop(self) -> None:
        """Records the load average at the end."""
        self.after = os.getloadavg()

    def header(self, rounds: bool = False) -> str:
        """``N CPUs, load average (1, 5, 15 min) before a b c, after d e f`` (and, with
        ``rounds``, ``; 1-min load after each round: ...``)."""
        after = self.after if self.after is not None else os.getloadavg()
        b, a = self.before, after
        text = (
            f"{os.cpu_count()} CPUs, load average (1, 5, 15 min) before {b[0]:.1f} {b[1]:.1f} "
            f"{b[2]:.1f}, after {a[0]:.1f} {a[1]:.1f} {a[2]:.1f}"
        )
        if rounds:
            text += f"; 1-min load after each round: {' '.join(f'{v:.1f}' for v in self.rounds)}"
        return text
