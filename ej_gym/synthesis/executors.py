"""Executors: where the independent jobs of a synthesis run (in-process, a process pool, Ray).

An :class:`Executor` has one job: ``map(fn, items)`` returns ``[fn(item) for item in items]`` in
the order of ``items``, possibly computing them in parallel elsewhere. Results must not depend on
where they were computed, so ``fn`` must be a pure function of its item (randomness seeded from
the item). For the process pool and Ray, ``fn`` and every item must pickle (``fn`` a module-level
function or an instance of a module-level class; Ray uses cloudpickle, which also takes closures).

- :class:`LocalExecutor`: a plain loop in this process (no pickling, the default).
- :class:`ProcessExecutor`: a :class:`concurrent.futures.ProcessPoolExecutor` of ``workers``
  processes started with ``spawn`` (safe with threads, numba and every platform); the pool starts
  at the first :meth:`~ProcessExecutor.map` and lives until :meth:`~ProcessExecutor.close`.
- :class:`RayExecutor`: Ray remote tasks, for users who outgrow one machine. Ray is imported only
  when one is made (``pip install ray``); without ``address`` and with no Ray running it starts a
  local Ray with ``num_cpus=workers`` (and shuts it down on :meth:`~RayExecutor.close`); with
  ``address`` (e.g. ``"auto"`` or ``"ray://host:10001"``) it joins that cluster.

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
    "ProcessExecutor",
    "RayExecutor",
    "cached_job",
    "make_executor",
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
    breaks the pool: :meth:`map` then starts a new pool and computes the items again (the jobs
    are pure functions of their items), at most ``retries`` times per call; :attr:`restarts`
    counts the pools replaced.

    Args:
        workers: number of processes (>= 1).
        mp_context: a multiprocessing start method name (default ``"spawn"``).
        initializer, initargs: run once in each worker process when it starts.
        retries: new pools one :meth:`map` may start after a worker died (default 3).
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
        from concurrent.futures.process import BrokenProcessPool

        items = list(items)
        if not items:
            return []
        for attempt in range(self.retries + 1):
            pool = self._get_pool()
            try:
                return self._results(pool, fn, items)
            except BrokenProcessPool as exc:
                self.close()
                if attempt == self.retries:
                    raise RuntimeError(
                        f"ProcessExecutor: a worker process died {self.retries + 1} times in one "
                        f"map ({exc}); the pool was shut down"
                    ) from exc
                self.restarts += 1
        raise AssertionError("unreachable")  # pragma: no cover

    @staticmethod
    def _results(pool: Any, fn: Callable[[Any], Any], items: list[Any]) -> list[Any]:
        """The items' results in order. Besides the pool's own detection of a dead worker, the
        workers are watched while the jobs run: a worker killed while it wrote its result can
        leave a partial message that the pool's result reader waits on for ever, so a worker
        that exited is reported as a broken pool at once."""
        from concurrent.futures import wait
        from concurrent.futures.process import BrokenProcessPool

        futures = [pool.submit(fn, item) for item in items]
        while True:
            _, pending = wait(futures, timeout=_WATCH_S)
            if not pending:
                return [f.result() for f in futures]
            processes = list((getattr(pool, "_processes", None) or {}).values())
            dead = [p.exitcode for p in processes if p.exitcode is not None]
            if dead:
                raise BrokenProcessPool(f"a worker process exited (exit code {dead[0]})")

    def close(self) -> None:
        """Terminate the worker processes."""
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
        items = list(items)
        if not items:
            return []
        ray = self._ray
        fn_ref = ray.put(fn)  # serialised once, shared by the tasks
        refs = [self._remote.remote(fn_ref, item) for item in items]
        return list(ray.get(refs))

    def close(self) -> None:
        """Shut Ray down if this executor started it."""
        if self._owns:
            self._owns = False
            self._ray.shutdown()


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
