"""Learning edge tasks ahead of time in worker processes (one core each).

The search asks for edges one at a time, in Dijkstra's order, but often knows early which ones
it will ask for next: every out-edge of the vertex it just popped, the out-edges of the next
vertices in its queue, the first edge of each refinement candidate. ``EdgeCache.prefetch``
hands those to an :class:`EdgePool`, whose workers learn them while the search waits for the
one it needs first.

Results do not depend on the number of workers: an edge's training and evaluation draw only
from generators derived from its task key (in a worker exactly as in the main process, with
the same single torch thread), and the search consumes outcomes in its own order. Work done
ahead for an edge the search never asks for costs wall time only: it is not counted in the
run's env steps.

The pool knows nothing of edges: :meth:`EdgePool.submit` takes the function a worker runs
(``learn(world, learner, *args)``, e.g. :func:`autospec.edges.learn_payload`).

Workers rebuild the world from a picklable recipe (``Scenario.world``), once per process. They
are forked where the platform can (:func:`start_method`), since a spawned worker imports
torch, torchrl and autospec again before its first edge. Workers die with the process that
started them (:func:`autospec.procs.end_with_parent`).
"""

from __future__ import annotations

import copy
import multiprocessing as mp
import pickle
import sys
from multiprocessing.pool import AsyncResult
from typing import Any, Callable

import torch

from autospec.procs import init_worker, parent_token
from autospec.trainers.protocol import EdgeLearner
from autospec.world import World

__all__ = ["EdgePool", "start_method"]

_WORKER: dict[str, Any] = {}


def start_method() -> str:
    """"fork" on platforms that have it, else "spawn"; also "spawn" where a forked child could
    not work: CUDA initialised here (a forked child cannot use it) or this process a Ray worker
    (its gRPC threads are not fork-safe). Forking is safe for the workers' torch: each sets one
    intra-op thread before any work, so no inherited OpenMP state is used."""
    ray = sys.modules.get("ray")
    if "fork" not in mp.get_all_start_methods() or torch.cuda.is_initialized() \
            or (ray is not None and ray.is_initialized()):
        return "spawn"
    return "fork"


def _init_worker(world_factory: Callable[[], World], learner: EdgeLearner,
                 parent: tuple[int, bool]) -> None:
    init_worker(parent)
    _WORKER["world"] = world_factory()
    _WORKER["learner"] = learner


def _run_in_worker(learn: Callable[..., Any], args: bytes) -> bytes:
    return pickle.dumps(learn(_WORKER["world"], _WORKER["learner"], *pickle.loads(args)))


class EdgePool:
    """``workers`` processes that learn edge tasks (see the module docstring).

    :param world_factory: a picklable callable that builds the search's world.
    :param learner: the search's learner (pickled into every worker).
    :param workers: processes (>= 1).
    """

    def __init__(self, world_factory: Callable[[], World], learner: EdgeLearner,
                 workers: int) -> None:
        if workers < 1:
            raise ValueError(f"EdgePool: workers must be >= 1, got {workers}")
        self.workers = workers
        config = getattr(learner, "config", None)
        if getattr(config, "progress_bar", False):   # bars of parallel workers would garble
            learner = copy.copy(learner)
            learner.config = config.replace(progress_bar=False)
        self._pool = mp.get_context(start_method()).Pool(workers, _init_worker,
                                                  (world_factory, learner, parent_token()))
        self._jobs: dict[str, AsyncResult] = {}

    def submit(self, key: str, learn: Callable[..., Any], *args: Any,
               speculative: bool = False) -> bool:
        """Start ``learn(world, learner, *args)`` in a worker as task ``key`` (unless it is
        already under way); ``learn`` must pickle (a module-level function). A ``speculative``
        task is only started while a worker is free. Returns whether the task is (now) under
        way."""
        if key in self._jobs:
            return True
        if speculative and self.busy() >= self.workers:
            return False
        # tensors travel by value: multiprocessing's own pickler would share their storage
        # through a file-descriptor handshake, which a worker terminated by close() can break
        # mid-way (a "Connection reset by peer" traceback from the sharer thread)
        self._jobs[key] = self._pool.apply_async(_run_in_worker, (learn, pickle.dumps(args)))
        return True

    def busy(self) -> int:
        """Tasks started and not yet finished."""
        return sum(not job.ready() for job in self._jobs.values())

    def __contains__(self, key: str) -> bool:
        return key in self._jobs

    def take(self, key: str) -> Any:
        """Wait for ``key``'s task and return what it returned (a worker's error is raised
        here)."""
        return pickle.loads(self._jobs.pop(key).get())

    def close(self) -> None:
        """Stop the workers, abandoning tasks still under way."""
        self._pool.terminate()
        self._pool.join()
        self._jobs.clear()
