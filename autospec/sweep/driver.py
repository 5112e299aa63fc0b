"""The sweep itself: :func:`run_sweep` checks the plan, opens the state and schedules the
trials (submit, collect, retry, isolate suspects of a broken pool), then draws the plots."""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from autospec.sweep.backends import BACKENDS, make_backend
from autospec.sweep.plan import (FAULT_ENV, Fault, ScenarioRef, SweepError, parse_faults,
                                 parse_seeds, parse_variants, resolve_scenario)
from autospec.sweep.state import (SweepOutcome, SweepState, TrialRecord, check_fingerprints,
                                  now, open_state, sweep_lock)
from autospec.sweep.summary import summarize
from autospec.sweep.trial import TrialTask

__all__ = ["run_sweep"]


def run_sweep(scenarios: Sequence[str], *, seeds: Sequence[int] | str = (0,),
              variants: Sequence[str] | str = ("autospec",), backend: str = "local",
              address: str | None = None, workers: int | None = None,
              out_dir: str | os.PathLike = "runs/sweep", resume: bool = False,
              retries: int = 1, plots: bool = True, search_workers: int = 1,
              logger: str = "csv", learner: str | None = None,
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
    :param logger: each trial's experiment tracker: ``csv``, ``wandb`` (one run per trial, group
        = the name of ``OUT``) or ``none`` (:mod:`autospec.tracking`).
    :param learner: the edge learner of every trial (``"ppo"``, ``"sac"``), overriding the
        files' ``[train] learner``.
    :param log: progress messages.
    :raises SweepError: bad arguments, Ray missing, ``OUT`` taken or locked.
    :raises autospec.specs.SpecError: a scenario that does not exist or does not parse.
    """
    if search_workers < 1:
        raise SweepError(f"search_workers must be >= 1, got {search_workers}")
    from autospec.tracking import LOGGERS

    if logger not in LOGGERS:
        raise SweepError(f"unknown logger {logger!r}; choose from {list(LOGGERS)}")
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
    refs = [resolve_scenario(s, learner) for s in scenarios]
    names = [r.name for r in refs]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise SweepError(f"several scenarios are named {dupes}; their trials would share "
                         f"folders (give each file its own name = \"...\")")
    by_name = {r.name: r for r in refs}
    faults = parse_faults(os.environ.get(FAULT_ENV, ""))

    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    with sweep_lock(out):
        session = {"started": now(), "ended": None, "backend": backend, "address": address,
                   "workers": workers, "resume": resume, "retries": retries,
                   "seeds": seed_list, "variants": variant_list,
                   "scenarios": [{"name": r.name, "source": r.source} for r in refs],
                   "stopped": None}
        state = open_state(out, refs, variant_list, seed_list, resume, session, log)
        check_fingerprints(state, refs)
        todo = [r for r in state.records.values()
                if r.status == "pending" and r.scenario in by_name
                and r.variant in variant_list and r.seed in seed_list]
        reused = sum(1 for r in state.records.values() if r.status == "done")
        state.save()
        log(f"sweep into {out}: {len(todo)} trial(s) to run"
            f"{f', {reused} finished already' if reused else ''} ({backend} backend)")
        if todo:
            _schedule(state, todo, by_name, faults, backend, address, workers, retries, log,
                      search_workers, logger)
        session["ended"] = now()
        plot_paths: dict[str, list[Path]] = {}
        if plots:
            plot_paths = _plots(state, log)
        state.save()
    recs = list(state.records.values())
    return SweepOutcome(out, recs, summarize(recs), plot_paths, list(state.data["warnings"]))


def _schedule(state: SweepState, todo: list[TrialRecord], refs: Mapping[str, ScenarioRef],
              faults: Mapping[str, Fault], backend_name: str, address: str | None,
              workers: int | None, retries: int, log: Callable[[str], None],
              search_workers: int = 1, logger: str = "csv") -> None:
    """Submit, collect, retry; save the state after every finished attempt."""
    from autospec.progress import SweepProgress

    bar = SweepProgress(len(todo), log=log)
    log = bar.write
    queue: deque[TrialRecord] = deque(todo)
    isolate: deque[TrialRecord] = deque()  # run alone: suspects of a broken process pool
    charged: dict[str, int] = {r.id: 0 for r in todo}  # attempts charged in this session
    running: dict[str, tuple[TrialRecord, bool, str]] = {}  # id -> (record, isolated, start)
    total = len(todo)
    finished = 0
    backend = make_backend(backend_name, address, workers, len(todo), log)
    state.session["capacity"] = backend.capacity
    if backend_name != "serial":
        log(f"{backend_name} backend: up to {backend.capacity} trial(s) at once")

    def submit(rec: TrialRecord, isolated: bool) -> None:
        attempt = rec.attempts + 1
        fault = faults.get(rec.id)
        mode = fault.mode if fault and (fault.attempts is None or attempt in fault.attempts) \
            else None
        task = TrialTask(refs[rec.scenario], rec.variant, rec.seed, str(state.out / rec.id),
                         attempt, mode, search_workers, logger)
        rec.status = "running"
        running[rec.id] = (rec, isolated, now())
        backend.submit(rec.id, task)
        bar.update(running=len(running), trial=rec.id)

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
                entry = {"started": started, "ended": now()}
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
                bar.update(running=len(running), trial=rec.id, done=rec.status == "done",
                           failed=rec.status == "failed")
                state.save()
    except BaseException as e:
        stopped = True
        for rec, _, _ in running.values():  # the driver stops the attempt: not charged
            rec.status = "pending"
            rec.history.append({"attempt": None, "outcome": "stopped",
                                "error": f"the sweep stopped ({type(e).__name__})",
                                "time": now()})
        state.session["stopped"] = f"{type(e).__name__}: {e}"[:300]
        state.save()
        raise
    finally:
        backend.close(abort=stopped)
        bar.close()


def _plots(state: SweepState, log: Callable[[str], None]) -> dict[str, list[Path]]:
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
