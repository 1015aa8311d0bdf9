"""The reusable library (losses, modules, envs) imports no experiment, paper, Hydra or
plotting code; the training loop imports no paper or plotting code."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("hydra", "omegaconf", "matplotlib")


def _imported_after(statement: str) -> list[str]:
    """Modules in ``sys.modules`` after ``statement``, in a fresh interpreter."""
    code = f"import json, sys\n{statement}\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def _offending(modules: list[str], roots: tuple[str, ...], prefixes: tuple[str, ...]):
    return [m for m in modules if m.split(".")[0] in roots or m.startswith(prefixes)]


@pytest.fixture(scope="module")
def library_modules() -> list[str]:
    return _imported_after(
        "import torchrl_sosf\n"
        "from torchrl_sosf import envs, modules, objectives\n"
        "assert objectives.SecondOrderSFLoss and modules.SFValueOperator and envs.AxesEnv"
    )


def test_library_import_is_losses_modules_and_envs(library_modules):
    assert "torchrl_sosf.objectives.sf_loss" in library_modules  # the import did happen
    assert "torchrl" in library_modules
    bad = _offending(library_modules, HEAVY, ("torchrl_sosf.experiments", "torchrl_sosf.paper"))
    assert bad == [], f"the library imported experiment / paper / Hydra / plotting code: {bad}"


def test_bare_package_import_loads_no_subpackage():
    modules = _imported_after("import torchrl_sosf")
    assert [m for m in modules if m.startswith("torchrl_sosf.")] == []
    assert "torch" not in modules


def test_training_loop_imports_no_paper_or_plotting_code():
    modules = _imported_after("import torchrl_sosf.experiments, torchrl_sosf.experiments.loop")
    assert "torchrl_sosf.experiments.loop" in modules
    bad = _offending(
        modules, ("hydra", "matplotlib"), ("torchrl_sosf.paper", "torchrl_sosf.experiments.plots")
    )
    assert bad == [], f"the training loop imported paper / Hydra / plotting code: {bad}"


def test_unknown_attribute_is_an_attribute_error():
    import torchrl_sosf

    with pytest.raises(AttributeError, match="no attribute 'experiment'"):
        torchrl_sosf.experiment  # noqa: B018
