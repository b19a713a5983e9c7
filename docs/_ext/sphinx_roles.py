"""Griffe extension for the documentation build: Sphinx roles in docstrings read as code.

The docstrings use reStructuredText roles (``:class:`~ej_gym.model.linear.LinearDesign```,
``:meth:`Coverage.add```); mkdocstrings renders docstrings as Markdown, where a role would show
as literal text. This turns each role into inline code of the name it shows (the last component
with ``~``), leaving everything else untouched. Loaded by ``mkdocs.yml``, never by ej-gym.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

_ROLE = re.compile(r":(?:py:)?(?:class|meth|func|mod|attr|data|exc|obj|const):`(~?)([^`]+)`")


def _shown(match: re.Match[str]) -> str:
    name = match.group(2).strip()
    if match.group(1):
        name = name.rsplit(".", 1)[-1]
    return f"`{name}`"


class SphinxRoles(griffe.Extension):
    """Rewrite Sphinx cross-reference roles as inline code in every docstring."""

    def on_object(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        if obj.docstring is not None:
            obj.docstring.value = _ROLE.sub(_shown, obj.docstring.value)
