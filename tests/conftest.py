"""Shared test fixtures.

The tests mirror the package: ``tests/modules``, ``tests/objectives``, ``tests/envs``,
``tests/experiments`` for the library, ``tests/examples`` for the scripts under
``examples/`` and ``benchmarks/``; the repository-wide checks (README, docs, docstrings)
and the package-root modules (``_compat``, ``_validation``) sit at the top.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository's root folder (where README.md, examples/ and benchmarks/ live)."""
    return REPO_ROOT


@pytest.fixture(scope="session")
def run_script() -> Callable[..., subprocess.CompletedProcess]:
    """Runs ``python <repo>/<path> *args`` from the repository root and returns the process.

    ``hydra=True`` adds ``hydra.run.dir=<a fresh temp dir>`` so Hydra's own run folder
    (``.hydra/``, logs) stays out of the repository; ``env`` adds variables to the
    environment (warnings are silenced, as a user sees them).
    """

    def run(
        path: str,
        *args: str,
        hydra: bool = False,
        env: dict[str, str] | None = None,
        timeout: float = 600,
    ) -> subprocess.CompletedProcess:
        extra = [f"hydra.run.dir={tempfile.mkdtemp(prefix='hydra-')}"] if hydra else []
        return subprocess.run(
            [sys.executable, str(REPO_ROOT / path), *args, *extra],
            capture_output=True,
            text=True,
            cwd=REPO_ROOT,
            env=dict(os.environ, PYTHONWARNINGS="ignore", **(env or {})),
            timeout=timeout,
        )

    return run


@pytest.fixture
def train_doom(tmp_path, run_script) -> Callable[..., subprocess.CompletedProcess]:
    """Runs ``examples/train_doom.py *overrides`` with one torch thread, the Doom cache and
    Hydra's run folder under ``tmp_path``."""

    def run(*overrides: str, timeout: float = 180) -> subprocess.CompletedProcess:
        return run_script(
            "examples/train_doom.py",
            *overrides,
            f"hydra.run.dir={tmp_path / 'hydra'}",
            env={
                "HYDRA_FULL_ERROR": "1",
                "OMP_NUM_THREADS": "1",
                "TORCHRL_SOSF_DOOM_CACHE": str(tmp_path / "doom_cache"),
            },
            timeout=timeout,
        )

    return run
