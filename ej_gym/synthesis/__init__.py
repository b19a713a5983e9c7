"""Controller synthesis: cover ``Init`` with certified balls, one demonstration at a time,
and the verification of a synthesised controller by simulation.

:func:`synthesize` repeats: choose a start point of Init, ask a
:class:`~ej_gym.demonstrators.protocol.Demonstrator` for a signal ``v(t)`` from there, certify the
rollout (:func:`~ej_gym.certificates.rollout.certify_rollout`) and add its ball to the
:class:`~ej_gym.certificates.controller.CertifiedController` and the
:class:`~ej_gym.coverage.base.Coverage`, until the *certified* coverage (a lower bound) reaches the
target or the budget (demonstrations, time) ends. It returns the controller and a
:class:`SynthesisReport`.

The strategies, the rounds and their determinism, the rounds in flight (``lookahead``), the
adaptive count schedule (what it leaves deterministic and what not), the workers, refining,
reusing paths, the final recounts and what is certified: ``docs/api/synthesis.md`` ("How a run
works"). The modules are :mod:`~ej_gym.synthesis.config` (:class:`SynthesisConfig`),
:mod:`~ej_gym.synthesis.strategy`, :mod:`~ej_gym.synthesis.jobs`, :mod:`~ej_gym.synthesis.loop`
(:func:`synthesize`), :mod:`~ej_gym.synthesis.resume`, :mod:`~ej_gym.synthesis.schedule` (the
adaptive count schedule), :mod:`~ej_gym.synthesis.report` (:class:`SynthesisReport`),
:mod:`~ej_gym.synthesis.progress` and :mod:`~ej_gym.synthesis.verify` (:func:`verify_controller`);
the names below are those of this package.
"""

from ej_gym.synthesis.config import SynthesisConfig
from ej_gym.synthesis.loop import synthesize
from ej_gym.synthesis.report import (
    STAGES,
    STOP_REASONS,
    DemonstrationRecord,
    SynthesisReport,
    describe_demonstrator,
)
from ej_gym.synthesis.resume import RESUME_KEYS
from ej_gym.synthesis.strategy import (
    CELL_ORDERS,
    COVERAGE_METHODS,
    STRATEGIES,
    inscribed_halfwidths,
)
from ej_gym.synthesis.verify import VerificationResult, sample_covered_states, verify_controller

__all__ = [
    "CELL_ORDERS",
    "COVERAGE_METHODS",
    "RESUME_KEYS",
    "STAGES",
    "STOP_REASONS",
    "STRATEGIES",
    "DemonstrationRecord",
    "SynthesisConfig",
    "SynthesisReport",
    "VerificationResult",
    "describe_demonstrator",
    "inscribed_halfwidths",
    "sample_covered_states",
    "synthesize",
    "verify_controller",
]
