"""Resuming a stopped synthesis run: its recorded demonstrations are served in place of the
executor's results (:class:`Replay`), so the loop replays them without demonstrating again and
continues as one run with the same budget in demonstrations would."""

from __future__ import annotations

from typing import Any

from ej_gym.certificates.controller import CertifiedController
from ej_gym.synthesis.config import CONFIG_FIELDS, setting_of
from ej_gym.synthesis.executors import Executor
from ej_gym.synthesis.jobs import JobItem, JobResult
from ej_gym.synthesis.report import SynthesisReport, to_plain

__all__ = ["RESUME_KEYS", "Replay"]

RESUME_KEYS: tuple[str, ...] = (
    "scenario_fingerprint",
    "design_fingerprint",
    "demonstrator",
    *(name for name in CONFIG_FIELDS if setting_of(name).replayed and setting_of(name).recorded),
)
"""The settings a resumed run must share with the run it continues: the scenario's and the
design's fingerprints, the demonstrator and the recorded :class:`~ej_gym.synthesis.SynthesisConfig`
fields whose metadata marks them ``replayed`` (``refine_candidates`` is recorded within
``refine``). The budgets and the target may differ: they only decide when it stops."""


class Replay:
    """The recorded demonstrations of a run being resumed, served in place of the executor.

    Args:
        resume: ``(controller, report)`` of the run to continue (a :class:`SynthesisReport` or
            its :meth:`~SynthesisReport.to_dict`).
        settings: the settings of the run that continues it.

    Raises:
        ValueError: ``resume`` is not such a pair, its report has no settings or records, or a
            setting of :data:`RESUME_KEYS` differs (the message names it).
    """

    def __init__(self, resume: tuple[CertifiedController, Any], settings: dict[str, Any]) -> None:
        ctrl, report = resume
        data = report.to_dict() if isinstance(report, SynthesisReport) else report
        if not isinstance(ctrl, CertifiedController) or not isinstance(data, dict):
            raise ValueError("synthesize: resume must be (CertifiedController, report)")
        if not isinstance(data.get("settings"), dict):
            raise ValueError(
                "synthesize: resume: the report has no settings (not written by synthesize, or "
                "damaged): it cannot be resumed"
            )
        if not isinstance(data.get("records"), list):
            raise ValueError(
                "synthesize: resume: the report has no list of records (not written by "
                "synthesize, or damaged): it cannot be resumed"
            )
        old = dict(data["settings"])
        if "flush" not in old and old.get("strategy") == "boxes":
            old["flush"] = 0.0  # recorded before the setting existed: start points at centres
        old.setdefault("reuse_paths", False)  # recorded before the setting existed: none reused
        for key in RESUME_KEYS:
            if to_plain(old.get(key)) != to_plain(settings.get(key)):
                raise ValueError(
                    f"synthesize: resume: setting {key!r} differs from the run it continues "
                    f"({to_plain(old.get(key))!r} there, {to_plain(settings.get(key))!r} here)"
                )
        self.records = list(data.get("records", []))
        self.balls = ctrl.balls
        self.n_records = len(self.records)

    def done(self, n: int) -> bool:
        """Whether ``n`` demonstrations replay every recorded one."""
        return n >= self.n_records

    def _result(self, item: JobItem) -> JobResult:
        rec = self.records[item.index]
        if tuple(float(z) for z in rec["start"]) != tuple(float(z) for z in item.point):
            raise ValueError(
                f"synthesize: resume: demonstration {item.index} started at {rec['start']}, the "
                "replay proposes another point (the recorded run used other settings or code)"
            )
        times = {k: float(rec["times"].get(k, 0.0)) for k in ("demonstrate", "certify", "refine")}
        if rec["success"]:
            b = rec["ball_index"]
            if b is None or not 0 <= int(b) < len(self.balls):
                raise ValueError(f"synthesize: resume: record {item.index} names no ball")
            cert = {
                "delta": rec["delta"], "deltas": rec["deltas"], "binding": rec["binding"],
                "arrival_time": rec["arrival_time"], "refine_gain": rec.get("refine_gain"),
            }  # fmt: skip
            return JobResult(item.index, self.balls[int(b)], None, None, cert, rec["stats"], times)
        return JobResult(
            item.index, None, rec["failure_stage"], rec["failure"], None, rec["stats"], times
        )

    def map(self, ex: Executor, job: Any, items: list[JobItem]) -> list[JobResult]:
        """The results of ``items``: the recorded ones replayed, the others from ``ex``."""
        old = [it for it in items if it.index < self.n_records]
        new = [it for it in items if it.index >= self.n_records]
        out = {it.index: self._result(it) for it in old}
        if new:
            out.update((r.index, r) for r in ex.map(job, new))
        return [out[it.index] for it in items]
