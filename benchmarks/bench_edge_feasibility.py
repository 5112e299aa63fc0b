"""Is an edge infeasible, or does the learner fail it? Greedy geodesic descent vs PPO, per edge.

    python -m benchmarks.bench_edge_feasibility SCENARIO [--seed N] [--train] [--starts 500]

For every edge of a rooms scenario's ORIGINAL graph, start states are drawn from the source
vertex's region (the world's start distribution for the graph source) and

* ``oracle``: :func:`~autospec.envs.oracle.edge_oracle` (greedy geodesic descent) follows the edge's geodesic field
  (free and safe space) with the real dynamics for the edge horizon, full speed, no noise —
  the share of starts it brings to the target, and the median steps;
* ``--train``: the scenario's learner trains on the same edge task (its ``[train]`` preset and
  ``[reward]``, budget ``[search].edge_budget``) and is evaluated as the search does; reported
  with how far its evaluation episodes got along the geodesic (start minus arrival distance).

An edge the oracle completes and the learner does not is a learning failure, not a bad task.
Prints a table and saves ``benchmarks/results/edge_feasibility_<scenario>[_seed<N>].json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Sequence

import torch

from autospec.edges import EdgeTask
from autospec.envs.geodesic import geodesic_field
from autospec.envs.oracle import edge_oracle, rooms_dynamics
from autospec.envs.rooms import in_free_space, layout_tensors
from autospec.envs.samplers import RegionSampler, StartSampler
from autospec.specs.graph import AbstractGraph, Edge
from autospec.world import World
from autospec.scenario import load_scenario
from autospec.trainers import PPOLearner, evaluate_best_mode


def edges_by_name(sc, names: Sequence[str] | None = None) -> dict[str, Edge]:
    """The edges of ``sc``'s original graph by ``"U->V"`` name; ``names`` must all be among
    them (``ValueError`` listing the graph's edges otherwise)."""
    edges = {f"{e.source}->{e.target}": e for e in sc.graph.edges}
    unknown = sorted(set(names or ()) - set(edges))
    if unknown:
        raise ValueError(f"no edge {', '.join(unknown)} in {sc.name}; its edges are "
                         f"{', '.join(edges)}")
    return edges


def source_sampler(world: World, graph: AbstractGraph, edge: Edge) -> StartSampler:
    """Start states of ``edge`` without a search: the world's start distribution for the graph
    source, else uniform over the source vertex's region."""
    return (world.initial if edge.source == graph.source
            else RegionSampler(graph.vertex(edge.source).region, world.state_dim))


def edge_rows(scenario: str, seed: int = 0, *, starts: int = 500, train: bool = False,
              cell: float = 0.25, edges: Sequence[str] | None = None) -> list[dict]:
    """One row per edge of ``scenario``'s original graph (see the module docstring).

    :param edges: only these edges, written ``"U->V"`` (default: all); an unknown one is a
        ``ValueError`` that lists the graph's edges.
    """
    sc = load_scenario(scenario, seed)
    world, graph = sc.world(), sc.graph
    if world.free_boxes is None:
        raise ValueError(f"bench_edge_feasibility: {sc.name} is not a rooms world (no map)")
    base = world.make_base_env(1)
    layout = base.layout
    base.close()
    step = rooms_dynamics(layout)

    names = list(edges_by_name(sc, edges))
    rows = []
    for i, edge in enumerate(graph.edges):
        if edges and names[i] not in edges:
            continue
        gen = torch.Generator().manual_seed(seed * 1000 + i)
        sampler = source_sampler(world, graph, edge)
        s0 = sampler(starts, gen)
        s0 = s0[in_free_space(s0, layout_tensors(layout))]
        target = graph.target_region(edge)
        oracle = edge_oracle(world.free_boxes, step, s0, target, edge.safety,
                             world.edge_horizon, cell=cell)
        row = {"edge": f"{edge.source}->{edge.target}", "starts": oracle.starts,
               "geodesic_median": oracle.geodesic_median, "oracle_rate": oracle.rate,
               "oracle_steps_median": oracle.steps_median, "oracle_s": oracle.seconds}
        if train:
            field = geodesic_field(world.free_boxes, target, edge.safety, cell)
            row.update(_train(sc, world, sampler, target, edge.safety, field, seed))
        rows.append(row)
        print(_line(row), flush=True)
    return rows


def _train(sc, world, sampler, target, safety, field, seed: int) -> dict:
    task = EdgeTask(sampler, target, safety, world.edge_horizon, world.edge_reward)
    make_env = task.env_factory(world)
    t0 = time.perf_counter()
    res = PPOLearner(sc.train).train(make_env, sc.search.edge_budget,
                                     torch.Generator().manual_seed(seed))
    ev, _, _ = evaluate_best_mode(res.policy, make_env, sc.search.eval_episodes)
    ep = ev.episodes
    start, arrival = ep["start_state"][:, 0], ep["arrival_state"][:, 0]
    gained = field(start) - field(arrival)
    gained = gained[torch.isfinite(gained)]
    return {"ppo_p": ev.p, "ppo_frames": res.env_steps, "ppo_s": time.perf_counter() - t0,
            "ppo_geodesic_gained": float(gained.mean()) if gained.numel() else None,
            "ppo_moved": float((arrival - start).norm(dim=-1).mean())}


def _fmt(v) -> str:
    return "-" if v is None else (f"{v:.3f}" if isinstance(v, float) else str(v))


def _line(row: dict) -> str:
    keys = ("geodesic_median", "oracle_rate", "oracle_steps_median", "ppo_p",
            "ppo_geodesic_gained", "ppo_moved")
    return f"{row['edge']:<22}" + "".join(f"{k}={_fmt(row.get(k))}  " for k in keys if k in row)


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--starts", type=int, default=500)
    ap.add_argument("--train", action="store_true", help="also train the scenario's learner")
    ap.add_argument("--edges", default=None,
                    help="comma-separated edges U->V to measure (default: all)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    edges = [e.strip() for e in args.edges.split(",")] if args.edges else None
    rows = edge_rows(args.scenario, args.seed, starts=args.starts, train=args.train, edges=edges)
    name = Path(args.scenario).stem.replace(":", "_")
    out = Path(args.out or f"benchmarks/results/edge_feasibility_{name}_seed{args.seed}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"scenario": args.scenario, "seed": args.seed, "train": args.train,
                               "rows": rows}, indent=1))
    print(f"saved {out}")
    return rows


if __name__ == "__main__":
    main()
