"""Executors: where the independent jobs of a synthesis run (in-process, a process pool, Ray).

An :class:`Executor` has one job: ``map(fn, items)`` returns ``[fn(item) for item in items]`` in
the order of ``items``, possibly computing them in parallel elsewhere. Results must not depend on
where they were computed, so ``fn`` must be a pure function of its item (randomness seeded from
the item). For the process pool and Ray, ``fn`` and every item must pickle (``fn`` a module-level
function or an instance of a module-level class; Ray uses cloudpickle, which also takes closures).

Rounds in flight. The built-in executors also have ``submit(fn, items)``: it hands the items to
the workers and returns at once a :class:`Pending` whose :meth:`~Pending.result` waits for the
same list ``map`` returns, so that a caller keeps the workers busy with the next items while it
does other work (synthesis adds one round's balls to its coverage while the workers demonstrate
the next round). :func:`submit` gives any executor this form: one without ``submit`` computes the
items with ``map`` when their result is asked for. :class:`LocalExecutor` does the same (it has
no workers to keep busy).

- :class:`LocalExecutor`: a plain loop in this process (no pickling, the default).
- :class:`ProcessExecutor`: a :class:`concurrent.futures.ProcessPoolExecutor` of ``workers``
  processes started with ``spawn`` (safe with threads, numba and every platform); the pool starts
  at the first :meth:`~ProcessExecutor.map` and lives until :meth:`~ProcessExecutor.close`.
- :class:`RayExecutor`: Ray remote tasks, for users who outgrow one machine. Ray is imported only
  when one is made (``pip install ray``); without ``address`` and with no Ray running it starts a
  local Ray with ``num_cpus=workers`` (and shuts it down on :meth:`~RayExecutor.close`); with
  ``address`` it joins a running Ray cluster: ``"auto"`` (the cluster this machine belongs to,
  started by ``ray start --head`` here or joined by ``ray start --address=HEAD:6379``),
  ``"HEAD:6379"`` (its head node's address) or ``"ray://HEAD:10001"`` (Ray Client, from outside
  the cluster). ``ej-gym synthesize --executor ray --ray-address ADDRESS`` (the setting
  ``ray_address`` of :class:`~ej_gym.synthesis.SynthesisConfig`) runs a synthesis on the
  cluster: each round's demonstrations become tasks of one CPU each wherever the cluster has
  CPUs, and ``--workers`` sets the start points per round (one per CPU of the cluster is a good
  choice). Every node needs this package installed (the same version) and, for the OMPL
  planners, the planners extra.

``fn`` is sent along with every item (pickled once per :meth:`map` for Ray, once per item for the
process pool); a callable that is costly to rebuild can make its unpickling cheap by caching on a
token: :func:`cached_job` unpickles such a job once per worker process.

All executors are context managers (``with make_executor("process", 2) as ex: ...``).
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
from collections.abc import Callable, Iterable
from typing import Any, Protocol, TypeVar, runtime_checkable

__all__ = [
    "EXECUTORS",
    "WORKER_CACHE_SIZE",
    "Executor",
    "LocalExecutor",
    "Pending",
    "ProcessExecutor",
    "RayExecutor",
    "cached_job",
    "make_executor",
    "submit",
]

_T = TypeVar("_T")

EXECUTORS: tuple[str, ...] = ("local", "process", "ray")
"""The names :func:`make_executor` accepts."""


@runtime_checkable
class Executor(Protocol):
    """Computes ``fn`` over items, preserving their order.

    Attributes:
        name: a short label (``"local"``, ``"process"``, ``"ray"``).
        workers: how many items it computes at once (1 for :class:`LocalExecutor`).
    """

    name: str
    workers: int

    def map(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> list[Any]:
        """``[fn(item) for item in items]``, in order."""

    def close(self) -> None:
        """Release the workers."""


@runtime_checkable
class Pending(Protocol):
    """Items handed to an executor's workers (:func:`submit`), their results not yet collected."""

    def result(self) -> list[Any]:
        """Wait for the results, ``[fn(item) for item in items]`` in order (what ``map`` returns;
        it raises what ``map`` raises). Called at most once."""

    def cancel(self) -> None:
        """Give the items up: those not yet started are not started (as far as the executor
        can); their results are never asked for."""


class _Deferred:
    """A :class:`Pending` computed when its result is asked for: ``compute()``, once."""

    def __init__(self, compute: Callable[[], list[Any]]) -> None:
        self._compute: Callable[[], list[Any]] | None = compute

    def result(self) -> list[Any]:
        compute, self._compute = self._compute, None
        if compute is None:
            raise RuntimeError("Pending.result: called twice, or after cancel")
        return compute()

    def cancel(self) -> None:
        self._compute = None


def submit(executor: Any, fn: Callable[[Any], Any], items: Iterable[Any]) -> Pending:
    """``executor.submit(fn, items)`` when the executor has it, else a :class:`Pending` that runs
    ``executor.map(fn, items)`` when its result is asked for (nothing runs meanwhile)."""
    own = getattr(executor, "submit", None)
    if callable(own):
        pending: Pending = own(fn, items)
        return pending
    items = list(items)
    return _Deferred(lambda: list(executor.map(fn, items)))


class _Base:
    name = "base"
    workers = 1

    def __enter__(self) -> Any:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        """Release the executor's resources (safe to call repeatedly)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(workers={self.workers})"


def _check_workers(owner: str, workers: Any) -> int:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"{owner}: workers must be an integer >= 1, got {workers!r}")
    return int(workers)


class LocalExecutor(_Base):
    """Computes the items one after the other in this process."""

    name = "local"

    def __init__(self) -> None:
        self.workers = 1

    def map(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> list[Any]:
        """``[fn(item) for item in items]``, in order, in this process."""
        return [fn(item) for item in items]

    def submit(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Pending:
        """The items computed in this process when their result is asked for (a
        :class:`Pending`)."""
        items = list(items)
        return _Deferred(lambda: self.map(fn, items))


def _worker_start(initializer: Callable[..., Any] | None, initargs: tuple[Any, ...]) -> None:
    """Run in every worker process first: Ctrl-C (SIGINT, sent to the whole process group) is
    the parent's to handle, so a worker ignores it and is stopped by the parent's shutdown."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if initializer is not None:
        initializer(*initargs)


_WATCH_S = 0.5  # seconds between checks that every worker process is alive


class ProcessExecutor(_Base):
    """A pool of ``workers`` processes (``spawn`` start method by default).

    Workers ignore SIGINT (the parent decides what an interrupt means) and are terminated by
    :meth:`close`, so no worker outlives the executor. A worker that dies (killed, out of memory)
    breaks the pool: the executor then starts a new pool and hands it again every item of every
    round in flight whose result was not collected (the jobs are pure functions of their items),
    at most ``retries`` times for the items of one :meth:`map` or :meth:`submit`; :attr:`restarts`
    counts the pools replaced.

    Args:
        workers: number of processes (>= 1).
        mp_context: a multiprocessing start method name (default ``"spawn"``).
        initializer, initargs: run once in each worker process when it starts.
        retries: new pools the items of one :meth:`map` or :meth:`submit` may start after a worker
            died (default 3).
    """

    name = "process"

    def __init__(
        self,
        workers: int,
        *,
        mp_context: str = "spawn",
        initializer: Callable[..., Any] | None = None,
        initargs: tuple[Any, ...] = (),
        retries: int = 3,
    ) -> None:
        self.workers = _check_workers("ProcessExecutor", workers)
        if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
            raise ValueError(f"ProcessExecutor: retries must be an integer >= 0, got {retries!r}")
        self._context = multiprocessing.get_context(mp_context)
        self._initializer = initializer
        self._initargs = tuple(initargs)
        self.retries = retries
        self.restarts = 0
        self._pool: Any = None
        self._in_flight: list[_PoolPending] = []  # submitted, results not yet collected

    def _get_pool(self) -> Any:
        if self._pool is None:
            from concurrent.futures import ProcessPoolExecutor

            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=self._context,
                initializer=_worker_start,
                initargs=(self._initializer, self._initargs),
            )
        return self._pool

    def map(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> list[Any]:
        """``[fn(item) for item in items]``, in order, on the worker processes."""
        return self.submit(fn, items).result()

    def submit(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Pending:
        """Hand the items to the worker processes (in order: a free worker takes the first item
        not yet started, after the items submitted before) and return at once."""
        from concurrent.futures.process import BrokenProcessPool

        pending = _PoolPending(self, fn, list(items))
        if not pending.items:
            return pending
        self._in_flight.append(pending)
        try:
            pending.start(self._get_pool())
        except BrokenProcessPool as exc:  # a worker died since the last result was read
            pending._retry_or_close(exc)  # the new pool is handed these items too
        return pending

    def _replace_pool(self, cause: BaseException) -> None:
        """A worker died: shut the broken pool down, start a new one and hand it again every item
        in flight whose result was not collected."""
        in_flight = list(self._in_flight)
        self._terminate()
        self.restarts += 1
        pool = self._get_pool()
        for pending in in_flight:
            pending.start(pool)
        self._in_flight = in_flight

    def _done(self, pending: _PoolPending) -> None:
        if pending in self._in_flight:
            self._in_flight.remove(pending)

    def _terminate(self) -> None:
        """Terminate the worker processes (their items in flight are kept for a new pool)."""
        if self._pool is not None:
            pool, self._pool = self._pool, None
            processes = list(getattr(pool, "_processes", {}).values())
            pool.shutdown(wait=False, cancel_futures=True)
            for proc in processes:  # no worker outlives the executor
                if proc.is_alive():
                    proc.terminate()
            for proc in processes:
                proc.join(timeout=5.0)
                if proc.is_alive():
                    proc.kill()
                    proc.join(timeout=5.0)

    def close(self) -> None:
        """Terminate the worker processes (the items in flight are given up)."""
        self._in_flight = []
        self._terminate()


class _PoolPending:
    """Items on a :class:`ProcessExecutor`'s pool (:meth:`ProcessExecutor.submit`)."""

    def __init__(self, executor: ProcessExecutor, fn: Callable[[Any], Any], items: list[Any]):
        self.executor, self.fn, self.items = executor, fn, items
        self.futures: list[Any] = []
        self.attempts = 0  # pools these items were handed to after a worker died

    def start(self, pool: Any) -> None:
        self.futures = [pool.submit(self.fn, item) for item in self.items]

    def result(self) -> list[Any]:
        """The items' results in order. Besides the pool's own detection of a dead worker, the
        workers are watched while the jobs run: a worker killed while it wrote its result can
        leave a partial message that the pool's result reader waits on for ever, so a worker
        that exited is reported as a broken pool at once."""
        from concurrent.futures import wait
        from concurrent.futures.process import BrokenProcessPool

        if not self.items:
            return []
        ex = self.executor
        while True:
            try:
                while True:
                    _, pending = wait(self.futures, timeout=_WATCH_S)
                    if not pending:
                        results = [f.result() for f in self.futures]
                        ex._done(self)
                        return results
                    pool = ex._pool
                    processes = list((getattr(pool, "_processes", None) or {}).values())
                    dead = [p.exitcode for p in processes if p.exitcode is not None]
                    if dead:
                        raise BrokenProcessPool(f"a worker process exited (exit code {dead[0]})")
            except BrokenProcessPool as exc:
                if self not in ex._in_flight:
                    raise  # the executor was closed meanwhile
                self._retry_or_close(exc)

    def _retry_or_close(self, exc: BaseException) -> None:
        """A worker died while these items were in flight (or before they could be handed over):
        start a new pool with every item in flight, or, after ``retries`` new pools, close the
        executor and raise :class:`RuntimeError`."""
        ex = self.executor
        if self.attempts == ex.retries:
            ex.close()
            raise RuntimeError(
                f"ProcessExecutor: a worker process died {ex.retries + 1} times while "
                f"these items ran ({exc}); the pool was shut down"
            ) from exc
        self.attempts += 1
        ex._replace_pool(exc)

    def cancel(self) -> None:
        for f in self.futures:
            f.cancel()
        self.executor._done(self)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as exc:
        raise ImportError(
            "RayExecutor needs Ray, which is not installed: `pip install ray` (or use the "
            "'local' or 'process' executor)"
        ) from exc
    return ray


def _ray_call(fn: Callable[[Any], Any], item: Any) -> Any:
    return fn(item)


class RayExecutor(_Base):
    """Ray remote tasks, one per item, each asking for one CPU.

    Args:
        workers: the number of CPUs of the local Ray this starts when none is running and no
            ``address`` is given (``ray.init(num_cpus=workers)``); otherwise the batch size
            the caller plans for (the cluster decides where tasks run).
        address: a Ray cluster to join (``ray.init(address=...)``), default none (a local Ray).
        **init_kwargs: more :func:`ray.init` arguments (the dashboard is off and worker output is
            not forwarded unless given).

    Raises:
        ImportError: Ray is not installed (with what to do about it).
    """

    name = "ray"

    def __init__(self, workers: int, address: str | None = None, **init_kwargs: Any) -> None:
        self.workers = _check_workers("RayExecutor", workers)
        ray = _import_ray()
        self._ray = ray
        self._owns = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address is None:
                kwargs["num_cpus"] = self.workers
            else:
                kwargs["address"] = address
            kwargs.update(init_kwargs)
            ray.init(**kwargs)
            self._owns = True
        self._remote = ray.remote(num_cpus=1)(_ray_call)

    def map(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> list[Any]:
        """``[fn(item) for item in items]``, in order, as Ray tasks."""
        return self.submit(fn, items).result()

    def submit(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Pending:
        """Start the items as Ray tasks and return at once (Ray runs them wherever CPUs are
        free, and runs a task again when its worker dies)."""
        items = list(items)
        if not items:
            return _Deferred(list)
        ray = self._ray
        fn_ref = ray.put(fn)  # serialised once, shared by the tasks
        return _RayPending(ray, [self._remote.remote(fn_ref, item) for item in items])

    def close(self) -> None:
        """Shut Ray down if this executor started it."""
        if self._owns:
            self._owns = False
            self._ray.shutdown()


class _RayPending:
    """Ray tasks in flight (:meth:`RayExecutor.submit`)."""

    def __init__(self, ray: Any, refs: list[Any]) -> None:
        self._ray, self._refs = ray, refs

    def result(self) -> list[Any]:
        return list(self._ray.get(self._refs))

    def cancel(self) -> None:
        for ref in self._refs:
            try:
                self._ray.cancel(ref)
            except Exception:  # pragma: no cover - a task that finished or a Ray that is gone
                pass


def make_executor(
    name: str, workers: int | None = None, **kwargs: Any
) -> LocalExecutor | ProcessExecutor | RayExecutor:
    """An executor by name: ``"local"``, ``"process"`` or ``"ray"``.

    Args:
        name: one of :data:`EXECUTORS`.
        workers: processes / CPUs for ``"process"`` and ``"ray"`` (default ``os.cpu_count()``);
            ignored by ``"local"``.
        **kwargs: passed to the executor's constructor (``address`` for Ray, ...).

    Raises:
        ValueError: an unknown name or a bad ``workers``.
    """
    if name == "local":
        return LocalExecutor()
    if workers is None:
        workers = os.cpu_count() or 1
    if name == "process":
        return ProcessExecutor(workers, **kwargs)
    if name == "ray":
        return RayExecutor(workers, **kwargs)
    raise ValueError(f"make_executor: unknown executor {name!r}; known: {', '.join(EXECUTORS)}")


WORKER_CACHE_SIZE = 4
"""How many jobs :func:`cached_job` keeps per process (the oldest is dropped first)."""

_WORKER_JOBS: dict[str, Any] = {}  # jobs unpickled in this (worker) process, by token


def cached_job(token: str, payload: bytes, factory: Callable[..., _T]) -> _T:
    """The job of ``token`` in this process: built on first use as
    ``factory(pickle.loads(payload), token=token)``, then reused by every later task of the same
    token (so a scenario's cached world and design and a demonstrator's state are built once per
    worker, not once per item).

    A job makes its unpickling cheap with it: ``__reduce__`` returns
    ``(cached_job, (token, payload, factory))``, with ``payload`` its pickled state (pickled once)
    and ``factory`` a module-level callable. Tokens must be unique per job (a ``uuid4`` hex); the
    last :data:`WORKER_CACHE_SIZE` jobs are kept.

    Args:
        token: the job's identity.
        payload: the pickled state passed to ``factory``.
        factory: builds the job from the state (keyword ``token``).
    """
    job = _WORKER_JOBS.get(token)
    if job is None:
        job = _WORKER_JOBS[token] = factory(pickle.loads(payload), token=token)
        while len(_WORKER_JOBS) > WORKER_CACHE_SIZE:
            _WORKER_JOBS.pop(next(iter(_WORKER_JOBS)))
    return job
