"""The layers of docs/architecture.md: every import statement of an ej_gym module names only
its own layer or the layers it may import (type-checking imports included), and ej_gym never
imports planners; no function of ej_gym or planners takes 15 or more parameters and no module
docstring runs past 20 lines, but for the exceptions listed here with their reasons."""

from __future__ import annotations

import ast
import re
import unicodedata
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


# -- long signatures and long module docstrings ---------------------------------------------------

MAX_PARAMETERS = 15
"""A function with this many parameters or more (``self`` and ``cls`` not counted) is a long
signature: it needs a justification, and the house allows at most three."""

JUSTIFIED_LONG_SIGNATURES = {
    ("ej_gym/envs/elastic_arm.py", "__init__"): "the Gymnasium contract: gym.make forwards typed "
    "keyword arguments one by one",
    ("ej_gym/envs/elastic_arm_vector.py", "__init__"): "the same contract, for the vector env",
    ("ej_gym/envs/task_kernels.py", "exact_task_step"): "the single env's per-step call from "
    "Python: numba unboxes positional arrays faster than tuples (scripts/bench.py times it)",
}
"""The long signatures the house keeps, with the reason; each also carries a ``# Parameters:``
comment directly above its ``def`` (or its first decorator) saying why."""

PENDING_LONG_SIGNATURES: dict[tuple[str, str], str] = {}
"""Long signatures still to be shortened, in code another change owns. An entry is removed once
its function is shortened: the test fails on a stale entry."""

MAX_MODULE_DOCSTRING_LINES = 20
"""A module docstring states what the module is for and its contract in a paragraph or two; the
long arguments live in the docs."""

LONG_MODULE_DOCSTRINGS = {
    "ej_gym/certificates/box.py": "the Init-slice box certificate; its proofs move to the docs",
    "ej_gym/certificates/rollout.py": "the rollout certificate; its proofs move to the docs",
    "ej_gym/certificates/robust_tube.py": "the robust tube; its proofs move to the docs",
    "ej_gym/certificates/sets/quadratic.py": "the quadratic sets; the proofs move to the docs",
    "ej_gym/certificates/sets/base.py": "the CertifiedSet protocol; to be shortened",
    "ej_gym/certificates/checker.py": "the proof checker, new; its argument moves to the docs",
    "ej_gym/certificates/enclosure.py": "the interval enclosure, new; the same",
    "ej_gym/synthesis/executors.py": "the executors, being reworked; to be shortened",
}
"""Module docstrings still longer than :data:`MAX_MODULE_DOCSTRING_LINES`, all in modules another
change is rewriting; an entry is removed once its docstring is short (the test fails on a stale
entry)."""


def _sources() -> list[Path]:
    return sorted([*(ROOT / "ej_gym").rglob("*.py"), *(ROOT / "planners").rglob("*.py")])


def _parameter_count(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    a = node.args
    k = len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs)
    k += (a.vararg is not None) + (a.kwarg is not None)
    first = (a.posonlyargs + a.args)[:1]
    if first and first[0].arg in ("self", "cls"):
        k -= 1
    return k


def _comment_above(lines: list[str], node: ast.FunctionDef | ast.AsyncFunctionDef) -> list[str]:
    """The comment lines directly above the function's first decorator (or its ``def``)."""
    first = min([node.lineno, *(d.lineno for d in node.decorator_list)]) - 1  # 0-based
    out: list[str] = []
    k = first - 1
    while k >= 0 and lines[k].strip().startswith("#"):
        out.insert(0, lines[k].strip())
        k -= 1
    return out


def _long_signatures() -> dict[tuple[str, str], tuple[int, list[str]]]:
    found = {}
    for path in _sources():
        text = path.read_text()
        lines = text.splitlines()
        rel = path.relative_to(ROOT).as_posix()
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                count = _parameter_count(node)
                if count >= MAX_PARAMETERS:
                    found[(rel, node.name)] = (count, _comment_above(lines, node))
    return found


def test_the_parameter_count_counts_every_kind_of_parameter():
    tree = ast.parse("class C:\n    def f(self, a, /, b, *c, d, **e): pass\ndef g(x, y=1): pass")
    counts = {n.name: _parameter_count(n) for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    assert counts == {"f": 5, "g": 2}
    lines = ["# Parameters: why", "@decorator", "def h(): pass"]
    node = ast.parse("\n".join(lines)).body[0]
    assert isinstance(node, ast.FunctionDef)
    assert _comment_above(lines, node) == ["# Parameters: why"]


def test_at_most_three_long_signatures_each_justified():
    found = _long_signatures()
    assert len(JUSTIFIED_LONG_SIGNATURES) <= 3
    assert all(len(reason) > 20 for reason in JUSTIFIED_LONG_SIGNATURES.values())
    unexpected = sorted(set(found) - set(JUSTIFIED_LONG_SIGNATURES) - set(PENDING_LONG_SIGNATURES))
    assert not unexpected, (
        f"functions with {MAX_PARAMETERS} or more parameters (take a frozen options dataclass, "
        f"or small tuples in a numba kernel): {unexpected}"
    )
    for key in sorted(JUSTIFIED_LONG_SIGNATURES):
        assert key in found, f"{key} no longer has a long signature: remove it from the list"
        comment = found[key][1]
        assert comment and comment[0].startswith("# Parameters:") and len(" ".join(comment)) > 60, (
            f"{key}: a long signature needs a '# Parameters:' comment above it saying why"
        )
    stale = sorted(set(PENDING_LONG_SIGNATURES) - set(found))
    assert not stale, f"shortened, remove from PENDING_LONG_SIGNATURES: {stale}"


def test_module_docstrings_are_a_paragraph():
    long = {}
    for path in _sources():
        doc = ast.get_docstring(ast.parse(path.read_text()), clean=False)
        if doc is not None and len(doc.splitlines()) > MAX_MODULE_DOCSTRING_LINES:
            long[path.relative_to(ROOT).as_posix()] = len(doc.splitlines())
    unexpected = {p: n for p, n in long.items() if p not in LONG_MODULE_DOCSTRINGS}
    assert not unexpected, (
        f"module docstrings over {MAX_MODULE_DOCSTRING_LINES} lines (move the long argument to "
        f"the docs and cite it): {unexpected}"
    )
    stale = sorted(set(LONG_MODULE_DOCSTRINGS) - set(long))
    assert not stale, f"short now, remove from LONG_MODULE_DOCSTRINGS: {stale}"


def _anchors(page: Path) -> set[str]:
    """The anchors MkDocs gives the headings of a page (as ``tests/examples/test_docs.slug``)."""
    out = set()
    for heading in re.findall(r"^#{1,6} (.+)$", page.read_text(), flags=re.M):
        text = unicodedata.normalize("NFKD", heading).encode("ascii", "ignore").decode()
        text = re.sub(r"[^\w\s-]", "", text).strip().lower()
        out.add(re.sub(r"[-\s]+", "-", text))
    return out


def test_docs_pages_cited_in_the_code_exist_with_their_anchors():
    """A docstring that sends its long argument to ``docs/PAGE.md#anchor`` points at a real
    heading (theory.md's anchors are checked by tests/examples/test_docs.py as well)."""
    cited = re.compile(r"docs/([\w/-]+\.md)(?:#([\w-]+))?")
    missing = []
    for path in _sources():
        for page, anchor in cited.findall(path.read_text()):
            target = ROOT / "docs" / page
            if not target.is_file() or (anchor and anchor not in _anchors(target)):
                missing.append(f"{path.relative_to(ROOT)}: docs/{page}#{anchor}")
    assert not missing, missing
