"""One trial, as a worker runs it: the task, the folder lock, the run, the returned record."""

from __future__ import annotations

import contextlib
import os
import socket
import time
import traceback
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from autospec.io import LockedError, exclusive_lock
from autospec.result import ResultError, RunResult
from autospec.procs import init_worker, quiet_single_thread
from autospec.sweep.plan import FAULT_ENV, FAULT_EXIT_CODE, InjectedFault, ScenarioRef

__all__ = ["TrialTask", "TRIAL_LOCK_WAIT_S", "execute_trial", "finished_result",
           "result_summary", "init_trial_worker", "ray_execute_trial"]

TRIAL_LOCK_WAIT_S = 10.0
"""seconds an attempt waits for its trial folder's lock (a dying attempt lets go at once)"""

@dataclass(frozen=True)
class TrialTask:
    """Everything a worker needs to run one trial (plain, picklable values only)."""

    scenario: ScenarioRef
    variant: str
    seed: int
    run_dir: str
    """absolute path of the trial's run folder"""
    attempt: int
    """1-based number of this attempt (counting the trial's earlier sessions)"""
    fault: str | None = None
    """``raise`` / ``exit`` from the :data:`FAULT_ENV` hook, else None"""
    search_workers: int = 1
    """processes the trial's search learns edges in (``[search] workers``; same result)"""
    logger: str = "csv"
    """the trial's experiment tracker (:data:`autospec.tracking.LOGGERS`; W&B group: the
    sweep folder's name)"""


def finished_result(run_dir: str | os.PathLike, scenario: str, variant: str,
                    seed: int) -> RunResult | None:
    """The trial's ``result.json`` if it is there and valid for this trial, else None.

    Valid: a :class:`~autospec.result.RunResult` for the same scenario and seed, with
    ``refine`` / ``variant`` matching ``variant``.
    """
    try:
        result = RunResult.load(Path(run_dir) / "result.json")
    except (OSError, ResultError):
        return None
    if result.scenario != scenario or result.seed != seed:
        return None
    if variant == "monolithic":
        return result if result.variant == "monolithic" else None
    if result.variant not in (None, variant) or result.refine is not (variant == "autospec"):
        return None
    return result


def result_summary(result: RunResult) -> dict[str, Any]:
    """What the sweep's state keeps of a trial's result."""
    lo, hi = result.success_ci95
    return {"success_probability": result.success_probability,
            "success_ci95": [lo, hi], "env_steps": result.env_steps,
            "wall_time_s": result.wall_time_s}


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _preload() -> None:
    """Import what trials run (torch, torchrl, the search): seconds, paid once per process."""
    import autospec.baseline
    import autospec.run  # noqa: F401


def init_trial_worker(parent: tuple[int, bool]) -> None:
    """Process-pool initializer: :func:`autospec.procs.init_worker` (die with the driver, one
    torch thread), and the imports done before the first trial arrives."""
    init_worker(parent)
    with contextlib.suppress(Exception):  # a broken install is reported by the trial itself
        _preload()


def execute_trial(task: TrialTask) -> dict[str, Any]:
    """Run one trial (in a worker); never raises for an error of the trial itself.

    Returns ``{"ok": True, "reused": bool, "summary": {...}, "trial_wall_s", "worker"}`` or
    ``{"ok": False, "error": "Type: message", "traceback": str, "trial_wall_s", "worker"}``.
    A valid ``result.json`` already in the folder is returned as it is (``reused``).
    ``trial_wall_s`` leaves out importing the framework (once per worker process).
    """
    t0 = time.perf_counter()
    run_dir = Path(task.run_dir)
    base = {"worker": _worker_name()}
    try:
        _preload()
        from autospec.run import LOCK_FILE as RUN_LOCK

        t0 = time.perf_counter()
        with exclusive_lock(run_dir / RUN_LOCK, f"trial folder {run_dir}",
                            wait_s=TRIAL_LOCK_WAIT_S):
            return _execute_locked(task, run_dir, base, t0)
    except Exception as e:  # noqa: BLE001 - every error of a trial is data, not a crash
        if isinstance(e, LockedError):
            e = LockedError(f"{e}: another attempt is still writing it", e.holder)
        return {**base, "ok": False, "error": f"{type(e).__name__}: {e}",
                "traceback": traceback.format_exc(), "trial_wall_s": time.perf_counter() - t0}


def _execute_locked(task: TrialTask, run_dir: Path, base: dict[str, Any],
                    t0: float) -> dict[str, Any]:
    """:func:`execute_trial`'s work, with the trial folder locked."""
    done = finished_result(run_dir, task.scenario.name, task.variant, task.seed)
    if done is not None:
        return {**base, "ok": True, "reused": True, "summary": result_summary(done),
                "trial_wall_s": time.perf_counter() - t0}
    if task.fault == "exit":
        os._exit(FAULT_EXIT_CODE)
    if task.fault == "raise":
        raise InjectedFault(f"injected fault ({FAULT_ENV}) in attempt {task.attempt}")
    scenario = task.scenario.load(seed=task.seed)
    if task.search_workers > 1:
        scenario = replace(scenario, search=replace(scenario.search,
                                                    workers=task.search_workers))
    resume = (run_dir / "run.json").exists()
    run_dir.mkdir(parents=True, exist_ok=True)
    log_file = run_dir / "log.txt"

    def log(message: str) -> None:
        with open(log_file, "a") as f:
            f.write(message.rstrip("\n") + "\n")

    log(f"== attempt {task.attempt} on {base['worker']}"
        f"{' (resuming this folder)' if resume else ''} ==")
    from autospec.tracking import run_tracker

    tracker = run_tracker(task.logger, run_dir, scenario, task.variant, task.seed,
                          group=run_dir.parents[1].name)  # OUT/<scenario>/<variant>-seed<N>
    try:
        if task.variant == "monolithic":
            from autospec.baseline import run_monolithic

            result = RunResult.from_json(run_monolithic(scenario, seed=task.seed,
                                                        out_dir=run_dir, resume=resume,
                                                        log=log, metrics=tracker.scalar))
        else:
            from autospec.run import run_scenario

            outcome = run_scenario(scenario, seed=task.seed, refine=task.variant == "autospec",
                                   out_dir=run_dir, resume=resume, log=log,
                                   metrics=tracker.scalar, events=tracker.event)
            result = outcome.result
            if tracker.kind == "wandb":
                from autospec.plots import run_figures

                tracker.images(run_figures(outcome, scenario), result.env_steps)
    finally:
        tracker.close()
    return {**base, "ok": True, "reused": False, "summary": result_summary(result),
            "trial_wall_s": time.perf_counter() - t0}


def ray_execute_trial(task: TrialTask) -> dict[str, Any]:
    """:func:`execute_trial` with one torch thread (the body of a Ray task)."""
    quiet_single_thread()
    return execute_trial(task)
