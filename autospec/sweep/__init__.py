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
* ``sweep.json`` holds each scenario's fingerprint (:func:`autospec.fingerprint.
  scenario_fingerprint`); a resume whose scenario differs is refused, naming the keys.
* Trial workers die with the driver, on ``SIGKILL`` too (:mod:`autospec.procs`), and every
  attempt holds its trial folder's lock (``.lock``, as :func:`autospec.run.run_scenario`
  does): an attempt that finds the folder locked waits :data:`TRIAL_LOCK_WAIT_S` and then
  fails (and is retried) with a message naming the holder.

Test hook. The environment variable ``AUTOSPEC_SWEEP_FAULT`` (:data:`FAULT_ENV`), read by the
driver when the sweep starts, injects faults: comma-separated ``MODE:TRIAL[@N[+N...]]`` where
``MODE`` is ``raise`` (the trial raises :class:`InjectedFault`) or ``exit`` (the process running
it exits at once with code :data:`FAULT_EXIT_CODE`, as if killed; with the ``serial`` backend
that is the driver itself), ``TRIAL`` is ``scenario/variant-seedN`` and ``@N`` limits it to
those attempt numbers (1-based; default: every attempt). Example:
``AUTOSPEC_SWEEP_FAULT="exit:tiny/autospec-seed0@1,raise:tiny/dirl-seed1"``.

The package: :mod:`~autospec.sweep.plan` (what to run), :mod:`~autospec.sweep.trial` (one
trial in a worker), :mod:`~autospec.sweep.backends` (where trials run),
:mod:`~autospec.sweep.state` (``sweep.json`` and its lock), :mod:`~autospec.sweep.summary`
(the tables) and :mod:`~autospec.sweep.driver` (:func:`run_sweep`).
"""

from __future__ import annotations

from autospec.sweep.backends import BACKENDS, available_cpus
from autospec.sweep.driver import run_sweep
from autospec.sweep.plan import (FAULT_ENV, FAULT_EXIT_CODE, VARIANTS, InjectedFault,
                                 ScenarioRef, SweepError, SweepExistsError, SweepLockedError,
                                 parse_faults, parse_seeds, parse_variants, resolve_scenario,
                                 trial_id)
from autospec.sweep.state import SweepOutcome, TrialRecord
from autospec.sweep.summary import (SUMMARY_COLUMNS, TRIAL_COLUMNS, iter_rows, summarize,
                                    summary_markdown)
from autospec.sweep.trial import TrialTask, execute_trial, finished_result

__all__ = [
    "VARIANTS", "BACKENDS", "FAULT_ENV", "FAULT_EXIT_CODE", "TRIAL_COLUMNS", "SUMMARY_COLUMNS",
    "SweepError", "SweepExistsError", "SweepLockedError", "InjectedFault",
    "ScenarioRef", "TrialTask", "TrialRecord", "SweepOutcome",
    "parse_seeds", "parse_variants", "parse_faults", "resolve_scenario", "execute_trial",
    "finished_result", "summarize", "summary_markdown", "available_cpus", "iter_rows",
    "trial_id", "run_sweep",
]
