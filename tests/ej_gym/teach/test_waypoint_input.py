"""Waypoint files: an unknown field anywhere in the file is an error naming it."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from ej_gym.teach.record import WAYPOINT_FORMAT, load_waypoint_file


def _good_file() -> dict:
    return {
        "format": WAYPOINT_FORMAT,
        "version": 1,
        "scenario": {"name": "paper-5r", "fingerprint": "x"},
        "n_links": 2,
        "demonstrations": [{"start": [0.0] * 2, "waypoints": [[0.1] * 2], "certificate": None}],
    }


def test_the_good_file_loads(tmp_path: Path) -> None:
    path = tmp_path / "w.json"
    path.write_text(json.dumps(_good_file()))
    rec = load_waypoint_file(path)
    assert rec.n_links == 2 and len(rec.demonstrations) == 1


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda d: d.update(comment="hand-made"), "comment"),
        (lambda d: d.update(n_link=2), "n_link"),  # a typo beside the real field
        (lambda d: d["scenario"].update(hash="abc"), "scenario.hash"),
        (
            lambda d: d["demonstrations"][0].update(waypoint=[[0.2] * 2]),
            "demonstrations[0].waypoint",
        ),
    ],
)
def test_unknown_fields_are_rejected_naming_them(tmp_path: Path, mutate, field: str) -> None:
    data = _good_file()
    mutate(data)
    path = tmp_path / "w.json"
    path.write_text(json.dumps(data))
    pattern = f"^{re.escape(str(path))}: {re.escape(field)}: unknown field; known: "
    with pytest.raises(ValueError, match=pattern):
        load_waypoint_file(path)
