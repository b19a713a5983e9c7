"""Resuming a stopped synthesis run: its recorded demonstrations are served in place of the
executor's results (:class:`Replay`), so the loop replays them without demonstrating again and
continues as one run with the same budget in demonstrations would.

The checkpoint is not trusted: every ball of its controller is checked by the proof checker
(:meth:`~ej_gym.certificates.controller.CertifiedController.check`) before the coverage is
rebuilt from it. A ball the checker does not prove is certified afresh from its own start and
signal with the run's settings (and that certificate's ball replaces it), or, when that fails
too, the resume is refused: a forged or corrupted ball is never carried forward."""

from __future__ import annotations

import logging
from typing import Any

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.certificates.controller import CertifiedController
from ej_gym.synthesis.config import CONFIG_FIELDS, setting_of, with_legacy
from ej_gym.synthesis.executors import Executor
from ej_gym.synthesis.jobs import JobItem, JobResult
from ej_gym.synthesis.report import SynthesisReport, to_plain

__all__ = ["RESUME_KEYS", "Replay", "checked_balls"]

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

_LOG = logging.getLogger(__name__)


def checked_balls(
    ctrl: CertifiedController, settings: dict[str, Any]
) -> tuple[tuple[CertifiedBall, ...], dict[int, dict[str, Any]]]:
    """The checkpoint's balls, each proven by the checker or certified afresh.

    Returns:
        ``(balls, fresh)``: the balls in order, and for each ball that was certified afresh its
        certificate's summary (``delta``, ``deltas``, ``binding``, ``arrival_time``), by index.

    Raises:
        ValueError: a ball that the checker does not prove and whose start and signal do not
            certify (naming it).
    """
    from ej_gym.certificates.rollout import certify_rollout

    balls = list(ctrl.balls)
    fresh: dict[int, dict[str, Any]] = {}
    if balls:
        _LOG.info("synthesize: resume: checking the %d balls of the checkpoint", len(balls))
    workers = settings.get("workers")
    workers = workers if isinstance(workers, int) and not isinstance(workers, bool) else 1
    for i, why in ctrl.check(workers=max(1, workers)):
        ball = balls[i]
        try:
            cert = certify_rollout(
                ctrl.scenario, ball.x0, ball.v, design=ctrl.design,
                per_link=bool(settings.get("per_link")),
                samples_per_period=int(settings.get("samples_per_period") or 8),
            )  # fmt: skip
        except ValueError as exc:
            raise ValueError(
                f"synthesize: resume: ball {i} of the checkpoint is not proven ({why}) and its "
                f"start and signal do not certify ({exc}): the checkpoint is corrupt"
            ) from None
        if not cert.valid:
            raise ValueError(
                f"synthesize: resume: ball {i} of the checkpoint is not proven ({why}) and its "
                "start and signal certify nothing: the checkpoint is corrupt"
            )
        _LOG.warning(
            "synthesize: resume: ball %d of the checkpoint is not proven (%s); it is replaced "
            "by its demonstration's fresh certificate",
            i,
            why,
        )
        balls[i] = cert.ball()
        fresh[i] = {
            "delta": cert.delta,
            "deltas": None if cert.deltas is None else cert.deltas.tolist(),
            "binding": cert.binding,
            "arrival_time": cert.arrival_time,
        }
    return tuple(balls), fresh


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
        old = with_legacy(data["settings"])  # what runs recorded before a setting had
        for key in RESUME_KEYS:
            if to_plain(old.get(key)) != to_plain(settings.get(key)):
                raise ValueError(
                    f"synthesize: resume: setting {key!r} differs from the run it continues "
                    f"({to_plain(old.get(key))!r} there, {to_plain(settings.get(key))!r} here)"
                )
        self.records = list(data.get("records", []))
        self.balls, self.fresh = checked_balls(ctrl, settings)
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
            cert.update(self.fresh.get(int(b), {}))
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
