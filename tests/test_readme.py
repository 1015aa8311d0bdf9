"""README: exactly two set-up commands at the top, CI runs the second, the snippet runs."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README, flags=re.S)


def test_two_setup_commands_on_top_and_ci_runs_the_test_one():
    head = README.split("---", 1)[0]
    commands = re.findall(r"```bash\n(.*?)```", head, flags=re.S)
    assert len(commands) == 2, "README must start with exactly two set-up commands"
    main_job, tests = (c.strip() for c in commands)
    assert "pip install" in main_job and "python examples/train.py" in main_job
    assert "pip install" in tests and "pytest" in tests
    assert tests in (ROOT / ".ci" / "run").read_text(), ".ci/run must run the README test command"


def test_pipeline_snippet_runs(monkeypatch):
    (snippet,) = [b for b in _blocks("python") if "Collector(" in b]
    # same code, a few batches instead of 300k frames
    snippet = snippet.replace("total_frames=300_000", "total_frames=2048").replace(
        "range(32)", "range(2)"
    )
    namespace: dict = {}
    exec(compile(snippet, "README.md", "exec"), namespace)
    assert namespace["out"]["loss_psi"].item() >= 0
