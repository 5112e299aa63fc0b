"""One AutoSpec (or DiRL) run of a scenario: search, compose, evaluate, check, report.

Everything lands in one folder ``DIR``:

* ``run.json`` — what this run is, with its fingerprint (:mod:`autospec.fingerprint`): a
  resume with a different fingerprint is refused (:class:`RunMismatchError`);
* ``state.json`` — the run's totals over all its sessions (wall time, env steps, reload
  re-evaluations), updated after every edge;
* ``result.json`` — the run's :class:`~autospec.result.RunResult` (``wall_time_s`` and
  ``env_steps`` cumulative over resumes; a reloaded edge counts what it cost when it was
  learned, its re-evaluation goes to ``reload_eval_steps``);
* ``graph_original.json`` / ``graph_refined.json`` — the abstract graphs;
* ``curves.json`` — per-edge training curves and the run's progress (env steps vs estimate);
* ``edges/<key>/`` — one learned edge policy each (the checkpoint ``--resume`` continues from);
* pictures (``*.png``) and logger output.

Writes are atomic, so a run killed at any moment leaves every file either old or new. A
refused run writes nothing; run.json is written only once the set-up (world, graph, learner,
search) has succeeded, so a run that fails there needs no ``--resume`` next time. While a
run works in ``DIR`` it holds ``DIR/.lock`` (:func:`autospec.io.exclusive_lock`): a second
process is refused (:class:`RunLockedError`).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any, Callable

import torch

from autospec.composed import ComposedResult, evaluate_composed
from autospec.fingerprint import fingerprint_diff, run_fingerprint
from autospec.io import LockedError, atomic_write_json, exclusive_lock, read_json
from autospec.outcome import RunOutcome
from autospec.progress import SearchProgress
from autospec.result import ResultError, RunResult
from autospec.scenario import Scenario
from autospec.search import EdgeRecord, RefinementAttempt, Search, path_estimate
from autospec.tracking import edge_metrics
from autospec.trainers.protocol import EdgeLearner

__all__ = ["RunOutcome", "run_scenario", "check_run_folder", "RunExistsError",
           "RunMismatchError", "RunLockedError", "LOCK_FILE", "STATE_FILE"]

LOCK_FILE = ".lock"
STATE_FILE = "state.json"


class RunExistsError(RuntimeError):
    """The output folder holds an earlier run and ``resume`` was not asked for."""


class RunMismatchError(RunExistsError):
    """``resume`` of a folder whose run has another fingerprint (scenario, config, version)."""


class RunLockedError(RunExistsError):
    """Another process is writing a run into the same folder right now."""


def _soundness(search: Search, composed: ComposedResult | None) -> dict[str, Any]:
    """Every soundness check of the run: per accepted refinement, the inclusions derived from
    the graphs before and after it and trajectories built to satisfy its changed paths; the
    containments each record lists; and the final trajectories that satisfy the refined path,
    re-judged by the original specification. ``status`` is ``"proved"``, ``"sampled, no
    counterexample"`` or ``"violated"``."""
    from autospec.refine.soundness import refinement_soundness

    accepted = [(a.graph, a.raw) for a in search.refinements
                if a.accepted and a.raw is not None and a.graph is not None]
    report = refinement_soundness(search.original, accepted, state_dim=search.world.state_dim,
                                  seed=search.seed)
    checked = composed.path_satisfied if composed else 0
    violations = composed.soundness_violations if composed else 0
    status = "violated" if violations else report["status"]
    return {"status": status, "ok": bool(report["ok"]) and violations == 0,
            "checked_trajectories": checked, "violations": violations, **{
                k: v for k, v in report.items() if k not in ("status", "ok")}}


def _run_info(scenario: Scenario, config: Any, seed: int) -> dict[str, Any]:
    return {"scenario": scenario.name, "seed": seed, "refine": config.refine,
            "source": scenario.source, "formula": scenario.formula,
            "search": config.to_dict(), "train": scenario.train.to_dict(),
            "fingerprint": run_fingerprint(scenario, config, seed)}


def check_run_folder(scenario: Scenario, out_dir: str | Path, *, seed: int = 0,
                     refine: bool | None = None, resume: bool = False) -> None:
    """Refuse, before anything is written, a run that :func:`run_scenario` would refuse.

    :raises RunExistsError: ``out_dir`` holds a run and ``resume`` is off.
    :raises RunMismatchError: ``resume`` of a run with another fingerprint; the message names
        every key that differs (``search.edge_budget: 2000 -> 8000``).
    """
    config = _config(scenario, refine)
    _check(Path(out_dir), _run_info(scenario, config, seed), resume)


def _config(scenario: Scenario, refine: bool | None) -> Any:
    return scenario.search if refine is None else dataclasses.replace(scenario.search,
                                                                      refine=refine)


def _check(out: Path, run_info: dict[str, Any], resume: bool) -> None:
    path = out / "run.json"
    if not path.exists():
        return
    if not resume:
        raise RunExistsError(f"{out} already holds a run; pass --resume to continue it or choose "
                             f"another --out")
    try:
        before = read_json(path)
        if not isinstance(before, dict):
            raise ValueError("not a JSON object")
    except (OSError, ValueError) as e:
        raise RunMismatchError(f"{path} cannot be read ({type(e).__name__}: {e}); move the "
                               f"folder away to start afresh") from None
    if "fingerprint" in before:
        diff = fingerprint_diff(before["fingerprint"], run_info["fingerprint"])
    else:  # a run.json from before fingerprints
        diff = [f"{k}: {before.get(k)!r} -> {run_info[k]!r}" for k in ("scenario", "seed", "refine")
                if before.get(k) != run_info[k]]
    if diff:
        raise RunMismatchError(f"{out} holds a different run; it cannot be resumed as this one "
                               f"({len(diff)} difference(s)): " + "; ".join(diff[:12])
                               + (" ..." if len(diff) > 12 else ""))


def _read_totals(out: Path, resume: bool, log: Callable[[str], None]) -> dict[str, Any]:
    """The totals of the run's earlier sessions (zeros for a new run)."""
    totals = {"sessions": 0, "wall_time_s": 0.0, "env_steps": 0, "reload_eval_steps": 0}
    path = out / STATE_FILE
    if not (resume and path.exists()):
        return totals
    try:
        saved = read_json(path)
        return {k: type(v)(saved[k]) for k, v in totals.items()}
    except (OSError, ValueError, KeyError, TypeError) as e:
        log(f"{path} cannot be read ({type(e).__name__}); the totals count from this session")
        return totals


def _finished(out: Path) -> RunResult | None:
    try:
        return RunResult.load(out / "result.json")
    except (OSError, ResultError):
        return None


def run_scenario(scenario: Scenario, *, seed: int = 0, refine: bool | None = None,
                 out_dir: str | Path = "runs/run", resume: bool = False,
                 learner: EdgeLearner | None = None,
                 log: Callable[[str], None] = print,
                 metrics: Callable[[str, float, int], None] | None = None,
                 events: Callable[[str, dict[str, Any], int], None] | None = None,
                 progress_bar: bool = False) -> RunOutcome:
    """Run the search on ``scenario`` and evaluate the composed policy end to end.

    :param refine: AutoSpec (True) or plain DiRL (False); default: the scenario's setting.
    :param out_dir: the run folder; an existing run there needs ``resume=True``.
    :param resume: continue from the edges already learned in ``out_dir`` (the same run:
        :func:`check_run_folder`).
    :param learner: any :class:`~autospec.trainers.protocol.EdgeLearner` (default: the
        learner the scenario's ``[train]`` table configures, :meth:`Scenario.make_learner`).
    :param metrics: ``metrics(name, value, step)`` for an experiment tracker (names:
        :mod:`autospec.tracking`).
    :param events: ``events(name, payload, step)``: each refinement attempt as it is decided
        (``refine/attempt``, ``RefinementAttempt.to_dict()``).
    :param progress_bar: a search-level progress bar (:class:`~autospec.progress.SearchProgress`;
        log lines where stderr is no terminal).
    :raises RunExistsError: (or its subclasses) the folder cannot take this run.
    """
    out = Path(out_dir)
    config = _config(scenario, refine)
    run_info = _run_info(scenario, config, seed)
    _check(out, run_info, resume)
    try:
        with exclusive_lock(out / LOCK_FILE, f"run folder {out}"):
            _check(out, run_info, resume)  # another process may have started it meanwhile
            return _run_locked(scenario, config, run_info, seed, out, resume, learner, log,
                               metrics, events, progress_bar)
    except LockedError as e:
        raise RunLockedError(f"{e}; wait for it or choose another --out") from None


def _run_locked(scenario: Scenario, config: Any, run_info: dict[str, Any], seed: int, out: Path,
                resume: bool, learner: EdgeLearner | None, log: Callable[[str], None],
                metrics: Callable[[str, float, int], None] | None,
                events: Callable[[str, dict[str, Any], int], None] | None,
                progress_bar: bool) -> RunOutcome:
    t0 = time.perf_counter()
    torch.manual_seed(seed)
    world = scenario.world()
    graph = scenario.graph
    learner = learner if learner is not None else scenario.make_learner()
    progress: list[dict[str, Any]] = []
    search_ref: list[Search] = []
    totals = _read_totals(out, resume, log)
    totals["sessions"] += 1
    previous = _finished(out) if resume else None
    bar = SearchProgress(graph.finals, graph.source, log=log) if progress_bar else None

    def save_totals() -> dict[str, Any]:
        cache = search_ref[0].cache
        now = {**totals, "wall_time_s": totals["wall_time_s"] + time.perf_counter() - t0,
               "env_steps": cache.env_steps,
               "reload_eval_steps": totals["reload_eval_steps"] + cache.reload_eval_steps}
        atomic_write_json(out / STATE_FILE, now)
        return now

    def on_edge(rec: EdgeRecord) -> None:
        s = search_ref[0]
        now = save_totals()
        progress.append({"env_steps": s.cache.env_steps, "wall_time_s": now["wall_time_s"],
                         "edge": [rec.source, rec.target], "p": rec.success_probability})
        if metrics is not None:
            step = s.cache.env_steps
            for name, value, x in edge_metrics(rec, step):
                metrics(name, value, x)
            metrics("search/env_steps", step, step)
            metrics("search/edges", len(s.edge_records), step)
        if bar is not None and rec.status != "evidence":   # no path goes through evidence
            bar.edge_done(rec.source, rec.target, rec.success_probability)
        atomic_write_json(out / "curves.json", {"progress": progress, "edges": [
            {"source": r.source, "target": r.target, "key": r.key, "curve": r.curve}
            for r in s.edge_records.values()]})

    def on_refinement(attempts: list[RefinementAttempt]) -> None:
        rows = [a.to_dict() for a in attempts]
        if events is not None:
            for row in rows:
                events("refine/attempt", row, search_ref[0].cache.env_steps)
        if bar is not None:
            bar.refined(rows)

    search_log = log if bar is None else bar.write  # lines above the bar while it is drawn
    search = Search(graph, world, learner, config, seed=seed, cache_dir=out / "edges",
                    log=search_log,
                    on_edge=on_edge, world_factory=scenario.world, on_refinement=on_refinement,
                    on_edge_start=None if bar is None else
                    (lambda e: bar.edge_started(e.source, e.target)))
    search.cache.log = search_log
    search_ref.append(search)
    atomic_write_json(out / "run.json", run_info)  # the set-up holds: from here on, a run
    atomic_write_json(out / "graph_original.json", graph.to_dict())
    save_totals()
    session = totals["sessions"]
    search_log(f"{scenario.name}: {'AutoSpec' if config.refine else 'DiRL'} search, seed {seed}"
               + (f" (session {session} of this run)" if session > 1 else ""))
    try:
        final = search.run()
    finally:
        if bar is not None:
            bar.close()

    composed, judged, judge_steps = None, [], 0
    for cand in search.candidates or [final]:       # the best candidate path, end to end
        if cand.path is None:
            continue
        policies = {k: o.actor for k, o in cand.outcomes.items()}
        gen = torch.Generator().manual_seed(seed * 7919 + 17)
        ev = evaluate_composed(world, cand.graph, cand.path, policies, scenario.spec,
                               config.final_episodes, gen)
        judge_steps += ev.env_steps
        judged.append({"path": list(cand.path), "refined": cand.graph is not graph,
                       "success_probability": ev.success_probability})
        log(f"composed policy along {' -> '.join(cand.path)}: success "
            f"{ev.success_probability:.3f} [{ev.success_ci95[0]:.2f}, "
            f"{ev.success_ci95[1]:.2f}] on the original specification")
        if composed is None or ev.success_probability > composed.success_probability:
            composed, final = ev, cand
    atomic_write_json(out / "graph_refined.json", final.graph.to_dict())
    now = save_totals()
    env_steps = search.cache.env_steps + judge_steps

    soundness = _soundness(search, composed)
    result = RunResult(
        scenario=scenario.name, seed=seed, refine=config.refine,
        success_probability=composed.success_probability if composed else 0.0,
        success_ci95=tuple(composed.success_ci95) if composed else (0.0, 0.0),
        env_steps=env_steps, wall_time_s=now["wall_time_s"],
        reload_eval_steps=now["reload_eval_steps"], sessions=now["sessions"],
        retrained_checkpoints=list(search.cache.retrained),
        path=list(final.path) if final.path else None, candidates=judged,
        path_probability_estimate=path_estimate(final.path, final.outcomes),
        edges=[r.to_dict() for r in search.edge_records.values()],
        refinements=[a.to_dict() for a in search.refinements],
        soundness=soundness,
        final_evaluation=composed.summary() if composed else None,
        search=config.to_dict(), train=scenario.train.to_dict())
    atomic_write_json(out / STATE_FILE, {**now, "env_steps": env_steps})
    result = _keep_finished(out, previous, result, search.cache.retrained, log)
    if metrics is not None:
        metrics("final/success_probability", result.success_probability, env_steps)
    return RunOutcome(result, out, final.graph, final.path, composed, search, progress)


def _keep_finished(out: Path, previous: RunResult | None, result: RunResult,
                   retrained: list[dict[str, str]], log: Callable[[str], None]) -> RunResult:
    """Write ``result`` unless it would silently change a finished one: a worse
    re-evaluation of the same checkpoints keeps the finished result.json (logged); a better
    one, or a result changed by checkpoints learned again, is written, and the change logged."""
    before = None if previous is None else previous.success_probability
    now = result.success_probability
    if before is not None and now != before:
        if not retrained and now < before:
            log(f"{out / 'result.json'}: kept (success {before:.3f}); this resume re-evaluated "
                f"the same checkpoints to {now:.3f}")
            return previous
        why = (f"after learning {len(retrained)} broken checkpoint(s) again" if retrained
               else "re-evaluating the same checkpoints")
        log(f"{out / 'result.json'}: success {before:.3f} -> {now:.3f} {why}")
    result.save(out / "result.json")
    return result
