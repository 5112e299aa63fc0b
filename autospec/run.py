"""One AutoSpec (or DiRL) run of a scenario: search, compose, evaluate, check, report.

Everything lands in one folder ``DIR``:

* ``result.json`` — the contract of ``ARCHITECTURE.md`` (plus a few extras);
* ``graph_original.json`` / ``graph_refined.json`` — the abstract graphs;
* ``curves.json`` — per-edge training curves and the run's progress (env steps vs estimate);
* ``edges/<key>/`` — one learned edge policy each (the checkpoint ``--resume`` continues from);
* pictures (``*.png``) and logger output.

Writes are atomic, so a run killed at any moment leaves every file either old or new.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Any, Callable

import torch

from autospec.composed import ComposedResult, evaluate_composed
from autospec.io import atomic_write_json, read_json
from autospec.outcome import RunOutcome
from autospec.scenario import Scenario
from autospec.progress import SearchProgress
from autospec.search import EdgeRecord, RefinementAttempt, Search
from autospec.tracking import edge_metrics
from autospec.trainers.ppo import PPOLearner
from autospec.trainers.protocol import EdgeLearner

__all__ = ["RunOutcome", "run_scenario", "RunExistsError"]


class RunExistsError(RuntimeError):
    """The output folder holds an earlier run and ``resume`` was not asked for."""


def _path_probability(path: tuple[str, ...] | None, outcomes: dict) -> float:
    """Product of the chosen path's edge success estimates (0 without a path)."""
    if path is None:
        return 0.0
    return math.prod(outcomes[(u, v)].p for u, v in zip(path, path[1:]))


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
    :param resume: continue from the edges already learned in ``out_dir``.
    :param learner: any :class:`~autospec.trainers.protocol.EdgeLearner` (default: PPO with
        the scenario's ``[train]`` settings).
    :param metrics: ``metrics(name, value, step)`` for an experiment tracker (names:
        :mod:`autospec.tracking`).
    :param events: ``events(name, payload, step)``: each refinement attempt as it is decided
        (``refine/attempt``, ``RefinementAttempt.to_dict()``).
    :param progress_bar: a search-level progress bar (:class:`~autospec.progress.SearchProgress`;
        log lines where stderr is no terminal).
    """
    out = Path(out_dir)
    if (out / "run.json").exists() and not resume:
        raise RunExistsError(f"{out} already holds a run; pass --resume to continue it or choose "
                             f"another --out")
    out.mkdir(parents=True, exist_ok=True)
    config = scenario.search if refine is None else dataclasses.replace(scenario.search,
                                                                        refine=refine)
    run_info = {"scenario": scenario.name, "seed": seed, "refine": config.refine,
                "source": scenario.source, "formula": scenario.formula,
                "search": config.to_dict(), "train": scenario.train.to_dict()}
    if resume and (out / "run.json").exists():
        before = read_json(out / "run.json")
        if {k: before.get(k) for k in ("scenario", "seed", "refine")} != \
                {k: run_info[k] for k in ("scenario", "seed", "refine")}:
            raise RunExistsError(f"{out} holds a different run ({before.get('scenario')}, seed "
                                 f"{before.get('seed')}, refine {before.get('refine')}); it "
                                 f"cannot be resumed as this one")
    atomic_write_json(out / "run.json", run_info)

    t0 = time.perf_counter()
    torch.manual_seed(seed)
    world = scenario.world()
    graph = scenario.graph
    atomic_write_json(out / "graph_original.json", graph.to_dict())
    learner = learner if learner is not None else PPOLearner(scenario.train)
    progress: list[dict[str, Any]] = []
    search_ref: list[Search] = []
    bar = SearchProgress(graph.finals, graph.source, log=log) if progress_bar else None

    def on_edge(rec: EdgeRecord) -> None:
        s = search_ref[0]
        progress.append({"env_steps": s.cache.env_steps, "wall_time_s": time.perf_counter() - t0,
                         "edge": [rec.source, rec.target], "p": rec.success_probability})
        if metrics is not None:
            step = s.cache.env_steps
            for name, value, x in edge_metrics(rec, step):
                metrics(name, value, x)
            metrics("search/env_steps", step, step)
            metrics("search/edges", len(s.edge_records), step)
        if bar is not None:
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

    search = Search(graph, world, learner, config, seed=seed, cache_dir=out / "edges",
                    log=log if bar is None else bar.write, on_edge=on_edge,
                    world_factory=scenario.world, on_refinement=on_refinement,
                    on_edge_start=None if bar is None else
                    (lambda e: bar.edge_started(e.source, e.target)))
    search_ref.append(search)
    search.log(f"{scenario.name}: {'AutoSpec' if config.refine else 'DiRL'} search, seed {seed}")
    try:
        final = search.run()
    finally:
        if bar is not None:
            bar.close()
    atomic_write_json(out / "graph_refined.json", final.graph.to_dict())

    composed = None
    if final.path is not None:
        policies = {k: o.actor for k, o in final.outcomes.items()}
        gen = torch.Generator().manual_seed(seed * 7919 + 17)
        composed = evaluate_composed(world, final.graph, final.path, policies, scenario.spec,
                                     config.final_episodes, gen)
        log(f"composed policy along {' -> '.join(final.path)}: success "
            f"{composed.success_probability:.3f} [{composed.success_ci95[0]:.2f}, "
            f"{composed.success_ci95[1]:.2f}] on the original specification")
    env_steps = search.cache.env_steps + (composed.env_steps if composed else 0)
    wall = time.perf_counter() - t0

    soundness = _soundness(search, composed)
    result = {
        "scenario": scenario.name, "seed": seed, "refine": config.refine,
        "success_probability": composed.success_probability if composed else 0.0,
        "success_ci95": list(composed.success_ci95) if composed else [0.0, 0.0],
        "env_steps": env_steps, "wall_time_s": wall,
        "path": list(final.path) if final.path else None,
        "path_probability_estimate": _path_probability(final.path, final.outcomes),
        "edges": [r.to_dict() for r in search.edge_records.values()],
        "refinements": [a.to_dict() for a in search.refinements],
        "soundness": soundness,
        "final_evaluation": composed.summary() if composed else None,
        "search": config.to_dict(), "train": scenario.train.to_dict(),
    }
    atomic_write_json(out / "result.json", result)
    if metrics is not None:
        metrics("final/success_probability", result["success_probability"], env_steps)
    return RunOutcome(result, out, final.graph, final.path, composed, search, progress)
