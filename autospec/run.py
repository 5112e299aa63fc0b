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
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import torch

from autospec.composed import ComposedResult, evaluate_composed
from autospec.io import atomic_write_json, read_json
from autospec.scenario import Scenario
from autospec.search import EdgeRecord, Search, path_estimate
from autospec.specs.graph import AbstractGraph
from autospec.trainers.ppo import PPOLearner
from autospec.trainers.protocol import EdgeLearner

__all__ = ["RunOutcome", "run_scenario", "RunExistsError"]


class RunExistsError(RuntimeError):
    """The output folder holds an earlier run and ``resume`` was not asked for."""


@dataclass
class RunOutcome:
    """What :func:`run_scenario` returns (``result`` is what result.json holds)."""

    result: dict[str, Any]
    out_dir: Path
    graph: AbstractGraph
    path: tuple[str, ...] | None
    composed: ComposedResult | None
    search: Search
    progress: list[dict[str, Any]] = field(default_factory=list)


def _soundness(search: Search, composed: ComposedResult | None) -> dict[str, Any]:
    """Both soundness checks: the containments each accepted refinement rests on (exact LPs or
    dense sampling), and the final trajectories that satisfy the refined path, re-judged by the
    original specification."""
    from autospec.refine.soundness import check_records

    report = check_records([a.raw for a in search.refinements if a.accepted and a.raw])
    checked = composed.path_satisfied if composed else 0
    violations = composed.soundness_violations if composed else 0
    return {"checked_trajectories": checked, "violations": violations,
            "containments_ok": bool(report.ok), "containments": report.to_dict(),
            "ok": bool(report.ok) and violations == 0}


def run_scenario(scenario: Scenario, *, seed: int = 0, refine: bool | None = None,
                 out_dir: str | Path = "runs/run", resume: bool = False,
                 learner: EdgeLearner | None = None,
                 log: Callable[[str], None] = print,
                 metrics: Callable[[str, float, int], None] | None = None) -> RunOutcome:
    """Run the search on ``scenario`` and evaluate the composed policy end to end.

    :param refine: AutoSpec (True) or plain DiRL (False); default: the scenario's setting.
    :param out_dir: the run folder; an existing run there needs ``resume=True``.
    :param resume: continue from the edges already learned in ``out_dir``.
    :param learner: any :class:`~autospec.trainers.protocol.EdgeLearner` (default: PPO with
        the scenario's ``[train]`` settings).
    :param metrics: ``metrics(name, value, step)`` for an experiment tracker.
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

    def on_edge(rec: EdgeRecord) -> None:
        s = search_ref[0]
        progress.append({"env_steps": s.cache.env_steps, "wall_time_s": time.perf_counter() - t0,
                         "edge": [rec.source, rec.target], "p": rec.success_probability})
        if metrics is not None:
            step = s.cache.env_steps
            metrics("edge/success_probability", rec.success_probability, step)
            metrics("edge/train_steps", rec.train_steps, step)
            metrics("search/env_steps", step, step)
        atomic_write_json(out / "curves.json", {"progress": progress, "edges": [
            {"source": r.source, "target": r.target, "key": r.key, "curve": r.curve}
            for r in s.edge_records.values()]})

    search = Search(graph, world, learner, config, seed=seed, cache_dir=out / "edges", log=log,
                    on_edge=on_edge, world_factory=scenario.world)
    search_ref.append(search)
    log(f"{scenario.name}: {'AutoSpec' if config.refine else 'DiRL'} search, seed {seed}")
    final = search.run()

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
    env_steps = search.cache.env_steps + judge_steps
    wall = time.perf_counter() - t0

    soundness = _soundness(search, composed)
    result = {
        "scenario": scenario.name, "seed": seed, "refine": config.refine,
        "success_probability": composed.success_probability if composed else 0.0,
        "success_ci95": list(composed.success_ci95) if composed else [0.0, 0.0],
        "env_steps": env_steps, "wall_time_s": wall,
        "path": list(final.path) if final.path else None,
        "candidates": judged,
        "path_probability_estimate": path_estimate(final.path, final.outcomes),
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
