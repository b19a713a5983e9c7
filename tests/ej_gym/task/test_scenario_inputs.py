"""Malformed scenarios, table-driven: each class of bad input found by fuzzing the loader is one
row, and must give one clear ScenarioError naming the file, the field and the reason at load
(never a traceback from numpy, tomllib or the dynamics, never a silent default). A new class of
malformed input is one more row here.

Also: several mistakes reported at once, the closest name suggested for a typo, the files the
loader refuses to open, the links numbered from 1 in messages, and the declared field list
against the dataclass.
"""

from __future__ import annotations

import dataclasses
import os
import pickle
import re
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from ej_gym.task.geometry import Circle
from ej_gym.task.init_set import InitSet
from ej_gym.task.scenario import Scenario, ScenarioError, ScenarioWarning, load_scenario
from ej_gym.task.scenario_fields import SCENARIO_FIELDS

BASE = """\
name = "base"
description = "a small valid scenario the rows below break"
t_max = 8.0
control_period = 0.02
action_scale = 4000.0

[arm]
preset = "planar-2r"

[init]
q_low = [-0.6, 0.3]
q_high = [-0.4, 0.5]

[goal]
type = "disk"
center = [-0.5, 1.0]
radius = 0.15

[design_spec]
method = "sdp"
alpha = 0.5

[[obstacles]]
type = "circle"
center = [1.0, 1.0]
radius = 0.1
"""

LQR = '[design_spec]\nmethod = "lqr"\nalpha = 0.5\n'


def _not_installed_solver() -> str:
    import cvxpy

    installed = set(cvxpy.installed_solvers())
    return next(s for s in cvxpy.settings.SOLVERS if s not in installed)


def _replace(old: str, new: str) -> Callable[[str], str]:
    def edit(text: str) -> str:
        assert old in text, old
        return text.replace(old, new, 1)

    return edit


def _design(body: str) -> Callable[[str], str]:
    return _replace('[design_spec]\nmethod = "sdp"\nalpha = 0.5\n', body)


HUGE = "1" + "0" * 399  # a 400-digit integer
NESTED = "[" * 5000 + "]" * 5000

# (id, edit of BASE, field, reason (regex))
ROWS: list[tuple[str, Callable[[str], str], str, str]] = [
    ("t_max 400 digits", _replace("t_max = 8.0", f"t_max = {HUGE}"), "t_max",
     "must be finite, got an integer of 400 digits"),
    ("control_period 400 digits", _replace("control_period = 0.02", f"control_period = {HUGE}"),
     "control_period", "integer of 400 digits"),
    ("t_max string", _replace("t_max = 8.0", 't_max = "8"'), "t_max", "must be a real number"),
    ("t_max bool", _replace("t_max = 8.0", "t_max = true"), "t_max", "must be a real number"),
    ("control_period 0", _replace("control_period = 0.02", "control_period = 0.0"),
     "control_period", r"must be > 0"),
    ("too many periods", _replace("t_max = 8.0", "t_max = 1e300"), "t_max, control_period",
     "more than the 1e\\+07 allowed"),
    ("per-link 400 digits", _replace("action_scale = 4000.0", f"action_scale = [{HUGE}, 1.0]"),
     "action_scale", "integer too large to be a float"),
    ("per-link strings", _replace("action_scale = 4000.0", 'action_scale = ["4000", 1.0]'),
     "action_scale", "not a numeric array"),
    ("per-link length", _replace("action_scale = 4000.0", "action_scale = [1.0, 2.0, 3.0]"),
     "action_scale", "has 3 entries but the arm has 2 links"),
    ("init 1e308", _replace("q_low = [-0.6, 0.3]\nq_high = [-0.4, 0.5]",
                            "q_low = [-1e308, 0.3]\nq_high = [1e308, 0.5]"),
     "init.q_high", "too large: q_high - q_low overflows at joint 1"),
    ("init nan", _replace("q_low = [-0.6, 0.3]", "q_low = [nan, 0.3]"), "init.q_low",
     "must be finite"),
    ("init order", _replace("q_low = [-0.6, 0.3]", "q_low = [-0.6, 0.6]"), "init.q_low",
     "exceeds q_high at joint 2"),
    ("velocity 1e300", _replace("q_high = [-0.4, 0.5]\n",
                                "q_high = [-0.4, 0.5]\ndq_low = [-1e300, -1e300]\n"
                                "dq_high = [1e300, 1e300]\n"),
     "init.dq_high", "initial state at joint speeds up to 1e\\+300 rad/s is not finite"),
    ("velocity one bound", _replace("q_high = [-0.4, 0.5]\n",
                                    "q_high = [-0.4, 0.5]\ndq_low = [-1.0, -1.0]\n"),
     "init.dq_high", "dq_low and dq_high must be given together"),
    ("description nested", _replace('description = "a small valid scenario the rows below break"',
                                    f"description = {NESTED}"),
     "description", "nested more than 100 deep \\(line 2\\)"),
    ("description number", _replace('description = "a small valid scenario the rows below break"',
                                    "description = 3"), "description", "must be a string"),
    ("name empty", _replace('name = "base"', 'name = ""'), "name", "non-empty string"),
    ("name newline", _replace('name = "base"', 'name = "a\\nb"'), "name", "control characters"),
    ("gravity string", _replace('preset = "planar-2r"', 'preset = "planar-2r"\ngravity = "9.81"'),
     "arm.gravity", "must be a real number, got '9.81'"),
    ("arm lengths strings", _replace('preset = "planar-2r"',
                                     'preset = "planar-2r"\nlink_lengths = ["0.75", "0.75"]'),
     "arm.link_lengths", "not a numeric array"),
    ("arm preset typo", _replace('preset = "planar-2r"', 'preset = "planar-2"'), "arm.preset",
     "unknown arm preset 'planar-2' \\(did you mean 'planar-2r'\\?\\)"),
    ("arm negative mass", _replace('preset = "planar-2r"',
                                   'preset = "planar-2r"\nlink_masses = [-1.0, 1.0]'),
     "arm.link_masses", "must be > 0"),
    ("solver unknown", _design('[design_spec]\nmethod = "sdp"\nalpha = 0.5\nsolver = "FOO"\n'),
     "design_spec.solver", "unknown solver 'FOO'.*installed: "),
    ("solver lower case", _design('[design_spec]\nmethod = "sdp"\nalpha = 0.5\nsolver = "scs"\n'),
     "design_spec.solver", "unknown solver 'scs' \\(did you mean 'SCS'\\?\\)"),
    ("solver not installed", lambda t: _design(
        f'[design_spec]\nmethod = "sdp"\nalpha = 0.5\nsolver = "{_not_installed_solver()}"\n')(t),
     "design_spec.solver", "is not installed here; installed: "),
    ("method typo", _design('[design_spec]\nmethod = "sdpp"\n'), "design_spec.method",
     "did you mean 'sdp'"),
    ("option of another method", _design('[design_spec]\nmethod = "sdp"\nQ = [1, 1, 1, 1]\n'),
     "design_spec.Q", "unknown option for method 'sdp' \\(an option of lqr\\)"),
    ("Q negative", _design(LQR + "Q = [-1.0, 1.0, 1.0, 1.0]\n"), "design_spec.Q",
     "must be positive semidefinite \\(smallest eigenvalue -1\\)"),
    ("Q not symmetric", _design(LQR + "Q = [[1, 2, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], "
                                "[0, 0, 0, 1]]\n"), "design_spec.Q", "must be symmetric"),
    ("lyap_Q negative", _design(LQR + "lyap_Q = [1.0, 1.0, -2.0, 1.0]\n"), "design_spec.lyap_Q",
     "must be positive definite \\(smallest eigenvalue -2\\)"),
    ("lyap_Q singular", _design(LQR + "lyap_Q = [1.0, 1.0, 1.0, 0.0]\n"), "design_spec.lyap_Q",
     "must be positive definite"),
    ("R zero", _design(LQR + "R = 0.0\n"), "design_spec.R", "must be > 0"),
    ("unknown top key", _replace("t_max = 8.0", "t_maxx = 8.0"), "t_maxx",
     "unknown field \\(did you mean 't_max'\\?\\)"),
    ("goal type typo", _replace('type = "disk"', 'type = "dsik"'), "goal.type",
     "unknown goal type 'dsik' \\(did you mean 'disk'\\?\\)"),
    ("goal key typo", _replace("radius = 0.15", "raduis = 0.15"), "goal.raduis",
     "did you mean 'radius'"),
    ("goal not a table", lambda t: "goal = [1, 2]\n" + _replace(
        '[goal]\ntype = "disk"\ncenter = [-0.5, 1.0]\nradius = 0.15\n', "")(t),
     "goal", "expected a table, got list"),
    ("joint goal length", _replace('type = "disk"\ncenter = [-0.5, 1.0]\nradius = 0.15',
                                   'type = "joint_box"\nq_low = [1.0]\nq_high = [1.2]'),
     "goal.q_low", "has 1 entries but the arm has 2 links"),
    ("joint goal 1e308", _replace('type = "disk"\ncenter = [-0.5, 1.0]\nradius = 0.15',
                                  'type = "joint_box"\nq_low = [-1e308, 1.0]\n'
                                  "q_high = [1e308, 1.2]"),
     "goal.q_high", "overflows at joint 1"),
    ("obstacle radius string", _replace("center = [1.0, 1.0]\nradius = 0.1",
                                        'center = [1.0, 1.0]\nradius = "0.1"'),
     "obstacles[0].radius", "must be a real number"),
    ("obstacle type typo", _replace('type = "circle"', 'type = "circel"'), "obstacles[0].type",
     "did you mean 'circle'"),
    ("obstacle polygon degenerate", _replace('type = "circle"\ncenter = [1.0, 1.0]\nradius = 0.1',
                                             'type = "polygon"\n'
                                             "vertices = [[1, 1], [2, 2], [3, 3]]"),
     "obstacles[0].vertices", "collinear"),
    ("obstacle polygon radius negative",
     _replace('type = "circle"\ncenter = [1.0, 1.0]\nradius = 0.1',
              'type = "polygon"\nvertices = [[1, 1], [2, 1], [1, 2]]\nradius = -0.1'),
     "obstacles[0].radius", "must be >= 0"),
    ("obstacles not tables", lambda t: "obstacles = 3\n" + _replace(
        '[[obstacles]]\ntype = "circle"\ncenter = [1.0, 1.0]\nradius = 0.1\n', "")(t),
     "obstacles", "must be an array of tables"),
    ("init collides", _replace("center = [1.0, 1.0]", "center = [0.3, -0.15]"), "init",
     "collides: link 1 meets obstacles\\[0\\]"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("edit", "field", "reason"), [r[1:] for r in ROWS], ids=[r[0] for r in ROWS]
)
def test_malformed_scenario_is_one_clear_error(
    tmp_path: Path, edit: Callable[[str], str], field: str, reason: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(edit(BASE), encoding="utf-8")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ScenarioWarning)
        with pytest.raises(ScenarioError) as info:
            load_scenario(path)
    err = info.value
    assert err.source == str(path) and err.field == field, str(err)
    assert re.search(reason, err.reason), str(err)
    assert str(err).startswith(f"{path}: {field}: ")
    assert "\n" not in str(err)  # one problem, one line
    assert str(pickle.loads(pickle.dumps(err))) == str(err)


def test_the_base_scenario_is_valid() -> None:
    sc = Scenario.from_toml(BASE, "base.toml")
    assert sc.n_links == 2 and len(sc.obstacles) == 1


def test_three_mistakes_are_reported_at_once_with_the_closest_names(tmp_path: Path) -> None:
    text = (
        BASE.replace("t_max = 8.0", 't_max = "8"')
        .replace("radius = 0.15", "raduis = 0.15")
        .replace("center = [1.0, 1.0]", "center = [1.0, 1.0, 1.0]")
    )
    path = tmp_path / "three.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    err = info.value
    assert err.problems == (
        ("t_max", "must be a real number, got '8'"),
        ("goal.raduis", "unknown field (did you mean 'radius'?); known: center, radius, type"),
        ("obstacles[0].center", "must have shape (2,), got (3,)"),
    )
    assert str(err).splitlines() == [
        f"{path}: 3 problems:",
        "  t_max: must be a real number, got '8'",
        "  goal.raduis: unknown field (did you mean 'radius'?); known: center, radius, type",
        "  obstacles[0].center: must have shape (2,), got (3,)",
    ]
    assert err.field == "t_max, goal.raduis, obstacles[0].center"
    assert pickle.loads(pickle.dumps(err)).problems == err.problems


def test_every_mistake_of_every_table_is_found(tmp_path: Path) -> None:
    text = (
        BASE.replace("control_period = 0.02", "control_period = -1.0")
        .replace('preset = "planar-2r"', 'preset = "planar-2r"\ngravity = "9.81"')
        .replace("q_low = [-0.6, 0.3]", "q_lo = [-0.6, 0.3]")
        .replace('method = "sdp"', 'method = "sdp"\nsolver = "FOO"')
        .replace('name = "base"', 'name = "base"\nextra = 1')
        + '\n[[obstacles]]\ntype = "segment"\na = [0, 2]\nb = [0, 2]\n'
    )
    with pytest.raises(ScenarioError) as info:
        Scenario.from_toml(text, "many.toml")
    fields = [f for f, _ in info.value.problems]
    assert fields == [
        "extra",
        "control_period",
        "arm.gravity",
        "init.q_lo",
        "design_spec.solver",
        "obstacles[1].b",
    ]


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs on this platform")
def test_a_fifo_is_refused_without_being_opened(tmp_path: Path) -> None:
    fifo = tmp_path / "x.toml"
    os.mkfifo(fifo)
    with pytest.raises(ScenarioError, match=r"x\.toml: is a FIFO, not a regular file"):
        load_scenario(fifo)  # would block forever in open()
    with pytest.raises(ScenarioError, match="is a FIFO"):
        load_scenario(str(fifo))


def test_files_the_loader_refuses_or_accepts(tmp_path: Path) -> None:
    with pytest.raises(IsADirectoryError, match="is a folder"):
        load_scenario(tmp_path)
    with pytest.raises(FileNotFoundError, match="no such scenario file"):
        load_scenario(tmp_path / "none.toml")
    latin = tmp_path / "latin.toml"
    latin.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(ScenarioError, match="not a text \\(UTF-8 TOML\\) file: byte 11"):
        load_scenario(latin)
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + BASE.encode())
    assert load_scenario(bom) == Scenario.from_toml(BASE).replace()  # the mark is ignored
    with pytest.raises(ScenarioError, match=r"^x: malformed TOML: .*line 1"):
        Scenario.from_toml("\ufeff\ufeffname = 1", "x")  # a second one is text, and wrong


def test_links_and_joints_are_numbered_from_1_in_messages() -> None:
    sc = Scenario.from_toml(BASE)
    # an obstacle the second link of some Init configurations meets
    centre = sc.init.center
    tip = sc.joint_positions(sc.init.q_high)[2]
    with pytest.warns(ScenarioWarning) as record:
        near = sc.replace(obstacles=(Circle(tip, 0.05),))
    assert float(near.link_clearances(centre).min()) > 0
    message = str(record[0].message)
    q = np.array(eval(re.search(r"e\.g\. q = (\[[^]]*\])", message).group(1)))
    k = int(np.argmin(near.link_clearances(q)))
    assert k == 1 and f"(link {k + 1} meets obstacles[0])" in message
    with pytest.raises(ScenarioError, match="exceeds q_high at joint 2"):
        InitSet([0.0, 0.5], [1.0, 0.4])


def test_the_declared_fields_are_the_dataclass_fields() -> None:
    declared = {f.name: f for f in SCENARIO_FIELDS}
    fields = {f.name: f for f in dataclasses.fields(Scenario)}
    assert declared.keys() == fields.keys()
    for name, f in fields.items():
        has_default = f.default is not dataclasses.MISSING or (
            f.default_factory is not dataclasses.MISSING
        )
        assert declared[name].required == (not has_default), name
    assert set(Scenario.from_toml(BASE).to_dict()) <= declared.keys()
