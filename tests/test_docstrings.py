"""Every module's docstring examples run (doctest), and every public name has one.

The modules are discovered, not listed: a new module is covered as soon as it exists.
Modules of an extra that is not installed are skipped.
"""

from __future__ import annotations

import doctest
import importlib
import importlib.util
import inspect
import pkgutil

import pytest

import torchrl_sosf

MODULES = sorted(
    m.name for m in pkgutil.walk_packages(torchrl_sosf.__path__, prefix="torchrl_sosf.")
)
# module prefix -> the extra's import that it needs
EXTRAS = {
    "torchrl_sosf.envs.reacher": "metaworld",
    "torchrl_sosf.envs.doom": "vizdoom",
}
# public names still without an example (owned by the experiments work; see the docs
# issue): the check below fails once one of these gets an example, so the list shrinks.
NO_EXAMPLE_YET = {
    "torchrl_sosf.paper.reproduce": {"ReproduceConfig", "reproduce"},
}


def _import(name: str):
    for prefix, extra in EXTRAS.items():
        if name.startswith(prefix) and importlib.util.find_spec(extra) is None:
            pytest.skip(f"needs the extra providing {extra!r}")
    return importlib.import_module(name)


def _public_defs(module) -> dict[str, object]:
    """Classes and functions defined in ``module`` (not imported into it), not private."""
    return {
        name: obj
        for name, obj in vars(module).items()
        if not name.startswith("_")
        and (inspect.isclass(obj) or inspect.isfunction(obj))
        and getattr(obj, "__module__", None) == module.__name__
    }


def test_every_module_is_found():
    assert len(MODULES) >= 20 and "torchrl_sosf.envs.gym_registration" in MODULES


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    module = _import(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
    if _public_defs(module) and name not in NO_EXAMPLE_YET:
        assert result.attempted > 0, f"{name} has no examples"


@pytest.mark.parametrize("name", MODULES)
def test_every_public_class_and_function_has_an_example(name):
    module = _import(name)
    missing = {n for n, obj in _public_defs(module).items() if ">>>" not in (obj.__doc__ or "")}
    allowed = NO_EXAMPLE_YET.get(name, set())
    assert missing <= allowed, f"{name}: no docstring example for {sorted(missing - allowed)}"
    assert not allowed - missing, (
        f"{name}: now has examples, drop from NO_EXAMPLE_YET: {sorted(allowed - missing)}"
    )
