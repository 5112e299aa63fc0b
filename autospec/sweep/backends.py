"""Where trials run: one by one in this process, a local process pool, or Ray tasks; each
backend reports how every submitted attempt ended (:class:`Completion`)."""

from __future__ import annotations

import contextlib
import os
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from autospec.procs import parent_token
from autospec.sweep.plan import SweepError
from autospec.sweep.trial import TrialTask, execute_trial, init_trial_worker, ray_execute_trial

__all__ = ["BACKENDS", "Completion", "Backend", "SerialBackend", "PoolBackend", "RayBackend",
           "available_cpus", "make_backend"]

BACKENDS: tuple[str, ...] = ("local", "ray", "serial")
"""Where trials run: a local process pool, Ray tasks, or one by one in this process."""


@dataclass
class Completion:
    """How one submitted attempt ended, as a backend reports it."""

    key: str
    returned: dict[str, Any] | None = None
    """what :func:`execute_trial` returned (None: the worker died)"""
    error: str = ""
    """why the worker died"""
    ambiguous: bool = False
    """the death cannot be pinned on this trial (several were in flight in a broken pool)"""


class Backend(Protocol):
    capacity: int
    """the most attempts in flight at once"""
    isolate_retries: bool
    """run the retry of a worker death alone (its deaths may take other trials with them)"""

    def submit(self, key: str, task: TrialTask) -> None: ...

    def wait(self) -> list[Completion]: ...

    def in_flight(self) -> int: ...

    def close(self, abort: bool = False) -> None: ...


class SerialBackend:
    """Runs each trial in this process when :meth:`wait` is called."""

    capacity = 1
    isolate_retries = False

    def __init__(self) -> None:
        self._queue: deque[tuple[str, TrialTask]] = deque()

    def submit(self, key: str, task: TrialTask) -> None:
        self._queue.append((key, task))

    def in_flight(self) -> int:
        return len(self._queue)

    def wait(self) -> list[Completion]:
        key, task = self._queue.popleft()
        return [Completion(key, execute_trial(task))]

    def close(self, abort: bool = False) -> None:
        self._queue.clear()


class PoolBackend:
    """A spawn-context process pool, rebuilt whenever a worker dies."""

    isolate_retries = True

    def __init__(self, workers: int) -> None:
        self.capacity = workers
        self._pool: Any = None
        self._futures: dict[Any, str] = {}

    def _executor(self) -> Any:
        if self._pool is None:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            self._pool = ProcessPoolExecutor(max_workers=self.capacity,
                                             mp_context=multiprocessing.get_context("spawn"),
                                             initializer=init_trial_worker,
                                             initargs=(parent_token(),))
        return self._pool

    def submit(self, key: str, task: TrialTask) -> None:
        self._futures[self._executor().submit(execute_trial, task)] = key

    def in_flight(self) -> int:
        return len(self._futures)

    def wait(self) -> list[Completion]:
        from concurrent.futures import FIRST_COMPLETED
        from concurrent.futures import wait as wait_futures
        from concurrent.futures.process import BrokenProcessPool

        done, _ = wait_futures(list(self._futures), return_when=FIRST_COMPLETED)
        if any(isinstance(f.exception(), BrokenProcessPool) for f in done):
            # The pool is broken: every future still pending fails with it. Collect them all,
            # so that the deaths are judged together.
            done, _ = wait_futures(list(self._futures))
            dead = [f for f in done if isinstance(f.exception(), BrokenProcessPool)]
            out = [self._completion(f, ambiguous=len(dead) > 1) for f in done]
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
            return out
        return [self._completion(f, ambiguous=False) for f in done]

    def _completion(self, future: Any, ambiguous: bool) -> Completion:
        key = self._futures.pop(future)
        exc = future.exception()
        if exc is None:
            return Completion(key, future.result())
        return Completion(key, None, f"worker process died ({type(exc).__name__}: {exc})",
                           ambiguous)

    def close(self, abort: bool = False) -> None:
        if self._pool is None:
            return
        if abort:
            # Python 3.11 has no public way to stop running workers; terminate them so that
            # none keeps writing into a run folder after the sweep stopped.
            for p in list(getattr(self._pool, "_processes", {}).values()):
                p.terminate()
        self._pool.shutdown(wait=not abort, cancel_futures=True)
        self._pool = None
        self._futures.clear()


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as e:
        raise SweepError(f"the ray backend needs Ray, which is not installed ({e}); install "
                         f"it with: pip install 'autospec[ray]'  (or: pip install ray)") from None
    return ray


class RayBackend:
    """One Ray task per trial attempt; Ray reports exactly which task lost its worker."""

    isolate_retries = False

    def __init__(self, address: str | None, workers: int | None,
                 log: Callable[[str], None]) -> None:
        ray = self._ray = _import_ray()
        self._started = False
        if ray.is_initialized():
            log("ray: using the Ray connection this process already has")
        elif address:
            try:
                ray.init(address=address)
            except Exception as e:  # noqa: BLE001 - ConnectionError, ValueError, ...
                raise SweepError(f"cannot connect to the Ray cluster at {address!r}: "
                                 f"{type(e).__name__}: {e}") from None
            log(f"ray: connected to the cluster at {address}")
        else:
            cpus = workers or available_cpus()
            try:
                ray.init(address="local", num_cpus=cpus, include_dashboard=False,
                         log_to_driver=False)
            except Exception as e:  # noqa: BLE001
                raise SweepError(f"cannot start a local Ray cluster: {type(e).__name__}: "
                                 f"{e}") from None
            self._started = True
            log(f"ray: started a local cluster with {cpus} CPUs")
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.capacity = max(1, workers or cpus)
        self._remote = ray.remote(ray_execute_trial).options(
            num_cpus=1, max_retries=0, retry_exceptions=False)
        self._refs: dict[Any, str] = {}

    def submit(self, key: str, task: TrialTask) -> None:
        self._refs[self._remote.remote(task)] = key

    def in_flight(self) -> int:
        return len(self._refs)

    def wait(self) -> list[Completion]:
        ray = self._ray
        ready, _ = ray.wait(list(self._refs), num_returns=1)
        out = []
        for ref in ready:
            key = self._refs.pop(ref)
            try:
                out.append(Completion(key, ray.get(ref)))
            except ray.exceptions.RayError as e:
                first = str(e).strip().splitlines()[0] if str(e).strip() else ""
                out.append(Completion(key, None, f"ray task failed ({type(e).__name__}: "
                                                  f"{first[:300]})"))
        return out

    def close(self, abort: bool = False) -> None:
        if abort:
            for ref in self._refs:
                with contextlib.suppress(Exception):  # best effort while stopping
                    self._ray.cancel(ref, force=True)
        self._refs.clear()
        if self._started:
            self._ray.shutdown()


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask; ``os.cpu_count()`` elsewhere)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def make_backend(backend: str, address: str | None, workers: int | None, n_todo: int,
                  log: Callable[[str], None]) -> Backend:
    if backend == "serial":
        return SerialBackend()
    if backend == "ray":
        return RayBackend(address or os.environ.get("RAY_ADDRESS") or None, workers, log)
    cpus = available_cpus()
    if workers is not None and workers > cpus:
        log(f"local backend: {workers} workers asked for, {cpus} CPUs here; using {cpus}")
    return PoolBackend(max(1, min(workers or cpus, cpus, n_todo)))
