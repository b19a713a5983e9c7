"""Shared fixtures, and the ``requires`` marker for tests of optional parts.

``@pytest.mark.requires("ompl")`` (any number of module names) skips a test, with the reason and
the extra to install, when one of the modules does not import; the optional parts are OMPL
(``ompl``: the planners extra), Stable-Baselines3 (``stable_baselines3``, ``torch``: the rl
extra), ``pygame`` (the render extra) and Ray (``ray``). A test file that cannot even be imported
without a module calls :func:`pytest.importorskip` at its top instead.
"""

from __future__ import annotations

import functools
import importlib

import pytest

from ej_gym.task.scenario import Scenario, load_scenario

OPTIONAL_MODULES: dict[str, str] = {
    "ompl": "OMPL, the planners extra: pip install -e '.[planners]'",
    "stable_baselines3": "Stable-Baselines3, the rl extra: pip install -e '.[rl]'",
    "torch": "torch, the rl extra: pip install -e '.[rl]'",
    "pygame": "pygame, the render extra: pip install -e '.[render]'",
    "matplotlib": "matplotlib, the render extra: pip install -e '.[render]'",
    "ray": "Ray: pip install ray",
}
"""The optional modules the ``requires`` marker knows, with what to install."""


@functools.cache
def importable(module: str) -> bool:
    """Whether ``module`` imports (cached for the session)."""
    try:
        importlib.import_module(module)
    except Exception:  # ImportError, or a broken binary wheel
        return False
    return True


def pytest_runtest_setup(item: pytest.Item) -> None:
    for mark in item.iter_markers("requires"):
        if not mark.args:
            raise pytest.UsageError(f"{item.nodeid}: requires() needs module names")
        for module in mark.args:
            if not importable(module):
                what = OPTIONAL_MODULES.get(module, module)
                pytest.skip(f"needs {module} ({what}), which does not import")


@pytest.fixture(scope="session")
def paper() -> Scenario:
    """The paper's scenario (``paper-5r``)."""
    return load_scenario("paper-5r")


@pytest.fixture(scope="session")
def planar2r() -> Scenario:
    """The two-link planar preset (``planar-2r``)."""
    return load_scenario("planar-2r")
