"""The edge learner against the geodesic oracle, edge by edge, on generated rooms tasks.

    python -m benchmarks.generated_edges --seeds 0-49 [--run-seeds 0] [--budget N]
        [--workers 2] [--out benchmarks/results/generated_edges]

For every edge of every generated task's original graph (``generated:<seed>``,
:mod:`autospec.envs.tasks`), the shipped default learner trains the edge from the oracle's own
start distribution (the world's start states for the source's edges, else uniform over the
source region's free part) with the default budget, and the trained policy is evaluated on
fresh episodes. The oracle's rate for the same edge is the yardstick: the goal is that at least
95% of the edges whose oracle rate is >= 0.95 reach p >= 0.9, and that no one-room edge
(median geodesic <= :data:`ONE_ROOM` units) is ever lost.

Writes ``OUT.json`` (every edge) and ``OUT.md`` (the goal's counts and the edges that missed).
The oracle is only a judge here: nothing of it reaches the learner.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import platform
import time
from pathlib import Path
from typing import Any

import torch

from benchmarks import current_commit

RESULTS = Path(__file__).resolve().parent / "results"
ONE_ROOM = 12.0
"""an edge whose start states' median geodesic distance to the target is at most this many
units stays inside one room or goes through one door"""
FEASIBLE = 0.95
"""oracle rate from which an edge counts as one the learner must learn"""
LEARNED = 0.9
"""success probability from which an edge counts as learned"""


def edge_rows(seed: int, run_seed: int, budget: int | None,
              eval_episodes: int | None) -> list[dict[str, Any]]:
    """Train and evaluate every edge of ``generated:<seed>``'s original graph."""
    from autospec.edges import EdgeTask, learn_task
    from autospec.envs.tasks import generate_task
    from autospec.one_edge import start_sampler
    from autospec.scenario import load_scenario

    torch.set_num_threads(1)
    task = generate_task(seed)
    scenario = load_scenario(f"generated:{seed}", seed=run_seed)
    world = scenario.world()
    learner = scenario.make_learner()
    graph = scenario.graph
    budget = budget or scenario.search.edge_budget
    episodes = eval_episodes or scenario.search.eval_episodes
    rows = []
    for name, oracle in task.oracle.edges.items():
        edge = graph.edge(*name.split("->"))
        sampler = start_sampler(None, scenario, graph, edge, world.initial, world.state_dim,
                                world.free_boxes)
        edge_task = EdgeTask(sampler, graph.target_region(edge), edge.safety,
                             world.edge_horizon, world.edge_reward)
        key = edge_task.key(learner, run_seed)
        t0 = time.perf_counter()
        out = learn_task(world, learner, edge_task, key, budget, episodes)
        rows.append({"seed": seed, "run_seed": run_seed, "shape": task.shape, "edge": name,
                     "horizon": world.edge_horizon, "oracle_rate": oracle.rate,
                     "oracle_steps": oracle.steps_median, "geodesic": oracle.geodesic_median,
                     "p": out.p, "frames": out.train_steps,
                     "wall_s": round(time.perf_counter() - t0, 2),
                     "info": {k: v for k, v in out.info.items()
                              if isinstance(v, (int, float, str, bool))}})
    return rows


def _job(args: tuple[int, int, int | None, int | None]) -> list[dict[str, Any]]:
    return edge_rows(*args)


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The goal's counts over ``rows``."""
    must = [r for r in rows if r["oracle_rate"] >= FEASIBLE]
    learned = [r for r in must if r["p"] >= LEARNED]
    one_room = [r for r in rows if r["geodesic"] is not None and r["geodesic"] <= ONE_ROOM
                and r["oracle_rate"] >= FEASIBLE]
    lost = [r for r in one_room if r["p"] < LEARNED]
    return {"edges": len(rows), "oracle_feasible": len(must), "learned": len(learned),
            "learned_share": len(learned) / len(must) if must else None,
            "one_room": len(one_room), "one_room_lost": len(lost),
            "frames_mean": sum(r["frames"] for r in must) / len(must) if must else None,
            "wall_s_mean": sum(r["wall_s"] for r in must) / len(must) if must else None}


def markdown(rows: list[dict[str, Any]], meta: dict[str, Any]) -> str:
    s = summary(rows)
    share = "n/a" if s["learned_share"] is None else f"{s['learned_share']:.1%}"
    lines = ["# Generated edges: the learner against the oracle", "",
             f"Task seeds {meta['seeds']}, run seeds {meta['run_seeds']}, shipped defaults "
             f"(budget {meta['budget']} frames per edge, {meta['eval_episodes']} evaluation "
             f"episodes), torch threads 1 per worker, {meta['workers']} workers on "
             f"{meta['machine']}. Commit {meta['commit']}.", "",
             "| edges | oracle rate >= 0.95 | of those p >= 0.9 | share (goal >= 95%) | "
             "one-room edges | one-room lost (goal 0) | mean frames | mean wall s |",
             "|---|---|---|---|---|---|---|---|",
             f"| {s['edges']} | {s['oracle_feasible']} | {s['learned']} | {share} | "
             f"{s['one_room']} | {s['one_room_lost']} | {s['frames_mean'] or 0:.0f} | "
             f"{s['wall_s_mean'] or 0:.1f} |", ""]
    missed = [r for r in rows if r["oracle_rate"] >= FEASIBLE and r["p"] < LEARNED]
    if missed:
        lines += ["Edges the oracle completes (rate >= 0.95) that the learner did not "
                  "(p < 0.9):", "",
                  "| seed | run seed | shape | edge | horizon | oracle rate | oracle steps | "
                  "geodesic | p | frames |", "|---|---|---|---|---|---|---|---|---|---|"]
        for r in missed:
            lines.append(f"| {r['seed']} | {r['run_seed']} | {r['shape']} | {r['edge']} | "
                         f"{r['horizon']} | {r['oracle_rate']:.2f} | {r['oracle_steps']} | "
                         f"{r['geodesic'] or 0:.1f} | {r['p']:.3f} | {r['frames']} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict[str, Any]:
    from autospec.sweep import parse_seeds

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-49", help="task seeds, e.g. '0-49' or '0,3,7'")
    ap.add_argument("--run-seeds", default="0", help="run seeds per task (default 0)")
    ap.add_argument("--budget", type=int, default=None, help="frames per edge (default: the "
                    "scenario's [search] edge_budget)")
    ap.add_argument("--eval-episodes", type=int, default=None)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(RESULTS / "generated_edges"))
    args = ap.parse_args(argv)
    seeds, run_seeds = parse_seeds(args.seeds), parse_seeds(args.run_seeds)
    jobs = [(s, r, args.budget, args.eval_episodes) for r in run_seeds for s in seeds]
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    with mp.get_context("spawn").Pool(args.workers) as pool:
        for i, part in enumerate(pool.imap_unordered(_job, jobs), 1):
            rows.extend(part)
            s = summary(rows)
            print(f"[{i}/{len(jobs)}] {s['learned']}/{s['oracle_feasible']} learned, "
                  f"one-room lost {s['one_room_lost']}", flush=True)
    rows.sort(key=lambda r: (r["run_seed"], r["seed"], r["edge"]))
    from autospec.search import SearchConfig

    meta = {"seeds": args.seeds, "run_seeds": args.run_seeds,
            "budget": args.budget or SearchConfig().edge_budget,
            "eval_episodes": args.eval_episodes or SearchConfig().eval_episodes,
            "workers": args.workers, "machine": f"{platform.machine()} x{mp.cpu_count()} cores",
            "commit": current_commit(), "wall_s": round(time.perf_counter() - t0, 1)}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps({"meta": meta, "summary": summary(rows),
                                                    "rows": rows}, indent=1))
    out.with_suffix(".md").write_text(markdown(rows, meta))
    print(markdown(rows, meta))
    return summary(rows)


if __name__ == "__main__":
    main()
