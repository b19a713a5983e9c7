"""The documentation's code runs, its links stay inside the repository, and every
``docs/theory.md#anchor`` cited in the code exists."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import unicodedata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"


def python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)


def slug(heading: str) -> str:
    """The anchor MkDocs' table of contents (and GitHub) gives a plain heading."""
    text = unicodedata.normalize("NFKD", heading).encode("ascii", "ignore").decode()
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def theory_anchors() -> set[str]:
    text = (DOCS / "theory.md").read_text()
    return {slug(h) for h in re.findall(r"^#{2,4} (.+)$", text, flags=re.M)}


@pytest.mark.parametrize("page", ["getting-started.md", "certificates.md"])
def test_python_blocks_of_the_docs_run(page, tmp_path):
    blocks = python_blocks(DOCS / page)
    assert blocks, f"docs/{page} has no python block"
    for i, code in enumerate(blocks):
        env = {**os.environ, "PYTHONPATH": str(ROOT), "SDL_VIDEODRIVER": "dummy"}
        res = subprocess.run(
            [sys.executable, "-c", code],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=600,
            env=env,
        )
        assert res.returncode == 0, f"docs/{page} block {i}:\n{code}\n{res.stderr}"


def test_theory_anchor_table_lists_real_headings():
    text = (DOCS / "theory.md").read_text()
    anchors = theory_anchors()
    listed = set(re.findall(r"\| \[`([a-z0-9-]+)`\]\(#", text))
    assert len(listed) >= 15
    assert listed <= anchors, listed - anchors
    for must in [
        "model",
        "mass-matrix",
        "feedback-linearization",
        "linear-design",
        "caf",
        "rollout-certificate",
        "i1-caf-decay",
        "i5-clearance-in-continuous-time",
        "i6-goal",
        "floating-point",
        "box-certificate",
        "joint-tube",
        "directional-clearance",
        "box-program",
        "corner-test",
        "disjoint-boxes",
        "synthesis",
        "claims",
    ]:
        assert must in anchors, must


def test_theory_anchors_cited_in_the_code_exist():
    anchors = theory_anchors()
    cited = {}
    for path in [*ROOT.glob("ej_gym/**/*.py"), *ROOT.glob("planners/**/*.py"), *DOCS.glob("*.md")]:
        for anchor in re.findall(r"theory\.md#([A-Za-z0-9_-]+)", path.read_text()):
            cited.setdefault(anchor, path.relative_to(ROOT))
    cited.pop("anchor", None)  # the placeholder of "cite them as docs/theory.md#anchor"
    missing = {a: str(p) for a, p in cited.items() if a not in anchors}
    assert not missing, f"cited anchors missing from docs/theory.md: {missing}"


def test_docs_and_readme_stay_inside_the_repository():
    pages = [ROOT / "README.md", ROOT / "CITATION.cff", *DOCS.rglob("*.md")]
    for page in pages:
        text = page.read_text()
        assert "../shared" not in text and "DESIGN.md" not in text, page


def readme_commands() -> list[str]:
    """The README's first ```bash block's commands, as .ci/run reads them (line 1: the main
    job, line 2: the tests)."""
    block = re.search(r"```bash\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
    assert block, "README.md has no bash block"
    return [
        line for line in block.group(1).splitlines() if line.strip() and not line.startswith("#")
    ]


def _extras() -> dict[str, list[str]]:
    import tomllib

    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]


def _requirements(extras: list[str]) -> set[str]:
    """The distributions the extras install (the project's own extras followed)."""
    table, found, todo = _extras(), set(), list(extras)
    seen: set[str] = set()
    while todo:
        extra = todo.pop()
        if extra in seen:
            continue
        seen.add(extra)
        for req in table[extra]:
            inner = re.match(r"ej-gym\[([^\]]+)\]", req)
            if inner:
                todo += [e.strip() for e in inner.group(1).split(",")]
            else:
                found.add(re.split(r"[<>=!~\[ ;]", req, maxsplit=1)[0].lower())
    return found


def test_the_main_job_installs_no_torch():
    """The README's main-job line installs extras without torch or Stable-Baselines3 (on an
    ordinary machine an unpinned index serves torch's CUDA build), and the getting-started page
    shows the same two lines and the CPU-only install."""
    main_line, test_line = readme_commands()[:2]
    extras = re.search(r'pip install -e "\.\[([^\]]*)\]"', main_line)
    assert extras and "ej-gym synthesize" in main_line, main_line
    installed = _requirements([e.strip() for e in extras.group(1).split(",")])
    assert not installed & {"torch", "stable-baselines3"}, installed
    assert "pytest" in test_line
    page = (DOCS / "getting-started.md").read_text()
    assert main_line in page and test_line in page
    for text in (page, (ROOT / "README.md").read_text()):
        assert "--index-url https://download.pytorch.org/whl/cpu" in text


def test_synthesize_imports_no_torch(tmp_path):
    """``ej-gym synthesize`` with the default demonstrator runs with torch and SB3 unimportable
    and imports neither."""
    code = (
        "import sys, importlib.abc\n"
        "class Block(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('torch', 'stable_baselines3'):\n"
        "            raise ImportError(f'{name} is blocked')\n"
        "sys.meta_path.insert(0, Block())\n"
        "from ej_gym.cli import main\n"
        "code = main(['synthesize', '--scenario', 'planar-2r', '--max-demos', '1', '--workers',"
        " '1', '--no-progress', '-q', '--out', sys.argv[1]])\n"
        "assert code == 3, code\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('torch', 'stable_baselines3')]\n"
        "assert not bad, bad\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    res = subprocess.run([sys.executable, "-c", code, str(tmp_path / "run")], capture_output=True,
                         text=True, timeout=600, env=env, cwd=tmp_path)  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]


def test_ci_docs_check_can_fail(tmp_path):
    """.ci/run builds the docs in strict mode without --quiet (which hides warnings, so strict
    mode never counted one): with its very flags, a page with a broken link fails the build."""
    ci = (ROOT / ".ci" / "run").read_text()
    line = next(x for x in ci.splitlines() if "bin/mkdocs build" in x and not x.startswith("#"))
    flags = line.split("mkdocs build", 1)[1].split()
    assert "--strict" in flags and "--quiet" not in flags and "-q" not in flags, line
    mkdocs = Path(sys.executable).with_name("mkdocs")
    if not mkdocs.exists():
        pytest.skip("mkdocs is not installed (the docs extra)")
    (tmp_path / "docs").mkdir()
    (tmp_path / "mkdocs.yml").write_text("site_name: t\nnav:\n  - index.md\n")
    site = tmp_path / "site"
    argv = [str(mkdocs), "build", *(str(site) if f == '"$site_dir"' else f for f in flags)]
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    (tmp_path / "docs" / "index.md").write_text("# t\n\nfine\n")
    assert subprocess.run(argv, cwd=tmp_path, capture_output=True, env=env).returncode == 0
    (tmp_path / "docs" / "index.md").write_text("# t\n\n[broken](missing.md)\n")
    res = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, env=env)
    assert res.returncode != 0, res.stdout + res.stderr


_OUTSIDE = re.compile(
    r"\.\./shared|DESIGN\.md|\(issue \d+\)|\bissue #?\d+\b|\bTODO\b|\bXXX\b", re.I
)
_MEASURED = re.compile(
    r"\b(measured|took|on this machine|on \d+ cores|development machine)\b[^.\n]{0,60}?"
    r"\d+(\.\d+)?\s?(ns|us|µs|ms|s|seconds|minutes|x|steps/s)\b",
    re.I,
)


def _docstrings_and_comments(path: Path) -> list[tuple[int, str]]:
    import ast
    import io
    import tokenize

    src = path.read_text()
    texts = []
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            doc = ast.get_docstring(node, clean=False)
            if doc:
                texts.append((getattr(node, "lineno", 1), doc))
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type == tokenize.COMMENT:
            texts.append((tok.start[0], tok.string))
    return texts


def test_code_speaks_of_the_project_only():
    """Docstrings and comments cite nothing outside the repository (no design notes, no issue
    numbers) and quote no measured timings: those live in the tables scripts/ regenerates."""
    found = []
    sources = [
        *ROOT.glob("ej_gym/**/*.py"),
        *ROOT.glob("planners/**/*.py"),
        *ROOT.glob("scripts/*.py"),
    ]
    for path in sources:
        for line, text in _docstrings_and_comments(path):
            for pattern in (_OUTSIDE, _MEASURED):
                for m in pattern.finditer(text):
                    found.append(f"{path.relative_to(ROOT)}:{line}: {m.group(0)!r}")
    assert not found, "\n".join(found)
