"""The demonstrator registry (ej_gym.demonstrators.registry): register/make/names, parameterised
names, unknown names, entry-point discovery, every command resolving the same names; and the
layering rule that ej_gym never imports planners."""

from __future__ import annotations

import ast
import importlib.metadata
import pkgutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ej_gym
from ej_gym.cli import build_parser, make_demonstrator
from ej_gym.demonstrators import registry as demonstrators
from ej_gym.demonstrators.protocol import WaypointDemonstrator
from ej_gym.demonstrators.waypoints import witness_waypoints

ROOT = Path(__file__).resolve().parents[3]


class FakeDemonstrator:
    """Records how it was built."""

    def __init__(self, scenario, speed=1.0, path=None, **extra):
        self.scenario = scenario
        self.speed = speed
        self.path = path
        self.extra = extra
        self.last_failure = None

    def demonstrate(self, x0, rng):  # pragma: no cover - never demonstrates here
        return None


@pytest.fixture
def registry(monkeypatch):
    """A registry restored after the test (entries and the plugin scan)."""
    monkeypatch.setattr(demonstrators, "_REGISTRY", dict(demonstrators._REGISTRY))
    monkeypatch.setattr(demonstrators, "_PLUGINS_LOADED", demonstrators._PLUGINS_LOADED)
    return demonstrators


FAKE = f"{__name__}:FakeDemonstrator"


def test_register_make_and_names(registry, planar2r):
    entry = registry.register("Fake", FAKE, description="fake at {speed}", speed=2.0)
    assert "Fake" in registry.names() and "Fake" in registry.usages()
    assert registry.entry("fAKE") is entry and registry.canonical(" fake ") == "Fake"
    made = registry.make("fake", planar2r)
    assert isinstance(made, FakeDemonstrator) and made.scenario is planar2r
    assert made.speed == 2.0  # the registered default
    assert registry.make("FAKE", planar2r, speed=3.0, tag="x").speed == 3.0  # kwargs win
    assert registry.make("fake", planar2r, tag="x").extra == {"tag": "x"}
    assert registry.describe("fake") == "fake at 2.0"
    with pytest.raises(ValueError, match="already registered"):
        registry.register("FAKE", FAKE)
    registry.register("fake", FAKE, override=True, speed=5.0)
    assert registry.make("Fake", planar2r).speed == 5.0
    names = registry.names()
    assert list(names) == sorted(names, key=str.lower) and len(set(names)) == len(names)
    for bad in ({"name": ""}, {"name": "a:b"}, {"entry_point": "no_colon"}):
        kwargs = {"name": "ok", "entry_point": FAKE, **bad}
        with pytest.raises(ValueError, match=r"name|entry_point"):
            registry.register(kwargs.pop("name"), kwargs.pop("entry_point"), **kwargs)


def test_registration_imports_nothing(registry, planar2r):
    registry.register("ghost", "no_such_package_xyz.module:Demonstrator", requires="ghosts")
    assert "ghost" in registry.names() and "no_such_package_xyz" not in sys.modules
    with pytest.raises(ValueError, match="ghost: needs ghosts: ModuleNotFoundError"):
        registry.make("ghost", planar2r)


def test_parameterised_names(registry, planar2r):
    registry.register("opt", FAKE, argument="path", metavar="PATH", argument_help="model path")
    registry.register("req", FAKE, argument="path", metavar="FILE", argument_required=True)
    assert registry.entry("opt").usage == "opt[:PATH]" and registry.entry("req").usage == "req:FILE"
    assert registry.make("opt", planar2r).path is None
    # the argument keeps its case and everything after the first colon (a Windows path too)
    assert registry.make("OPT:C:/Models/A.zip", planar2r).path == "C:/Models/A.zip"
    assert registry.canonical("OPT:C:/Models/A.zip") == "opt:C:/Models/A.zip"
    assert registry.make("req:w.json", planar2r).path == "w.json"
    with pytest.raises(ValueError, match=r"'req' needs an argument \(value\): req:FILE"):
        registry.make("req", planar2r)
    with pytest.raises(ValueError, match="'opt:' needs a model path after the colon"):
        registry.parse("opt:")
    with pytest.raises(ValueError, match="'witness' takes no argument"):
        registry.parse("witness:foo")
    # the built-in parameterised names
    assert registry.parse("sb3") == (registry.entry("sb3"), None)
    assert registry.parse("sb3:runs/p.zip")[1] == "runs/p.zip"
    assert registry.entry("teach").usage == "teach:FILE"
    assert registry.entry("waypoints").usage == "waypoints:FILE"


def test_unknown_and_empty_names_list_the_registered_ones():
    with pytest.raises(ValueError, match="unknown 'oracle'") as info:
        demonstrators.parse("oracle")
    for form in demonstrators.usages():
        assert form in str(info.value)
    with pytest.raises(ValueError, match="empty"):
        demonstrators.parse("   ")


def test_builtin_names():
    """Every demonstrator the commands and the README name is registered, with its usage."""
    usages = set(demonstrators.usages())
    for form in ("RRT", "RRTConnect", "RRTstar", "PRM", "KPIECE1", "BITstar", "kinodynamic",
                 "witness", "sb3[:PATH]", "teach:FILE", "waypoints:FILE"):  # fmt: skip
        assert form in usages, form
    for name in demonstrators.OMPL_GEOMETRIC_PLANNERS:
        entry = demonstrators.entry(name.lower())
        assert entry.kind == "geometric" and entry.time_limit and entry.defaults["planner"] == name
        assert entry.entry_point == "planners.ompl_geometric:OMPLDemonstrator"
    assert demonstrators.entry("kinodynamic").time_limit
    assert not demonstrators.entry("witness").time_limit


@pytest.mark.requires("ompl")
def test_geometric_names_are_the_ompl_planners():
    from planners.ompl_geometric import geometric_planner_names

    assert list(demonstrators.OMPL_GEOMETRIC_PLANNERS) == geometric_planner_names()


def test_entry_point_discovery(registry, monkeypatch, planar2r):
    group = demonstrators.ENTRY_POINT_GROUP
    calls = []

    def fake_entry_points(**kwargs):
        calls.append(kwargs)
        return [
            importlib.metadata.EntryPoint("thirdparty", FAKE, group),
            importlib.metadata.EntryPoint("witness", "elsewhere:Other", group),  # built-in kept
            importlib.metadata.EntryPoint("broken", "not an entry point", group),
        ]

    monkeypatch.setattr(importlib.metadata, "entry_points", fake_entry_points)
    monkeypatch.setattr(demonstrators, "_PLUGINS_LOADED", False)
    with pytest.warns(UserWarning, match="'broken' skipped"):
        names = demonstrators.names()
    assert calls == [{"group": group}]
    assert "thirdparty" in names and "broken" not in names
    assert (
        demonstrators.entry("witness").entry_point
        == "ej_gym.demonstrators.protocol:witness_demonstrator"
    )
    assert isinstance(demonstrators.make("ThirdParty", planar2r), FakeDemonstrator)
    demonstrators.names()
    assert len(calls) == 1  # scanned once
    # the commands resolve it too
    assert isinstance(make_demonstrator("thirdparty", planar2r)[0], FakeDemonstrator)


def test_every_command_resolves_names_through_the_registry(registry, monkeypatch, planar2r):
    """synthesize (the CLI factory) and compare build every registered name the same way: through
    demonstrators.make, with a planning time limit where the entry takes one."""
    from planners.compare import build_demonstrator, parse_demonstrator

    made = []

    def record(name, scenario, **kwargs):
        made.append((demonstrators.canonical(name), kwargs))
        return FakeDemonstrator(scenario)

    monkeypatch.setattr(demonstrators, "make", record)
    for entry in (demonstrators.entry(n) for n in demonstrators.names()):
        name = entry.name if entry.argument is None else f"{entry.name}:some/file"
        made.clear()
        make_demonstrator(name.lower(), planar2r, plan_time=1.5)
        spec = parse_demonstrator(name.upper() if entry.argument is None else name)
        build_demonstrator(spec, planar2r, plan_time=1.5, kinodynamic_time=4.0)
        assert spec.label == name and spec.kind == entry.kind
        limit = ({"time_limit": 4.0 if entry.kind == "kinodynamic" else 1.5}
                 if entry.time_limit else {})  # fmt: skip
        cli_limit = {"time_limit": 1.5} if entry.time_limit else {}
        assert made == [(name, cli_limit), (name, limit)], name


@pytest.mark.requires("ompl")
def test_synthesize_accepts_the_comparison_planners(paper):
    """bitstar and kpiece1, used by compare and the README tables, build for synthesize."""
    from planners.ompl_geometric import OMPLDemonstrator

    for name, planner in (("bitstar", "BITstar"), ("kpiece1", "KPIECE1"), ("rrt", "RRT")):
        dem, text = make_demonstrator(name, paper, plan_time=0.7)
        assert isinstance(dem, OMPLDemonstrator)
        assert (dem.planner, dem.time_limit) == (planner, 0.7)
        assert text == f"OMPL {planner} (geometric)"
    dem, _ = make_demonstrator("bitstar", paper)  # no --plan-time: the planner's own default
    assert dem.time_limit == OMPLDemonstrator(paper).time_limit


def test_witness_and_waypoint_factories(planar2r, tmp_path):
    dem, text = make_demonstrator("witness", planar2r)
    assert isinstance(dem, WaypointDemonstrator) and text.startswith("witness path")
    np.testing.assert_array_equal(dem.waypoints, witness_waypoints(planar2r))
    np.savetxt(tmp_path / "wp.txt", witness_waypoints(planar2r)[:2])
    dem, text = make_demonstrator(f"Waypoints:{tmp_path / 'wp.txt'}", planar2r)
    assert text == f"waypoints from {tmp_path / 'wp.txt'}"
    np.testing.assert_allclose(dem.waypoints, witness_waypoints(planar2r)[:2])


# -- ej-gym subcommands from entry points -------------------------------------------------------


def _subcommands(parser) -> list[str]:
    action = next(a for a in parser._actions if a.dest == "command")
    return list(action.choices)


def test_commands_come_from_entry_points(monkeypatch):
    from ej_gym import cli

    assert _subcommands(build_parser()) == [
        "demo", "synthesize", "verify", "teach", "compare", "train",
    ]  # fmt: skip
    group = cli.COMMAND_GROUP
    real = importlib.metadata.entry_points

    def fake_entry_points(**kwargs):
        if kwargs.get("group") != group:
            return real(**kwargs)
        return [
            importlib.metadata.EntryPoint("hello", f"{__name__}:add_hello", group),
            importlib.metadata.EntryPoint("gone", "no_such_package_xyz:add_parser", group),
            importlib.metadata.EntryPoint("demo", f"{__name__}:add_hello", group),  # shadowed
        ]

    monkeypatch.setattr(importlib.metadata, "entry_points", fake_entry_points)
    assert _subcommands(build_parser()) == ["demo", "synthesize", "verify", "teach", "hello"]
    assert cli.main(["hello", "--times", "3"]) == 3


def add_hello(subparsers):
    p = subparsers.add_parser("hello", help="a test command")
    p.add_argument("--times", type=int, default=1)
    p.set_defaults(func=lambda args: args.times)
    return p


# -- layering: ej_gym never imports planners ------------------------------------------------------


def _ej_gym_modules() -> list[str]:
    return sorted(
        m.name for m in pkgutil.walk_packages(ej_gym.__path__, "ej_gym.") if m.name != "ej_gym"
    )


def test_importing_every_ej_gym_module_imports_no_planners():
    modules = ["ej_gym", *_ej_gym_modules()]
    assert {"ej_gym.cli", "ej_gym.cli.synthesize", "ej_gym.demonstrators.registry"} <= set(modules)
    code = (
        "import importlib, sys\n"
        f"for m in {[m for m in modules if m != 'ej_gym.cli.__main__']!r}:\n"
        "    importlib.import_module(m)\n"
        "bad = sorted(m for m in sys.modules if m == 'planners' or m.startswith('planners.'))\n"
        "assert not bad, bad\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr


def test_no_ej_gym_source_imports_planners():
    """No import statement and no importlib call in ej_gym names planners (the registry names
    planners' demonstrators only in entry-point strings)."""
    offenders = []
    for path in sorted((ROOT / "ej_gym").rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module or ""]
            elif isinstance(node, ast.Call) and getattr(node.func, "attr", None) in (
                "import_module",
                "__import__",
            ):
                names = [a.value for a in node.args if isinstance(a, ast.Constant)]
            if any(str(n).split(".")[0] == "planners" for n in names):
                offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not offenders, offenders


def test_compare_does_not_import_the_cli():
    code = (
        "import sys, planners.compare, planners.commands.compare, planners.commands.train; "
        "bad = [m for m in sys.modules if m.startswith('ej_gym.cli')]; assert not bad, bad"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
