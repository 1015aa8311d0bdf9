"""The DQN -> second-order SF tutorial: the page's diff is the real diff, and both scripts run."""

from __future__ import annotations

import ast
import difflib
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples" / "tutorial"
PAGE = ROOT / "docs" / "tutorial_dqn_to_sf.md"


def _code(name: str) -> list[str]:
    """The script without its module docstring (which describes the file, not the swap)."""
    text = (EXAMPLES / name).read_text()
    doc = ast.parse(text).body[0]
    return text.splitlines()[doc.end_lineno :]


def script_diff() -> str:
    lines = difflib.unified_diff(
        _code("dqn_stock.py"),
        _code("dqn_to_sf.py"),
        "dqn_stock.py",
        "dqn_to_sf.py",
        n=1,
        lineterm="",
    )
    return "\n".join(lines) + "\n"


def test_page_shows_the_real_diff():
    (block,) = re.findall(r"```diff\n(.*?)```", PAGE.read_text(), flags=re.S)
    assert block == script_diff(), (
        "docs/tutorial_dqn_to_sf.md is out of date; paste the output of "
        "`python tests/examples/test_tutorial.py`"
    )


def test_the_swap_is_diff_sized():
    changed = [
        line for line in script_diff().splitlines()[2:] if line[:1] in "+-" and line[1:].strip()
    ]
    assert 0 < len(changed) <= 14, changed
    assert any("SecondOrderSFLoss(model" in line for line in changed if line.startswith("+"))
    assert any("DQNLoss(model" in line for line in changed if line.startswith("-"))


def _run(name: str, frames: int) -> float:
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / name), "--total-frames", str(frames)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    (score,) = re.findall(
        r"score \(mean reward per step, last 1000 steps\): (-?[\d.]+)", proc.stdout
    )
    return float(score)


def test_sf_script_runs():
    score = _run("dqn_to_sf.py", 7168)  # 5 random batches, then 2 with updates
    # rewards are minus distances; 25 steps from the origin are at most 16.5 + 2.64 away
    assert -19.2 < score <= 0.0


@pytest.mark.slow
def test_stock_dqn_script_runs():
    assert -19.2 < _run("dqn_stock.py", 7168) <= 0.0


def test_sf_script_uses_the_sf_loss():
    tree = ast.parse((EXAMPLES / "dqn_to_sf.py").read_text())
    names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    assert "SecondOrderSFLoss" in names and "DQNLoss" not in names and "QValueActor" not in names


if __name__ == "__main__":  # prints the diff block of docs/tutorial_dqn_to_sf.md
    print(script_diff(), end="")
