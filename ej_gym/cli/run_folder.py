"""The output folder of an ``ej-gym synthesize`` run: which folder a run writes to, the run a
folder holds, a lock that keeps two runs out of one folder, and atomic writes.

The rule (``docs/cli.md``): a folder that holds a run is never resumed or rewritten without
being asked. Only ``--resume DIR`` continues the run in ``DIR``; ``--overwrite`` replaces the
results in ``--out``; a run given ``--out DIR`` that holds a run (or anything else) is refused,
the message naming ``--resume``, ``--overwrite`` and ``--out``; and a run without ``--out``
writes to ``out/synthesize-<scenario>``, or, when that folder is not empty, to the first free
``out/synthesize-<scenario>-2``, ``-3``, ... (said in the output).
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

from ej_gym.cli.common import check_output_dir

__all__ = [
    "OUTPUTS",
    "RunFolder",
    "StoredRun",
    "atomic_save",
    "atomic_write_text",
    "check_new_folder",
    "clear_outputs",
    "default_folder",
    "holds_something",
    "read_run",
]

OUTPUTS = (
    "controller.npz", "report.json", "summary.md", "nominal_trajectories.png", "coverage.png",
    "rollout.gif",
)  # fmt: skip
"""The files a run writes into its output folder."""


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder, then rename."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def atomic_save(ctrl: Any, path: Path, compress: bool = True) -> Path:
    """Save a controller to ``path`` through a temporary file in the same folder, then rename."""
    tmp = path.with_name(f".{path.stem}.tmp.npz")
    ctrl.save(tmp, compress=compress)
    os.replace(tmp, path)
    return path


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class RunFolder:
    """``out/.lock`` holding this process's id, created exclusively; a lock whose process is
    gone is taken over. :meth:`release` removes it.

    Raises:
        ValueError: another live process holds the lock (``--out: ... is in use``).
    """

    def __init__(self, out: Path) -> None:
        self.path = out / ".lock"
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                try:
                    pid = int(self.path.read_text().strip() or 0)
                except (OSError, ValueError):
                    pid = 0
                if pid and _alive(pid):
                    raise ValueError(
                        f"--out: {out} is in use by another ej-gym synthesize (process {pid}); "
                        f"wait for it or remove {self.path} if it is gone"
                    ) from None
                self.path.unlink(missing_ok=True)
                continue
            with os.fdopen(fd, "w") as f:
                f.write(str(os.getpid()))
            return
        raise ValueError(f"--out: could not lock {out}")  # pragma: no cover

    def release(self) -> None:
        """Remove the lock."""
        self.path.unlink(missing_ok=True)


@dataclasses.dataclass(frozen=True)
class StoredRun:
    """The run a folder holds, as far as its ``report.json`` says.

    Attributes:
        folder: the folder.
        report: the report (a dict with ``settings`` and ``records``).
        cli_args: the options it was run with (its ``cli_args``; empty when absent).
    """

    folder: Path
    report: dict[str, Any]
    cli_args: dict[str, Any]

    @property
    def status(self) -> str:
        """How it ended, in words (``"stopped: the demonstration budget is spent, 6
        demonstrations"``)."""
        n = len(self.report.get("records", []))
        reason = self.report.get("stop_message") or self.report.get("stop_reason") or "unknown"
        if self.report.get("stop_reason") == "running":
            reason = "still running or killed"
        return f"stopped: {reason}, {n} demonstration{'s' if n != 1 else ''}"


def _entries(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if p.name != ".lock"] if folder.is_dir() else []


def read_run(folder: Path, option: str = "--resume") -> StoredRun:
    """The run in ``folder``: its ``report.json`` (a JSON object with a ``settings`` object and
    a ``records`` list) beside a ``controller.npz``.

    Raises:
        ValueError: naming ``option``: no such folder, no run in it, or a report that is not
            one (unreadable, not JSON, a list, no settings or records).
    """
    if not folder.exists():
        raise ValueError(f"{option}: no such folder: {folder}")
    if not folder.is_dir():
        raise ValueError(f"{option}: {folder} is a file, not a run folder")
    report_path, ctrl_path = folder / "report.json", folder / "controller.npz"
    if not (report_path.is_file() and ctrl_path.is_file()):
        raise ValueError(
            f"{option}: {folder} holds no run (report.json and controller.npz of ej-gym synthesize)"
        )
    try:
        data = json.loads(report_path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"{option}: {report_path}: not a readable report ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(
            f"{option}: {report_path}: not a synthesis report (a JSON {type(data).__name__}, not "
            "an object)"
        )
    if not isinstance(data.get("settings"), dict) or not isinstance(data.get("records"), list):
        missing = "settings" if not isinstance(data.get("settings"), dict) else "records"
        raise ValueError(
            f"{option}: {report_path}: not a synthesis report (no {missing}); it cannot be resumed"
        )
    stored = data.get("cli_args")
    return StoredRun(folder, data, dict(stored) if isinstance(stored, dict) else {})


def holds_something(folder: Path) -> bool:
    """Whether ``folder`` exists and holds anything but a lock."""
    return bool(_entries(folder))


def default_folder(scenario_name: str, root: Path = Path("out")) -> tuple[Path, Path | None]:
    """``(folder, taken)``: ``root/synthesize-<name>`` when it is empty or missing, else the
    first free ``root/synthesize-<name>-<k>`` (k = 2, 3, ...), with ``taken`` the folder
    passed over (None when none was)."""
    base = root / f"synthesize-{scenario_name}"
    if not holds_something(base):
        return base, None
    k = 2
    while holds_something(root / f"synthesize-{scenario_name}-{k}"):
        k += 1
    return root / f"synthesize-{scenario_name}-{k}", base


def check_new_folder(out: Path, overwrite: bool) -> list[str]:
    """The problems of writing a new run into ``--out`` ``out`` (empty: none). A folder that
    holds a run is refused unless ``overwrite`` (then its results are removed by
    :func:`clear_outputs`); so is one that holds anything else."""
    try:
        check_output_dir(out)
    except ValueError as exc:
        return [str(exc)]
    if not holds_something(out) or overwrite:
        return []
    try:
        run = read_run(out, "--out")
    except ValueError:
        return [
            f"--out: {out} is not empty and holds no run of ej-gym synthesize; give another "
            "--out, or --overwrite to replace its results"
        ]
    return [
        f"--out: {out} holds a run already ({run.status}); continue it with --resume {out}, "
        f"replace it with --overwrite, or give another --out"
    ]


def clear_outputs(out: Path) -> None:
    """Remove the files of :data:`OUTPUTS` from ``out`` (``--overwrite``; nothing else)."""
    for name in OUTPUTS:
        (out / name).unlink(missing_ok=True)
