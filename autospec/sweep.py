"""Sweeps: many runs (scenario x variant x seed) on one machine or on a Ray cluster.

A sweep runs the cross product of scenarios, *variants* and seeds, one **trial** per triple:

* ``autospec`` — :func:`autospec.run.run_scenario` with refinement;
* ``dirl`` — the same search with ``refine=False`` (plain DiRL);
* ``monolithic`` — the PPO baseline :func:`autospec.baseline.run_monolithic`.

Backends (``backend=``):

* ``local`` — a :class:`concurrent.futures.ProcessPoolExecutor` (``spawn`` context) with at most
  ``os.cpu_count()`` workers, each with one torch thread;
* ``ray`` — one Ray task (``num_cpus=1``) per trial, on an existing cluster (``address``, or the
  ``RAY_ADDRESS`` variable) or on a local one started here (``ray.init(num_cpus=workers)``). A
  multi-node cluster needs ``out_dir`` on a file system every node sees, and ``autospec``
  installed on every node. Ray is imported only for this backend;
* ``serial`` — one trial after another in this process (debugging, and the benchmark's
  baseline).

Trials never receive Python objects that do not pickle: each gets the scenario file's *text*
(read once by the driver, so editing the file mid-sweep changes no trial) and rebuilds the
:class:`~autospec.scenario.Scenario` inside the worker.

Folders. Every trial writes the ``run`` contract into ``OUT/<scenario>/<variant>-seed<N>/``
(``result.json`` etc., plus ``log.txt``, the trial's log). The sweep itself writes, after
every finished trial and atomically:

* ``OUT/sweep.json`` — the state: every trial's status, attempts and per-attempt history
  (errors with tracebacks), and one record per session;
* ``OUT/trials.csv`` — one row per trial (:data:`TRIAL_COLUMNS`);
* ``OUT/summary.csv`` and ``OUT/summary.md`` — mean ± std per scenario and variant of the
  success probability, env steps and wall time over the finished trials;

and at the end ``OUT/plots/<scenario>/`` (:func:`autospec.plots.compare_runs`).

Faults and resume.

* A trial whose code raises is recorded (error and traceback) and retried once
  (``retries=1``); after that it is ``failed`` and the sweep goes on with the others.
* A worker that dies (killed, out of memory, ``os._exit``) is recorded the same way. Ray tells
  which task lost its worker. A process pool does not: when it breaks, every trial in flight
  loses its result. If only one was in flight, the death is charged to it; if several were,
  none is charged and they are re-run one at a time ("isolation"), so a second death is pinned
  on the trial that caused it. The pool is rebuilt after every break.
* A trial whose folder holds a valid ``result.json`` (parsable, the contract's keys, the same
  scenario, seed and variant) is finished and is never run again. A retried trial resumes its
  run folder (learned edges are checkpointed, see :mod:`autospec.run`).
* ``resume=True`` (``--resume``) continues an interrupted sweep in the same ``OUT``: finished
  trials are kept as they are, the others run (each with a fresh retry), and a trial the last
  session left ``running`` (its driver was killed) gets that attempt recorded as
  ``interrupted``. Without ``resume`` an ``OUT`` that holds a sweep is refused
  (:class:`SweepExistsError`). A lock file (``OUT/.sweep.lock``, ``flock``) keeps two sweeps from
  writing the same ``OUT`` at once.

Test hook. The environment variable ``AUTOSPEC_SWEEP_FAULT`` (:data:`FAULT_ENV`), read by the
driver when the sweep starts, injects faults: comma-separated ``MODE:TRIAL[@N[+N...]]`` where
``MODE`` is ``raise`` (the trial raises :class:`InjectedFault`) or ``exit`` (the process running
it exits at once with code :data:`FAULT_EXIT_CODE`, as if killed; with the ``serial`` backend
that is the driver itself), ``TRIAL`` is ``scenario/variant-seedN`` and ``@N`` limits it to
those attempt numbers (1-based; default: every attempt). Example:
``AUTOSPEC_SWEEP_FAULT="exit:tiny/autospec-seed0@1,raise:tiny/dirl-seed1"``.
"""

from __future__ import annotations

import contextlib
import csv
import io
import os
import socket
import statistics
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Protocol, Self

from autospec.io import atomic_write_json, atomic_write_text, read_json

__all__ = [
    "VARIANTS", "BACKENDS", "FAULT_ENV", "FAULT_EXIT_CODE", "TRIAL_COLUMNS", "SUMMARY_COLUMNS",
    "SweepError", "SweepExistsError", "SweepLockedError", "InjectedFault",
    "ScenarioRef", "TrialTask", "TrialRecord", "SweepOutcome",
    "parse_seeds", "parse_variants", "parse_faults", "resolve_scenario", "execute_trial",
    "finished_result", "summarize", "summary_markdown", "available_cpus", "iter_rows",
    "trial_id", "run_sweep",
]

VARIANTS: tuple[str, ...] = ("autospec", "dirl", "monolithic")
"""Trial variants: AutoSpec (refinement on), DiRL (refinement off), the monolithic baseline."""

BACKENDS: tuple[str, ...] = ("local", "ray", "serial")
"""Where trials run: a local process pool, Ray tasks, or one by one in this process."""

FAULT_ENV = "AUTOSPEC_SWEEP_FAULT"
"""Environment variable of the fault-injection test hook (see the module docstring)."""

FAULT_EXIT_CODE = 17
"""Exit code of a process that an ``exit`` fault kills."""

STATE_FILE = "sweep.json"
LOCK_FILE = ".sweep.lock"
STATE_VERSION = 1

TRIAL_COLUMNS: tuple[str, ...] = (
    "scenario", "variant", "seed", "status", "attempts", "success_probability", "ci95_lo",
    "ci95_hi", "env_steps", "wall_time_s", "error", "run_dir")
"""Columns of ``trials.csv``."""

SUMMARY_COLUMNS: tuple[str, ...] = (
    "scenario", "variant", "trials", "done", "failed", "success_mean", "success_std",
    "env_steps_mean", "env_steps_std", "wall_time_s_mean", "wall_time_s_std")
"""Columns of ``summary.csv`` (``*_std``: sample standard deviation, empty below 2 trials)."""

_RESULT_KEYS = ("scenario", "seed", "success_probability", "success_ci95", "env_steps",
                "wall_time_s")


# ------------------------------------------------------------------------------------ errors
class SweepError(RuntimeError):
    """A sweep cannot start or go on (bad arguments, missing Ray, an unusable ``OUT``)."""


class SweepExistsError(SweepError):
    """``OUT`` already holds a sweep (or one of its trial folders) and ``resume`` is off."""


class SweepLockedError(SweepError):
    """Another sweep is writing to the same ``OUT`` right now."""


class InjectedFault(RuntimeError):
    """Raised inside a trial by a ``raise`` fault of :data:`FAULT_ENV` (tests only)."""


# ---------------------------------------------------------------------------------- parsing
def parse_seeds(text: str) -> list[int]:
    """Seeds from ``"0-4"``, ``"0,2,5"`` or mixes such as ``"0-2,7,10-11"``.

    Ranges are inclusive; seeds are non-negative; repeats are dropped (first one kept).

    :raises ValueError: on an empty or malformed item or a reversed range.
    """
    seeds: list[int] = []
    if not text.strip():
        raise ValueError("no seeds given (expected e.g. '0-4' or '0,2,5')")
    for item in text.split(","):
        item = item.strip()
        try:
            if "-" in item:
                lo_s, hi_s = item.split("-")
                lo, hi = int(lo_s), int(hi_s)
                if lo > hi:
                    raise ValueError(f"seed range {item!r} runs backwards")
                seeds.extend(range(lo, hi + 1))
            else:
                seeds.append(int(item))
        except ValueError as e:
            if "backwards" in str(e):
                raise
            raise ValueError(f"bad seed item {item!r} in {text!r}: expected N or N-M with "
                             f"non-negative integers (e.g. '0-4' or '0,2,5')") from None
    return list(dict.fromkeys(seeds))


def parse_variants(text: str | Sequence[str]) -> list[str]:
    """Variants from ``"autospec,dirl,monolithic"`` (or a list); repeats are dropped.

    :raises ValueError: on an unknown name.
    """
    items = [v.strip() for v in (text.split(",") if isinstance(text, str) else text)]
    items = [v for v in items if v]
    if not items:
        raise ValueError(f"no variants given; choose from {list(VARIANTS)}")
    unknown = [v for v in items if v not in VARIANTS]
    if unknown:
        raise ValueError(f"unknown variant(s) {unknown}; choose from {list(VARIANTS)}")
    return list(dict.fromkeys(items))


@dataclass(frozen=True)
class _Fault:
    mode: str
    attempts: frozenset[int] | None  # None: every attempt


def parse_faults(text: str) -> dict[str, _Fault]:
    """The :data:`FAULT_ENV` test hook: ``{trial_id: fault}`` (see the module docstring).

    :raises SweepError: on a malformed entry.
    """
    faults: dict[str, _Fault] = {}
    for item in (x.strip() for x in text.split(",")):
        if not item:
            continue
        mode, sep, rest = item.partition(":")
        trial, _, when = rest.partition("@")
        if not sep or mode not in ("raise", "exit") or not trial:
            raise SweepError(f"{FAULT_ENV}: bad entry {item!r}; expected MODE:TRIAL[@N] with "
                             f"MODE raise|exit, e.g. raise:tiny/autospec-seed0@1")
        attempts = None
        if when:
            try:
                attempts = frozenset(int(n) for n in when.split("+"))
            except ValueError:
                raise SweepError(f"{FAULT_ENV}: bad attempt list {when!r} in {item!r}; "
                                 f"expected N or N+M") from None
        faults[trial] = _Fault(mode, attempts)
    return faults


# -------------------------------------------------------------------------------- scenarios
@dataclass(frozen=True)
class ScenarioRef:
    """A scenario as a trial receives it: the file's text, rebuilt inside the worker."""

    name: str
    """``Scenario.name``: the folder ``OUT/<name>/``"""
    source: str
    """the file path (or ``<default scenario>``), for messages"""
    text: str
    """the TOML text"""
    default_name: str
    """the name used when the file has no ``name`` key"""

    def load(self, seed: int = 0) -> Any:
        """Parse into a :class:`~autospec.scenario.Scenario` (``seed``: the instance seed)."""
        from autospec.scenario import parse_scenario

        return parse_scenario(self.text, self.source, default_name=self.default_name, seed=seed)


def resolve_scenario(name_or_path: str) -> ScenarioRef:
    """Read a scenario (a file path, a shipped name, or ``default``) and check that it parses.

    :raises autospec.specs.SpecError: when it does not exist or does not parse.
    :raises SweepError: when its name cannot be a folder name.
    """
    from autospec.scenario import DEFAULT_SCENARIO, find_scenario, generated_scenario_text

    generated = generated_scenario_text(name_or_path)
    path = None if generated is not None else find_scenario(name_or_path)
    if generated is not None:
        ref = ScenarioRef("", name_or_path, generated, "generated")
    elif path is None:
        ref = ScenarioRef("", "<default scenario>", DEFAULT_SCENARIO, "demo_nine_rooms")
    else:
        path = path.resolve()
        ref = ScenarioRef("", str(path), path.read_text(), path.stem)
    name = ref.load(seed=0).name
    if not name or name in (".", "..") or "/" in name or "\\" in name or name == "plots":
        raise SweepError(f"{ref.source}: scenario name {name!r} cannot name a folder of the sweep")
    return ScenarioRef(name, ref.source, ref.text, ref.default_name)


def trial_id(scenario: str, variant: str, seed: int) -> str:
    """``scenario/variant-seedN``: the trial's name and its folder under ``OUT``."""
    return f"{scenario}/{variant}-seed{seed}"


# ------------------------------------------------------------------------------------ trials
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


def finished_result(run_dir: str | os.PathLike, scenario: str, variant: str,
                    seed: int) -> dict[str, Any] | None:
    """The trial's ``result.json`` if it is there and valid for this trial, else None.

    Valid: parsable JSON holding the contract's keys (``scenario``, ``seed``,
    ``success_probability``, ``success_ci95``, ``env_steps``, ``wall_time_s``) for the same
    scenario and seed, with ``refine`` / ``variant`` matching ``variant``.
    """
    path = Path(run_dir) / "result.json"
    try:
        result = read_json(path)
    except (OSError, ValueError):
        return None
    if not isinstance(result, dict) or any(k not in result for k in _RESULT_KEYS):
        return None
    if result["scenario"] != scenario or result["seed"] != seed:
        return None
    if variant == "monolithic":
        return result if result.get("variant") == "monolithic" else None
    if result.get("variant") not in (None, variant) or \
            result.get("refine") is not (variant == "autospec"):
        return None
    return result


def _result_summary(result: Mapping[str, Any]) -> dict[str, Any]:
    lo, hi = result["success_ci95"]
    return {"success_probability": float(result["success_probability"]),
            "success_ci95": [float(lo), float(hi)], "env_steps": int(result["env_steps"]),
            "wall_time_s": float(result["wall_time_s"])}


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _preload() -> None:
    """Import what trials run (torch, torchrl, the search): seconds, paid once per process."""
    import autospec.baseline
    import autospec.run  # noqa: F401


def _init_worker() -> None:
    """Process-pool initializer: one torch thread per worker (the pool supplies parallelism),
    and the imports done before the first trial arrives."""
    import logging

    import torch

    logging.getLogger("torchrl").setLevel(logging.WARNING)  # its INFO lines drown the progress
    torch.set_num_threads(1)
    with contextlib.suppress(RuntimeError):  # already set in this process
        torch.set_num_interop_threads(1)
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
        t0 = time.perf_counter()
        done = finished_result(run_dir, task.scenario.name, task.variant, task.seed)
        if done is not None:
            return {**base, "ok": True, "reused": True, "summary": _result_summary(done),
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
        if task.variant == "monolithic":
            from autospec.baseline import run_monolithic

            result = run_monolithic(scenario, seed=task.seed, out_dir=run_dir, resume=resume,
                                    log=log)
        else:
            from autospec.run import run_scenario

            result = run_scenario(scenario, seed=task.seed, refine=task.variant == "autospec",
                                  out_dir=run_dir, resume=resume, log=log).result
        return {**base, "ok": True, "reused": False, "summary": _result_summary(result),
                "trial_wall_s": time.perf_counter() - t0}
    except Exception as e:  # noqa: BLE001 - every error of a trial is data, not a crash
        return {**base, "ok": False, "error": f"{type(e).__name__}: {e}",
                "traceback": traceback.format_exc(), "trial_wall_s": time.perf_counter() - t0}


def _ray_execute_trial(task: TrialTask) -> dict[str, Any]:
    """:func:`execute_trial` with one torch thread (the body of a Ray task)."""
    import logging

    import torch

    logging.getLogger("torchrl").setLevel(logging.WARNING)
    torch.set_num_threads(1)
    return execute_trial(task)


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


@dataclass
class TrialRecord:
    """One trial's state in ``sweep.json`` (and its row in ``trials.csv``)."""

    scenario: str
    variant: str
    seed: int
    status: str = "pending"
    """pending | running | done | failed"""
    attempts: int = 0
    """attempts charged to this trial over all sessions (uncharged isolation re-runs excluded)"""
    reused: bool = False
    """finished in an earlier session (or before the sweep) and not run again"""
    success_probability: float | None = None
    success_ci95: list[float] | None = None
    env_steps: int | None = None
    wall_time_s: float | None = None
    """the run's own ``wall_time_s`` (result.json)"""
    trial_wall_s: float | None = None
    """seconds the worker spent on the last attempt (parse + run + writes)"""
    error: str = ""
    """the last attempt's error, if any"""
    history: list[dict[str, Any]] = field(default_factory=list)
    """one entry per attempt or event: outcome, error, traceback, worker, times"""

    @property
    def id(self) -> str:
        return trial_id(self.scenario, self.variant, self.seed)

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "scenario": self.scenario, "variant": self.variant,
                "seed": self.seed, "dir": self.id, "status": self.status,
                "attempts": self.attempts, "reused": self.reused,
                "success_probability": self.success_probability,
                "success_ci95": self.success_ci95, "env_steps": self.env_steps,
                "wall_time_s": self.wall_time_s, "trial_wall_s": self.trial_wall_s,
                "error": self.error, "history": self.history}

    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> TrialRecord:
        return TrialRecord(
            d["scenario"], d["variant"], int(d["seed"]), d.get("status", "pending"),
            int(d.get("attempts", 0)), bool(d.get("reused", False)),
            d.get("success_probability"), d.get("success_ci95"), d.get("env_steps"),
            d.get("wall_time_s"), d.get("trial_wall_s"), d.get("error", ""),
            list(d.get("history", [])))

    def set_result(self, summary: Mapping[str, Any]) -> None:
        self.success_probability = summary["success_probability"]
        self.success_ci95 = list(summary["success_ci95"])
        self.env_steps = summary["env_steps"]
        self.wall_time_s = summary["wall_time_s"]

    def row(self) -> dict[str, Any]:
        lo, hi = self.success_ci95 if self.success_ci95 else (None, None)
        return {"scenario": self.scenario, "variant": self.variant, "seed": self.seed,
                "status": self.status, "attempts": self.attempts,
                "success_probability": self.success_probability, "ci95_lo": lo, "ci95_hi": hi,
                "env_steps": self.env_steps, "wall_time_s": self.wall_time_s,
                "error": self.error, "run_dir": self.id}


# -------------------------------------------------------------------------------- summaries
def _mean_std(xs: list[float]) -> tuple[float | None, float | None]:
    if not xs:
        return None, None
    return statistics.fmean(xs), (statistics.stdev(xs) if len(xs) > 1 else None)


def summarize(records: Iterable[TrialRecord]) -> list[dict[str, Any]]:
    """Mean ± std per (scenario, variant) over the finished trials (order of first appearance)."""
    groups: dict[tuple[str, str], list[TrialRecord]] = {}
    for r in records:
        groups.setdefault((r.scenario, r.variant), []).append(r)
    rows = []
    for (scenario, variant), rs in groups.items():
        done = [r for r in rs if r.status == "done"]
        row: dict[str, Any] = {"scenario": scenario, "variant": variant, "trials": len(rs),
                               "done": len(done),
                               "failed": sum(r.status == "failed" for r in rs)}
        for key, attr in (("success", "success_probability"), ("env_steps", "env_steps"),
                          ("wall_time_s", "wall_time_s")):
            row[f"{key}_mean"], row[f"{key}_std"] = _mean_std(
                [float(getattr(r, attr)) for r in done])
        rows.append(row)
    return rows


def _csv(rows: Iterable[Mapping[str, Any]], columns: Sequence[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in columns})
    return buf.getvalue()


def _pm(mean: float | None, std: float | None, fmt: str) -> str:
    if mean is None:
        return "–"
    return format(mean, fmt) + ("" if std is None else f" ± {format(std, fmt)}")


def summary_markdown(rows: list[dict[str, Any]]) -> str:
    """The summary as a Markdown table (mean ± sample std over finished trials)."""
    lines = ["| scenario | variant | done | success | env steps | wall time (s) |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        failed = f", {r['failed']} failed" if r["failed"] else ""
        lines.append(
            f"| {r['scenario']} | {r['variant']} | {r['done']}/{r['trials']}{failed} | "
            f"{_pm(r['success_mean'], r['success_std'], '.3f')} | "
            f"{_pm(r['env_steps_mean'], r['env_steps_std'], ',.0f')} | "
            f"{_pm(r['wall_time_s_mean'], r['wall_time_s_std'], '.1f')} |")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------- backends
@dataclass
class _Completion:
    """How one submitted attempt ended, as a backend reports it."""

    key: str
    returned: dict[str, Any] | None = None
    """what :func:`execute_trial` returned (None: the worker died)"""
    error: str = ""
    """why the worker died"""
    ambiguous: bool = False
    """the death cannot be pinned on this trial (several were in flight in a broken pool)"""


class _Backend(Protocol):
    capacity: int
    """the most attempts in flight at once"""
    isolate_retries: bool
    """run the retry of a worker death alone (its deaths may take other trials with them)"""

    def submit(self, key: str, task: TrialTask) -> None: ...

    def wait(self) -> list[_Completion]: ...

    def in_flight(self) -> int: ...

    def close(self, abort: bool = False) -> None: ...


class _SerialBackend:
    """Runs each trial in this process when :meth:`wait` is called."""

    capacity = 1
    isolate_retries = False

    def __init__(self) -> None:
        self._queue: deque[tuple[str, TrialTask]] = deque()

    def submit(self, key: str, task: TrialTask) -> None:
        self._queue.append((key, task))

    def in_flight(self) -> int:
        return len(self._queue)

    def wait(self) -> list[_Completion]:
        key, task = self._queue.popleft()
        return [_Completion(key, execute_trial(task))]

    def close(self, abort: bool = False) -> None:
        self._queue.clear()


class _PoolBackend:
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
                                             initializer=_init_worker)
        return self._pool

    def submit(self, key: str, task: TrialTask) -> None:
        self._futures[self._executor().submit(execute_trial, task)] = key

    def in_flight(self) -> int:
        return len(self._futures)

    def wait(self) -> list[_Completion]:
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

    def _completion(self, future: Any, ambiguous: bool) -> _Completion:
        key = self._futures.pop(future)
        exc = future.exception()
        if exc is None:
            return _Completion(key, future.result())
        return _Completion(key, None, f"worker process died ({type(exc).__name__}: {exc})",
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


class _RayBackend:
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
        self._remote = ray.remote(_ray_execute_trial).options(
            num_cpus=1, max_retries=0, retry_exceptions=False)
        self._refs: dict[Any, str] = {}

    def submit(self, key: str, task: TrialTask) -> None:
        self._refs[self._remote.remote(task)] = key

    def in_flight(self) -> int:
        return len(self._refs)

    def wait(self) -> list[_Completion]:
        ray = self._ray
        ready, _ = ray.wait(list(self._refs), num_returns=1)
        out = []
        for ref in ready:
            key = self._refs.pop(ref)
            try:
                out.append(_Completion(key, ray.get(ref)))
            except ray.exceptions.RayError as e:
                first = str(e).strip().splitlines()[0] if str(e).strip() else ""
                out.append(_Completion(key, None, f"ray task failed ({type(e).__name__}: "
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


# ------------------------------------------------------------------------------------ state
class _Lock:
    """An exclusive ``flock`` on ``OUT/.sweep.lock`` (released when the process dies)."""

    def __init__(self, out: Path) -> None:
        self._path = out / LOCK_FILE
        self._f: Any = None

    def __enter__(self) -> Self:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: no lock
            return self
        self._f = open(self._path, "a+")
        try:
            fcntl.flock(self._f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._f.seek(0)
            holder = self._f.read().strip()
            self._f.close()
            raise SweepLockedError(f"another sweep is writing to {self._path.parent} "
                                   f"({holder or 'unknown process'}); wait for it or use "
                                   f"another --out") from None
        self._f.seek(0)
        self._f.truncate()
        self._f.write(f"pid {os.getpid()} on {socket.gethostname()}\n")
        self._f.flush()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._f is not None:
            self._f.close()


@dataclass
class SweepOutcome:
    """What :func:`run_sweep` returns."""

    out_dir: Path
    trials: list[TrialRecord]
    """every trial of ``OUT`` (this plan's, and those of earlier sessions)"""
    summary: list[dict[str, Any]]
    """:func:`summarize` of ``trials``"""
    plots: dict[str, list[Path]]
    """``{scenario: [png, ...]}``"""
    warnings: list[str]

    @property
    def ok(self) -> bool:
        """Every trial is done."""
        return all(t.status == "done" for t in self.trials)

    @property
    def failed(self) -> list[TrialRecord]:
        return [t for t in self.trials if t.status == "failed"]


class _State:
    """The sweep's state on disk: ``sweep.json`` plus the CSV / Markdown aggregates."""

    def __init__(self, out: Path, data: dict[str, Any], records: dict[str, TrialRecord]) -> None:
        self.out = out
        self.data = data
        self.records = records

    @property
    def session(self) -> dict[str, Any]:
        return self.data["sessions"][-1]

    def save(self) -> None:
        self.data["updated"] = _now()
        self.data["trials"] = [r.to_dict() for r in self.records.values()]
        atomic_write_json(self.out / STATE_FILE, self.data)
        recs = list(self.records.values())
        atomic_write_text(self.out / "trials.csv", _csv([r.row() for r in recs], TRIAL_COLUMNS))
        rows = summarize(recs)
        atomic_write_text(self.out / "summary.csv", _csv(rows, SUMMARY_COLUMNS))
        atomic_write_text(self.out / "summary.md", summary_markdown(rows))


def _open_state(out: Path, refs: Sequence[ScenarioRef], variants: Sequence[str],
                seeds: Sequence[int], resume: bool, session: dict[str, Any],
                log: Callable[[str], None]) -> _State:
    planned = [TrialRecord(ref.name, v, s) for ref in refs for v in variants for s in seeds]
    state_path = out / STATE_FILE
    if not resume:
        if state_path.exists():
            raise SweepExistsError(f"{out} already holds a sweep ({STATE_FILE}); pass --resume "
                                   f"to continue it or choose another --out")
        taken = [r.id for r in planned if (out / r.id).is_dir() and any((out / r.id).iterdir())]
        if taken:
            raise SweepExistsError(f"{out} already holds trial folder(s) {taken[:3]}"
                                   f"{' ...' if len(taken) > 3 else ''}; pass --resume to keep "
                                   f"finished ones and run the rest, or choose another --out")
    records: dict[str, TrialRecord] = {}
    data: dict[str, Any] = {"version": STATE_VERSION, "created": _now(), "sessions": [],
                            "warnings": []}
    if resume and state_path.exists():
        try:
            old = read_json(state_path)
            if not isinstance(old, dict) or old.get("version") != STATE_VERSION:
                raise ValueError(f"unknown state version {old.get('version')!r}")
            for d in old.get("trials", []):
                rec = TrialRecord.from_dict(d)
                records[rec.id] = rec
            data.update({k: old[k] for k in ("created", "sessions", "warnings") if k in old})
        except (ValueError, KeyError, TypeError) as e:
            raise SweepError(f"{state_path} cannot be read as a sweep state ({e}); move it "
                             f"away to start the sweep afresh (finished trials are kept)") from None
    for rec in planned:
        records.setdefault(rec.id, rec)
    data["sessions"].append(session)
    state = _State(out, data, records)
    # Reconcile with the run folders: result.json is the truth about what has finished.
    for rec in records.values():
        done = finished_result(out / rec.id, rec.scenario, rec.variant, rec.seed)
        if done is not None:
            if rec.status != "done":
                rec.history.append({"outcome": "found_finished", "time": _now()})
            rec.status, rec.reused, rec.error = "done", True, ""
            rec.set_result(_result_summary(done))
            continue
        if rec.status == "running":
            rec.attempts += 1
            rec.error = "interrupted: the sweep stopped while this attempt ran"
            rec.history.append({"attempt": rec.attempts, "outcome": "interrupted",
                                "error": rec.error, "time": _now()})
            log(f"{rec.id}: its last attempt was interrupted; running it again")
        elif rec.status == "done":  # its result.json went missing or became invalid
            rec.history.append({"outcome": "result_missing", "time": _now()})
            log(f"{rec.id}: marked done but has no valid result.json; running it again")
        rec.status = "pending"
    return state


# -------------------------------------------------------------------------------- the sweep
def run_sweep(scenarios: Sequence[str], *, seeds: Sequence[int] | str = (0,),
              variants: Sequence[str] | str = ("autospec",), backend: str = "local",
              address: str | None = None, workers: int | None = None,
              out_dir: str | os.PathLike = "runs/sweep", resume: bool = False,
              retries: int = 1, plots: bool = True, search_workers: int = 1,
              log: Callable[[str], None] = print) -> SweepOutcome:
    """Run every (scenario, variant, seed) trial; write the trials' folders and the aggregates.

    :param scenarios: scenario file paths, shipped names, or ``default``.
    :param seeds: seeds, or their text form (``"0-4"``, ``"0,2,5"``; :func:`parse_seeds`).
    :param variants: of :data:`VARIANTS`, or their comma-separated text form.
    :param backend: ``local`` (process pool), ``ray`` or ``serial`` (:data:`BACKENDS`).
    :param address: the Ray cluster to connect to (``ray`` only; default ``RAY_ADDRESS`` or a
        new local cluster).
    :param workers: parallel trials: ``local`` — at most the CPU count (default: all CPUs);
        ``ray`` — CPUs of a local cluster started here, or the most tasks in flight on an
        existing one (default: its CPU count).
    :param out_dir: ``OUT``; trials go into ``OUT/<scenario>/<variant>-seed<N>/``.
    :param resume: continue the sweep already in ``OUT`` (see the module docstring).
    :param retries: extra attempts a failing trial gets in this session.
    :param plots: write ``OUT/plots/<scenario>/`` with :func:`autospec.plots.compare_runs`.
    :param search_workers: processes each trial's search learns edges in (see
        ``autospec/pool.py``; the result does not depend on it).
    :param log: progress messages.
    :raises SweepError: bad arguments, Ray missing, ``OUT`` taken or locked.
    :raises autospec.specs.SpecError: a scenario that does not exist or does not parse.
    """
    if search_workers < 1:
        raise SweepError(f"search_workers must be >= 1, got {search_workers}")
    seed_list = parse_seeds(seeds) if isinstance(seeds, str) else list(dict.fromkeys(seeds))
    variant_list = parse_variants(variants)
    if not seed_list:
        raise SweepError("no seeds given")
    if any(not isinstance(s, int) or isinstance(s, bool) or s < 0 for s in seed_list):
        raise SweepError(f"seeds must be non-negative integers, got {seed_list}")
    if backend not in BACKENDS:
        raise SweepError(f"unknown backend {backend!r}; choose from {list(BACKENDS)}")
    if workers is not None and workers < 1:
        raise SweepError(f"workers must be at least 1, got {workers}")
    if retries < 0:
        raise SweepError(f"retries must be >= 0, got {retries}")
    if address and backend != "ray":
        raise SweepError("--address is for the ray backend only")
    if not scenarios:
        raise SweepError("no scenarios given")
    refs = [resolve_scenario(s) for s in scenarios]
    names = [r.name for r in refs]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise SweepError(f"several scenarios are named {dupes}; their trials would share "
                         f"folders (give each file its own name = \"...\")")
    by_name = {r.name: r for r in refs}
    faults = parse_faults(os.environ.get(FAULT_ENV, ""))

    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    with _Lock(out):
        session = {"started": _now(), "ended": None, "backend": backend, "address": address,
                   "workers": workers, "resume": resume, "retries": retries,
                   "seeds": seed_list, "variants": variant_list,
                   "scenarios": [{"name": r.name, "source": r.source} for r in refs],
                   "stopped": None}
        state = _open_state(out, refs, variant_list, seed_list, resume, session, log)
        todo = [r for r in state.records.values()
                if r.status == "pending" and r.scenario in by_name
                and r.variant in variant_list and r.seed in seed_list]
        reused = sum(1 for r in state.records.values() if r.status == "done")
        state.save()
        log(f"sweep into {out}: {len(todo)} trial(s) to run"
            f"{f', {reused} finished already' if reused else ''} ({backend} backend)")
        if todo:
            _schedule(state, todo, by_name, faults, backend, address, workers, retries, log,
                      search_workers)
        session["ended"] = _now()
        plot_paths: dict[str, list[Path]] = {}
        if plots:
            plot_paths = _plots(state, log)
        state.save()
    recs = list(state.records.values())
    return SweepOutcome(out, recs, summarize(recs), plot_paths, list(state.data["warnings"]))


def _make_backend(backend: str, address: str | None, workers: int | None, n_todo: int,
                  log: Callable[[str], None]) -> _Backend:
    if backend == "serial":
        return _SerialBackend()
    if backend == "ray":
        return _RayBackend(address or os.environ.get("RAY_ADDRESS") or None, workers, log)
    cpus = available_cpus()
    if workers is not None and workers > cpus:
        log(f"local backend: {workers} workers asked for, {cpus} CPUs here; using {cpus}")
    return _PoolBackend(max(1, min(workers or cpus, cpus, n_todo)))


def _schedule(state: _State, todo: list[TrialRecord], refs: Mapping[str, ScenarioRef],
              faults: Mapping[str, _Fault], backend_name: str, address: str | None,
              workers: int | None, retries: int, log: Callable[[str], None],
              search_workers: int = 1) -> None:
    """Submit, collect, retry; save the state after every finished attempt."""
    queue: deque[TrialRecord] = deque(todo)
    isolate: deque[TrialRecord] = deque()  # run alone: suspects of a broken process pool
    charged: dict[str, int] = {r.id: 0 for r in todo}  # attempts charged in this session
    running: dict[str, tuple[TrialRecord, bool, str]] = {}  # id -> (record, isolated, start)
    total = len(todo)
    finished = 0
    backend = _make_backend(backend_name, address, workers, len(todo), log)
    state.session["capacity"] = backend.capacity
    if backend_name != "serial":
        log(f"{backend_name} backend: up to {backend.capacity} trial(s) at once")

    def submit(rec: TrialRecord, isolated: bool) -> None:
        attempt = rec.attempts + 1
        fault = faults.get(rec.id)
        mode = fault.mode if fault and (fault.attempts is None or attempt in fault.attempts) \
            else None
        task = TrialTask(refs[rec.scenario], rec.variant, rec.seed, str(state.out / rec.id),
                         attempt, mode, search_workers)
        rec.status = "running"
        running[rec.id] = (rec, isolated, _now())
        backend.submit(rec.id, task)

    def charge(rec: TrialRecord, error: str, entry: dict[str, Any]) -> bool:
        """Record a failed attempt; True when the trial gets another one."""
        rec.attempts += 1
        charged[rec.id] += 1
        rec.error = error
        rec.history.append({"attempt": rec.attempts, **entry})
        again = charged[rec.id] <= retries
        rec.status = "pending" if again else "failed"
        return again

    stopped = False
    try:
        while queue or isolate or running:
            alone = any(iso for _, iso, _ in running.values())
            while not alone and (isolate or queue):
                if isolate:
                    if running:
                        break  # let the others drain, then run the suspect alone
                    submit(isolate.popleft(), True)
                    alone = True
                elif len(running) < backend.capacity:
                    submit(queue.popleft(), False)
                else:
                    break
            state.save()
            for c in backend.wait():
                rec, _, started = running.pop(c.key)
                entry = {"started": started, "ended": _now()}
                ret = c.returned
                if ret is not None and ret["ok"]:
                    rec.attempts += 1  # "reused": a lost attempt had finished the run
                    rec.status, rec.reused, rec.error = "done", bool(ret["reused"]), ""
                    rec.set_result(ret["summary"])
                    rec.trial_wall_s = ret["trial_wall_s"]
                    rec.history.append({"attempt": rec.attempts,
                                        "outcome": "reused" if ret["reused"] else "done",
                                        "worker": ret["worker"], **entry})
                    finished += 1
                    log(f"[{finished}/{total}] {rec.id}: done, success "
                        f"{rec.success_probability:.3f}, {rec.env_steps:,} env steps, "
                        f"{rec.trial_wall_s:.1f} s")
                elif ret is not None:
                    again = charge(rec, ret["error"], {
                        "outcome": "error", "error": ret["error"],
                        "traceback": ret.get("traceback", ""), "worker": ret["worker"],
                        "trial_wall_s": ret["trial_wall_s"], **entry})
                    if again:
                        queue.append(rec)
                    else:
                        finished += 1
                    log(f"[{finished}/{total}] {rec.id}: attempt {rec.attempts} failed: "
                        f"{ret['error']}{'; retrying' if again else '; giving up'}")
                elif c.ambiguous:
                    rec.status = "pending"
                    rec.history.append({"attempt": None, "outcome": "worker_died_unattributed",
                                        "error": c.error, **entry})
                    isolate.append(rec)
                    log(f"{rec.id}: lost with its process pool ({c.error}); it will run alone")
                else:
                    again = charge(rec, c.error, {"outcome": "worker_died", "error": c.error,
                                                  **entry})
                    if again:  # a pool death's retry also runs alone
                        (isolate if backend.isolate_retries else queue).append(rec)
                    else:
                        finished += 1
                    log(f"[{finished}/{total}] {rec.id}: attempt {rec.attempts}: {c.error}"
                        f"{'; retrying' if again else '; giving up'}")
                state.save()
    except BaseException as e:
        stopped = True
        for rec, _, _ in running.values():  # the driver stops the attempt: not charged
            rec.status = "pending"
            rec.history.append({"attempt": None, "outcome": "stopped",
                                "error": f"the sweep stopped ({type(e).__name__})",
                                "time": _now()})
        state.session["stopped"] = f"{type(e).__name__}: {e}"[:300]
        state.save()
        raise
    finally:
        backend.close(abort=stopped)


def _plots(state: _State, log: Callable[[str], None]) -> dict[str, list[Path]]:
    """``compare_runs`` per scenario over its finished trials; a failure is a warning."""
    by_scenario: dict[str, list[Path]] = {}
    for rec in state.records.values():
        if rec.status == "done" and (state.out / rec.id / "result.json").exists():
            by_scenario.setdefault(rec.scenario, []).append(state.out / rec.id)
    paths: dict[str, list[Path]] = {}
    for scenario, dirs in by_scenario.items():
        try:
            from autospec.plots import compare_runs

            paths[scenario] = compare_runs(dirs, state.out / "plots" / scenario)
        except Exception as e:  # noqa: BLE001 - a figure never costs the sweep its results
            msg = f"plots for {scenario} failed: {type(e).__name__}: {e}"
            state.data["warnings"].append(msg)
            log(f"warning: {msg}")
    state.data["plots"] = {k: [str(p.relative_to(state.out)) for p in v]
                           for k, v in paths.items()}
    return paths


def iter_rows(out_dir: str | os.PathLike) -> Iterator[dict[str, str]]:
    """The rows of ``OUT/trials.csv`` (strings, as :mod:`csv` reads them)."""
    with open(Path(out_dir) / "trials.csv", newline="") as f:
        yield from csv.DictReader(f)
