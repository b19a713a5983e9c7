"""Controller synthesis: cover ``Init`` with certified balls, one demonstration at a time,
and the verification of a synthesised controller by simulation.

:func:`synthesize` repeats: choose a start point of Init, ask a
:class:`~ej_gym.demonstrators.protocol.Demonstrator` for a signal ``v(t)`` from there, certify the
rollout (:func:`~ej_gym.certificates.rollout.certify_rollout`) and add its ball to the
:class:`~ej_gym.certificates.controller.CertifiedController` and the
:class:`~ej_gym.coverage.base.Coverage`, until the *certified* coverage (a lower bound) reaches the
target or the budget (demonstrations, time) ends. It returns the controller and a
:class:`SynthesisReport`.

Strategies. ``"boxes"`` (the default) drives the exact box coverage
(:class:`~ej_gym.coverage.boxes.BoxCoverage`): each round demonstrates from the ``workers``
uncovered boxes with the most uncredited volume (ties oldest first; the whole Init box first),
each for its :meth:`~ej_gym.coverage.boxes.BoxCoverage.start_region` (the box, or a slab of it
outside its credits), from the point nearest Init's centre whose box of 0.85 times the median
half-widths of the latest 64 certified boxes still holds the region, dimension by dimension
(:func:`~ej_gym.coverage.box_proposals.flush_start`; the region's centre where it is too wide, and
for the first round; ``flush`` sets the share, 0 for the centre). A region at a face of Init is
thus demonstrated from well inside it, and its certified box reaches into Init instead of half
out of it. Each ball added subtracts its certified boxes from the uncovered ones, or credits them
where a cut would gain too little. When the box a demonstration started from is still
uncovered whole afterwards (the demonstration failed, or its ball was only credited or certified
none of it), it is split in two at the midpoint of its longest
normalised side, an exact split, one failed generation deeper; after ``max_failed_splits``
generations in a row it is given up (left uncovered, never proposed again, counted in
``settings["boxes_given_up"]``); a success resets its generation. The certified fraction is the
exact box coverage's (one minus the uncovered volume plus the credits, rounded down).

``"cells"`` drives the coverage's dyadic partition itself: the start
points are the centres of the largest uncertified cells (the whole Init box first). A ball is
added without refining the partition (it certifies every existing cell it contains); when it
does not contain its own cell, the cell is split to the ball's size: ``ceil(log2(h_d / r_d))``
halvings of dimension ``d`` (``h`` the cell's half-widths, ``r`` those of the box inscribed in the
ball's per-link set, :func:`inscribed_halfwidths`; at most ``max_splits`` halvings per split,
the largest counts reduced first), and the children are tested against every ball near them.
``cell_order="fitted"`` demonstrates first from the cells already split to their parent ball's
size (certified progress from the start when balls are small, more demonstrations in all).
A failed demonstration halves its cell's longest normalised side; after ``max_failed_splits``
failed generations in a row the region is given up (left uncovered, counted in the report's
``settings["cells_given_up"]``). Every demonstration thus starts where its ball is most useful (its
centre at a cell's centre), the partition never spends cells on the boundary layers of balls, and
the certified fraction stays the exact dyadic sum of cells each proven inside one piece of one ball
(the corner test of :mod:`ej_gym.coverage.dyadic`): the same lower bound as before, at a cost of
``O(cells near the ball)`` per ball. ``"balls"`` is the earlier loop: the uncovered point farthest
from every ball centre (:meth:`Coverage.next_uncovered`) and the coverage's own breadth-first
refinement (:meth:`Coverage.add`), which certifies little of Init from about 5 dimensions on.

Rounds and determinism. The loop runs in rounds of ``batch = workers`` start points, proposed in
the main process from the coverage at the round's start (``"boxes"``: the ``batch`` largest
uncovered boxes not given up, ties by age; ``"cells"``: the ``batch`` largest uncertified cells,
ties by row; ``"balls"``: with the run's generator
``np.random.default_rng(seed)``, a proposal repeating an earlier one of the same round, as the
Init centre does while no ball exists, replaced by a uniform point of Init; a proposal that a
ball of the same round ends up covering is still demonstrated). The demonstrate-and-certify jobs
of a round run in an :class:`~ej_gym.synthesis.executors.Executor`; each is a pure function of the
scenario, the demonstrator, its start and ``np.random.default_rng([seed, index])``, ``index`` the
demonstration's 0-based number. Balls are then added in index order. So the in-process, process
pool and Ray executors give identical controllers for the same ``seed`` and ``workers`` (the batch
size, not the executor, shapes the run), provided the demonstrator itself is deterministic given
its generator (a planner stopped by a wall-clock limit before it finds a path is not); a
``time_limit`` (a deadline: no demonstration starts after it, those of a round not yet started
are dropped) is the only stopping rule that depends on the machine.

Workers. For the process pool and Ray the scenario and the demonstrator travel with every job as
one pickled payload, unpickled once per worker process and reused (keyed by a token of the run),
so each worker builds the scenario's cached world, dynamics and design once. A script that uses
the process executor must guard its entry point with ``if __name__ == "__main__":`` (``spawn``).

Refining. With ``refine=True`` each certified demonstration is deformed locally for a larger
box (:func:`ej_gym.synthesis.refine.refine_demonstration`, at most ``refine_candidates`` candidates,
so the run stays deterministic) before its ball is made; the ball is the fresh certificate of the
signal kept, the gain in box log-volume goes into the record (``refine_gain``) and the time into the
``"refine"`` stage. Off by default: it cuts the demonstrations a target needs (most with a
demonstrator whose paths keep little clearance), but a refined demonstration costs about two to
three certificates more, which so far outweighs the demonstrations saved in wall time.

Reusing paths. With ``reuse_paths`` (off by default) the demonstrations of odd index are
offered the path of an earlier one, for a demonstrator that takes a path hint (the OMPL geometric
planners, :meth:`planners.ompl_geometric.OMPLDemonstrator.demonstrate`; others ignore it): of the
latest :data:`~ej_gym.synthesis.config.REUSE_WINDOW` certified demonstrations that were planned
(not reused), the one with the largest radius. The demonstrator tries that path from the new
start before planning and plans only when it collides or its nominal fails a check; the others
always plan, so new paths keep coming. A reused demonstration costs no planning and, being the
best recent path, often certifies a larger radius than a planned one. Every demonstration is
certified from scratch all the same; the offer depends on the records alone, so runs stay
deterministic and resume exactly. It is off by default because it does not pay everywhere: with
RRT at 20 links it reached each level from 90 % to 97.5 % certified with 2-12 % fewer
demonstrations and up to 11 % sooner, but with RRTConnect at 20 links it certified less in a
minute (its bigger early boxes cost more coverage work per ball), and on paper-5r it is mixed
(``docs/synthesis/reuse-paths.md`` has the tables).

Final recounts. With ``recount_share`` (and a ``time_limit``) no round starts once
``(1 - recount_share) x time_limit`` has passed: the boxes of the box coverage with the most
volume not proven covered are counted again with more nodes and thinner slabs
(:meth:`ej_gym.coverage.boxes.BoxCoverage.count_deeper`), then the deep-counted boxes that
certified boxes met since their last count are recounted, the most promising first
(:meth:`ej_gym.coverage.boxes.BoxCoverage.recount`), until the target, the time limit, a signal,
or none is left, and the run ends. Late in a run at 20 links much of what
the balls cover but the coverage has not proven sits in such boxes, and a recount proves it at a
fraction of a demonstration's cost. Each recount is a proven lower bound like any deep count;
the report records them (``SynthesisReport.final_recounts``). They are not part of the records,
so a resumed run replays exactly what was demonstrated.

Rounds in flight (``lookahead``, boxes strategy). With ``lookahead = L`` (default 1) up to
``1 + L`` rounds are in the executor at once: the oldest one's balls are added to the coverage
while the workers demonstrate the rounds after it, so the coverage's bookkeeping and the deep
counts leave the workers' critical path. A round proposed ahead is proposed from the coverage
without the balls of the rounds still in flight, and leaves out the boxes they were proposed for
(:meth:`~ej_gym.coverage.box_proposals.BoxStartPoints.propose_ahead`); rounds are proposed ahead
only once the run has :data:`~ej_gym.synthesis.config.AHEAD_WINDOW` records and the
demonstrations in flight, at the certified gain per demonstration of the latest ones, would take
at most :data:`~ej_gym.synthesis.config.AHEAD_SHARE` of what is left uncertified, and only when a
full round is left to propose that way. Every ball is certified from its own demonstration as
before (where it starts is all lookahead changes). These decisions depend on the records alone,
so a run with lookahead is as deterministic as one without: the same ``seed``, ``workers`` and
settings give the same records whatever the executor and the timing. A signal gives the rounds
in flight up (a resumed run proposes them again, the same way); the time limit lets them finish
(their demonstrations start before the deadline or not at all); reaching the target gives them
up.

The adaptive count schedule (``adaptive_counts``, boxes strategy with deep counts, beyond 12
Init dimensions). Between two rounds the run may make a chunk of deeper counts or recounts of the
box coverage instead of going straight on, by the certified fraction each kind of work gained
per second of wall time lately (:mod:`~ej_gym.synthesis.schedule`). What this is deterministic
in, and what not: the schedule reads the wall clock, so *when* chunks are made depends on the
machine and its load, and chunks change the certified fraction and so the later proposals; two
runs with the same seed and settings then give the same records only up to the first chunk that
differs. ``adaptive_counts=False`` (or a scenario without deep counts) makes the records a
function of the seed and the settings alone, as is every run's ball certificate in every case.
Every chunk made is recorded (``SynthesisReport.schedule["events"]``, with the number of records
before it), and a resumed run makes the recorded chunks again after the same records, whatever
its own setting, so it replays the run it continues exactly and decides anew only after it.

What is certified. Each ball is certified for the scenario's design, in the model (see
:mod:`ej_gym.certificates.rollout` and :mod:`ej_gym.certificates.controller`): its single-ball
radius and its Init-slice box (:mod:`ej_gym.certificates.box`), which is what the coverage counts in
practice (hundreds of times the per-link set's volume at 5 links). With ``per_link=True`` each ball
also carries per-link radii, whose inscribed box the coverage subtracts too (rarely more than the
box adds).

:func:`verify_controller` samples covered initial states (inside the balls' sets, in Init) and
simulates them in *plant mode* (RK4 on the nonlinear arm under the linearizing feedback, fine
steps; no torque limits, the plant equal to the model: the certificate's setting) under the
selected ball's signal, checking reach-the-Goal-without-collision at fine sub-samples.

Settings. Every plain-valued option of :func:`synthesize` is a field of the frozen
:class:`SynthesisConfig`, checked at construction; ``synthesize(scenario, demonstrator,
config=SynthesisConfig(...))`` and the same settings as keywords give the same run.

Modules. :mod:`~ej_gym.synthesis.config` (:class:`SynthesisConfig`),
:mod:`~ej_gym.synthesis.strategy` (how a run picks its start-point strategy, by name, and its
coverage; each strategy lives with its coverage in :mod:`ej_gym.coverage`),
:mod:`~ej_gym.synthesis.jobs` (what the workers run, and their per-process cache),
:mod:`~ej_gym.synthesis.loop` (:func:`synthesize`: the rounds, checkpoints, interrupts),
:mod:`~ej_gym.synthesis.resume` (replaying a stopped run), :mod:`~ej_gym.synthesis.schedule`
(the adaptive count schedule), :mod:`~ej_gym.synthesis.report`
(:class:`SynthesisReport` and its JSON), :mod:`~ej_gym.synthesis.progress` (the progress bar) and
:mod:`~ej_gym.synthesis.verify` (:func:`verify_controller`). The names below are those of this
package.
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
