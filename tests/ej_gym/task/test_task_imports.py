"""The import graph of ej_gym.task has no circle: every import between its modules, at module
level or inside a function (those run too), counted; only the ``if TYPE_CHECKING:`` imports,
which never run, left out. And the names the docs show stay importable where they show them."""

from __future__ import annotations

import ast
from pathlib import Path

import ej_gym
import ej_gym.task
import ej_gym.task.scenario

ROOT = Path(ej_gym.__file__).resolve().parent.parent
TASK = ROOT / "ej_gym" / "task"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST, modules: set[str], package: str) -> set[str]:
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name in modules)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1])
                base = f"{base}.{node.module}" if node.module else base
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                if sub in modules:
                    found.add(sub)
                elif base in modules:
                    found.add(base)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


def _graph() -> dict[str, set[str]]:
    paths = sorted(TASK.rglob("*.py"))
    modules = {_module_name(p) for p in paths}
    graph = {}
    for path in paths:
        name = _module_name(path)
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        graph[name] = _imports(ast.parse(path.read_text()), modules, package) - {name}
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def walk(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return [*stack[stack.index(nxt) :], nxt]
            if nxt not in state and (found := walk(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := walk(node)):
            return found
    return None


def test_no_import_circle_in_ej_gym_task() -> None:
    graph = _graph()
    assert "ej_gym.task.scenario" in graph and "ej_gym.task.arrays" in graph["ej_gym.task.scenario"]
    assert _cycle(graph) is None, " -> ".join(_cycle(graph) or [])
    # the two circles there were: scenario <-> scenario_bounds, scenario <-> arrays
    assert "ej_gym.task.scenario" not in graph["ej_gym.task.scenario_bounds"]
    assert "ej_gym.task.scenario" not in graph["ej_gym.task.arrays"]


def test_the_cycle_finder_finds_one() -> None:
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_the_public_names_stay_where_the_docs_show_them() -> None:
    names = (
        "Scenario", "load_scenario", "InitSet", "JointBoxGoal", "DesignSpec", "ScenarioError",
        "ScenarioWarning", "SCENARIO_PRESETS",
    )  # fmt: skip
    for name in names:
        obj = getattr(ej_gym.task.scenario, name)
        assert getattr(ej_gym.task, name) is obj and getattr(ej_gym, name) is obj, name
    assert "paper-5r" in ej_gym.SCENARIO_PRESETS


def test_no_module_of_ej_gym_task_runs_past_900_lines() -> None:
    long = {p.name: n for p in TASK.rglob("*.py") if (n := len(p.read_text().splitlines())) > 900}
    assert not long, long
