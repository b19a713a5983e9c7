"""The coverage and start-point registries: a coverage and a strategy defined in this file alone,
registered by name, run a synthesis; bad entries are refused; the coverage package imports
itself without a circle and keeps its modules short."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

import ej_gym.coverage.proposals as proposals
import ej_gym.coverage.registry as registry
from ej_gym.cli import witness_waypoints
from ej_gym.coverage import (
    COVERAGE_METHODS,
    STRATEGIES,
    Coverage,
    Proposal,
    StartPoints,
    StrategySettings,
    coverage_names,
    make_coverage,
    make_start_points,
    register_coverage,
    register_strategy,
    synthetic_ball,
)
from ej_gym.demonstrators.protocol import WaypointDemonstrator
from ej_gym.synthesis import SynthesisConfig, synthesize
from ej_gym.task.scenario import InitSet, load_scenario

PACKAGE = Path(__file__).resolve().parents[3] / "ej_gym" / "coverage"


class LargestBoxCoverage(Coverage):
    """A toy representation: the certified fraction is the volume fraction of the largest proven
    Init-slice box of any ball (a lower bound of the covered volume: that box is covered)."""

    method = "toy-largest-box"

    def __init__(self, scenario, design=None, *, balls=()):
        super().__init__(scenario, design)
        self.largest = 0.0
        for ball in balls:
            self.add(ball)

    def add(self, ball, refine=True):
        self._check_ball(ball)
        self._balls.append(ball)
        self._bboxes.append(ball.slice_hull(self.design, self.dims))
        act = self._active
        for _, lo, hi in ball.slice_boxes(self.design, self.low, self.high):
            lo, hi = np.maximum(lo, self.low), np.minimum(hi, self.high)
            if np.all(hi[act] > lo[act]) and np.all(act | ((lo <= self.low) & (hi >= self.low))):
                share = float(np.prod((hi - lo)[act] / self._width[act]))
                self.largest = max(self.largest, share)

    def certified_fraction(self):
        return self.largest

    def copy(self):
        out = LargestBoxCoverage(self.scenario, self.design)
        out._balls, out._bboxes, out.largest = list(self._balls), list(self._bboxes), self.largest
        return out

    def _uncovered_weighted(self):
        return self.low[None].copy(), self.high[None].copy(), np.ones(1)

    def _report_extra(self):
        return {"largest_box": self.largest}


class GridStartPoints:
    """A toy strategy: the corners of a 2 x 2 grid inside Init, then its centre, in turn; it logs
    the protocol calls it receives."""

    refine_partition = True
    exhausted = "no_uncovered"

    def __init__(self, cov, settings):
        u = np.array([[0.25, 0.25], [0.75, 0.25], [0.25, 0.75], [0.75, 0.75], [0.5, 0.5]])
        self.cov, self.points = cov, [cov.low + (cov.high - cov.low) * p for p in u]
        self.next, self.log = 0, []

    def propose(self, size):
        keys = list(range(self.next, min(self.next + size, len(self.points))))
        self.next += len(keys)
        return Proposal([self.points[k] for k in keys], [0.0] * len(keys), keys)

    def credit(self, proposal, j):
        self.log.append(("credit", proposal.keys[j], len(self.cov.balls)))

    def settle(self, proposal, j, ball):
        self.log.append(("settle", proposal.keys[j], len(self.cov.balls), ball is not None))


@pytest.fixture
def toys():
    """The toy coverage and strategy registered for one test, the registries restored after."""
    saved = dict(registry._ENTRIES), dict(proposals._ENTRIES)
    made: list[GridStartPoints] = []

    def grid(cov, settings):
        made.append(GridStartPoints(cov, settings))
        return made[-1]

    register_coverage("toy-largest-box", LargestBoxCoverage)
    register_strategy("toy-grid", grid, coverage="toy-largest-box", coverages=["toy-largest-box"])
    yield made
    for entries, old in zip((registry._ENTRIES, proposals._ENTRIES), saved, strict=True):
        entries.clear()
        entries.update(old)


def test_a_coverage_and_a_strategy_of_this_file_run_a_synthesis(toys):
    sc = load_scenario("planar-2r")
    c = sc.init.center
    sc = sc.replace(init=InitSet(q_low=c - 0.03, q_high=c + 0.03))
    assert "toy-grid" in STRATEGIES and COVERAGE_METHODS["toy-grid"] == "toy-largest-box"
    assert "toy-largest-box" in coverage_names()
    SynthesisConfig(strategy="toy-grid")  # the settings take the registered name
    dem = WaypointDemonstrator(sc, witness_waypoints(sc))
    ctrl, report = synthesize(sc, dem, strategy="toy-grid", max_demonstrations=4, workers=2,
                              executor="local", target_coverage=1.0)  # fmt: skip
    (starts,) = toys
    cov = starts.cov
    assert type(cov) is LargestBoxCoverage and report.coverage["method"] == "toy-largest-box"
    assert report.settings["strategy"] == "toy-grid" and report.stop_reason == "max_demonstrations"
    # the run demonstrated from the toy's points, in its order, two per round
    assert [r.start for r in report.records] == [tuple(p) for p in starts.points[:4]]
    assert [r.round for r in report.records] == [0, 0, 1, 1]
    # credit before a ball is added (only for one), settle after, in index order
    expect, balls = [], 0
    for rec in report.records:
        if rec.success:
            expect.append(("credit", rec.index, balls))
            balls += 1
        expect.append(("settle", rec.index, balls, rec.success))
    assert starts.log == expect and balls == len(ctrl) > 0
    # the toy's fraction, recomputed independently: the largest certified box's share of Init
    w = sc.init.q_high - sc.init.q_low
    best = 0.0
    for ball in ctrl.balls:
        for _, lo, hi in ball.slice_boxes(sc.design, sc.init.q_low, sc.init.q_high):
            lo, hi = np.maximum(lo, sc.init.q_low), np.minimum(hi, sc.init.q_high)
            best = max(best, float(np.prod(np.maximum(hi - lo, 0.0) / w)))
    assert report.certified_fraction == cov.certified_fraction() == pytest.approx(best)
    assert best > 0.0
    assert report.coverage["largest_box"] == cov.largest
    # and it is sound: the points of Init the toy claims are in some ball
    pts = cov.sample(2000, 1)
    assert cov.contains(pts).mean() >= report.certified_fraction - 0.05
    # a coverage of another representation is refused, naming the one it needs
    with pytest.raises(ValueError, match="method='toy-largest-box'"):
        synthesize(sc, dem, strategy="toy-grid", max_demonstrations=1,
                   coverage=make_coverage("boxes", sc))  # fmt: skip


def test_the_registries_refuse_bad_entries_and_names(toys):
    sc = load_scenario("planar-2r")
    with pytest.raises(ValueError, match="did you mean 'boxes'"):
        make_coverage("boxs", sc)
    with pytest.raises(ValueError, match="registered already"):
        register_coverage("boxes", LargestBoxCoverage)
    with pytest.raises(ValueError, match="module:attr"):
        register_coverage("mine", "no_colon_here")
    with pytest.raises(ValueError, match="name"):
        register_coverage("a:b", LargestBoxCoverage)
    register_coverage("broken", "ej_gym.coverage.no_such_module:Thing")
    with pytest.raises(ValueError, match="does not import"):
        make_coverage("broken", sc)
    register_coverage("not-a-coverage", lambda scenario, design: object())
    with pytest.raises(TypeError, match="not a Coverage"):
        make_coverage("not-a-coverage", sc)
    register_coverage("misnamed", LargestBoxCoverage)
    with pytest.raises(ValueError, match="method is 'toy-largest-box'"):
        make_coverage("misnamed", sc)
    cov = make_coverage("boxes", sc)
    settings = StrategySettings()
    with pytest.raises(ValueError, match="did you mean 'cells'"):
        make_start_points("cell", cov, settings)
    with pytest.raises(ValueError, match="needs a Coverage with method='dyadic'"):
        make_start_points("cells", cov, settings)
    with pytest.raises(ValueError, match="registered already"):
        register_strategy("boxes", lambda cov, settings: None, coverage="boxes")
    with pytest.raises(ValueError, match="among coverages"):
        register_strategy("odd", lambda cov, settings: None, coverage="boxes", coverages=["dyadic"])
    register_strategy("lazy", lambda cov, settings: object(), coverage="boxes")
    with pytest.raises(TypeError, match="not StartPoints"):
        make_start_points("lazy", cov, settings)
    for bad in (-0.1, 1.5, True, "x"):
        with pytest.raises(ValueError, match="flush"):
            StrategySettings(flush=bad)
    # the built-in strategies are StartPoints, each on its own coverage
    for name in ("boxes", "cells", "balls"):
        own = make_coverage(COVERAGE_METHODS[name], sc)
        starts = make_start_points(name, own, settings)
        assert isinstance(starts, StartPoints)
        first = starts.propose(1)
        assert len(first.points) == 1 and np.allclose(first.points[0], own.center)
    # balls takes any coverage
    make_start_points("balls", make_coverage("dyadic", sc), settings)
    ball = synthetic_ball(sc, sc.init.center, 0.1, None)
    assert make_coverage("boxes", sc, balls=[ball]).balls == (ball,)


def _imports(path: Path) -> set[str]:
    """The ``ej_gym.coverage`` modules a file imports anywhere (under TYPE_CHECKING too)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        out |= {n for n in names if n.startswith("ej_gym.coverage")}
    return out


def test_the_coverage_package_imports_no_circle_and_keeps_modules_short():
    modules = {f"ej_gym.coverage.{p.stem}": p for p in PACKAGE.glob("*.py") if p.stem != "__init__"}
    graph = {}
    for name, path in modules.items():
        deps = _imports(path) & set(modules)
        assert "ej_gym.coverage" not in _imports(path), f"{name} imports the package itself"
        graph[name] = deps - {name}
        assert len(path.read_text().splitlines()) <= 900, name
    done: set[str] = set()

    def visit(name, stack):
        assert name not in stack, f"import circle: {' -> '.join([*stack, name])}"
        if name in done:
            return
        for dep in sorted(graph[name]):
            visit(dep, [*stack, name])
        done.add(name)

    for name in sorted(graph):
        visit(name, [])
    assert {"ej_gym.coverage.base", "ej_gym.coverage.boxes"} <= done
    assert "ej_gym.coverage.boxes" not in graph["ej_gym.coverage.base"]
