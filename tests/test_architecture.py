"""The layers of docs/architecture.md: every import statement of an ej_gym module names only
its own layer or the layers it may import (type-checking imports included), and ej_gym never
imports planners."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

ALLOWED = {
    "model": set(),
    "task": {"model"},
    "certificates": {"model", "task"},
    "coverage": {"model", "task", "certificates"},
    "demonstrators": {"model", "task", "certificates"},
    "envs": {"model", "task"},
    "wrappers": {"model", "task", "certificates", "coverage", "envs"},
    "synthesis": {"model", "task", "certificates", "coverage", "demonstrators"},
}
"""Layer -> the layers it may import (``ej_gym`` itself, for ``__version__``, is allowed to
all; the top layers plotting, teach and cli may import every layer)."""


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append(node.module)
        elif isinstance(node, ast.Import):
            out.extend(a.name for a in node.names)
    return out


def test_every_module_imports_only_the_layers_below_it():
    bad = []
    for path in sorted((ROOT / "ej_gym").rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        layer = parts[1] if len(parts) > 2 else None
        for name in _imports(path):
            top = name.split(".")
            if top[0] == "planners":
                bad.append(f"{path.relative_to(ROOT)} imports {name}")
            if layer not in ALLOWED or top[0] != "ej_gym" or len(top) < 2:
                continue
            other = top[1]
            if other != layer and other in {*ALLOWED, "plotting", "teach", "cli"}:
                if other not in ALLOWED[layer]:
                    bad.append(f"{path.relative_to(ROOT)} ({layer}) imports {name}")
    assert not bad, "\n".join(bad)


def test_the_architecture_page_lists_every_layer():
    text = (ROOT / "docs" / "architecture.md").read_text()
    for layer in (*ALLOWED, "plotting", "teach", "cli"):
        assert f"`ej_gym.{layer}`" in text, layer
