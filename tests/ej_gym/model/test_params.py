"""ej_gym.model.params: validation naming the field, presets, the uniform arm, dictionary round
trips."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ej_gym.model.params import ARM_PRESETS, ArmParameters, arm_preset, uniform_arm


def test_every_preset_builds_and_round_trips_through_its_dict() -> None:
    for name in ARM_PRESETS:
        p = arm_preset(name)
        assert isinstance(p, ArmParameters)
        assert ArmParameters.from_dict(p.to_dict()) == p
        assert hash(ArmParameters.from_dict(p.to_dict())) == hash(p)
        assert p.reach == pytest.approx(float(np.sum(p.link_lengths)))


def test_uniform_arm_has_n_equal_links() -> None:
    p = uniform_arm(7)
    assert p.n_links == 7
    for f in dataclasses.fields(p):
        value = getattr(p, f.name)
        if isinstance(value, np.ndarray):
            assert value.shape == (7,) and np.all(value == value[0]), f.name
    with pytest.raises(ValueError, match="uniform_arm: n_links must be a positive integer"):
        uniform_arm(0)


def test_unknown_preset_lists_the_known_ones() -> None:
    with pytest.raises(ValueError, match=r"arm_preset: unknown preset 'nope'; known: \["):
        arm_preset("nope")


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("link_lengths", -1.0, r"ArmParameters\.link_lengths: every entry must be > 0"),
        ("link_masses", 0.0, r"ArmParameters\.link_masses: every entry must be > 0"),
        ("link_damping", -0.1, r"ArmParameters\.link_damping: every entry must be >= 0"),
        ("stiffness", 0.0, r"ArmParameters\.stiffness: every entry must be > 0"),
    ],
)
def test_bad_entries_name_the_field(field: str, value: float, match: str) -> None:
    p = arm_preset("paper-5r")
    arr = np.array(getattr(p, field), dtype=float)
    arr[1] = value
    with pytest.raises(ValueError, match=match):
        p.replace(**{field: arr})


def test_gravity_must_be_a_finite_number() -> None:
    p = arm_preset("paper-5r")
    with pytest.raises(ValueError, match=r"ArmParameters\.gravity: must be finite"):
        p.replace(gravity=float("inf"))
    with pytest.raises(ValueError, match=r"ArmParameters\.gravity: not a number"):
        p.replace(gravity="x")


def test_from_dict_names_unknown_and_missing_fields() -> None:
    d = arm_preset("paper-5r").to_dict()
    with pytest.raises(ValueError, match=r"ArmParameters: unknown field\(s\) \['colour'\]"):
        ArmParameters.from_dict({**d, "colour": 1})
    d.pop("stiffness")
    with pytest.raises(ValueError, match=r"ArmParameters: missing field\(s\) \['stiffness'\]"):
        ArmParameters.from_dict(d)
