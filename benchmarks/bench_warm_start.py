"""Does an edge learn better from the policy of the edge before it? Fresh vs warm-started PPO.

    python -m benchmarks.bench_warm_start SCENARIO --first U->V --second V->W [--seed N]
                                          [--tries 2]

Trains ``first`` (the scenario's learner, budget ``[search].edge_budget``, start states as in
``bench_edge_feasibility``), then ``second`` — from the states where ``first``'s evaluation
episodes arrived, as the search does — ``tries`` times from fresh weights and ``tries`` times
from ``first``'s policy (``train(..., init=weights)``, what ``[search] warm_start`` does),
the same training generators for both; each evaluated as the search does. Prints a table and
saves ``benchmarks/results/warm_start_<scenario>_seed<N>.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import torch

from autospec.edges import EdgeTask
from autospec.envs.samplers import StartSampler, StateSetSampler
from autospec.scenario import load_scenario
from autospec.trainers import PPOLearner, evaluate_best_mode

from .bench_edge_feasibility import edges_by_name, source_sampler


def compare(scenario: str, first: str, second: str, seed: int = 0, tries: int = 2,
            budget: int | None = None) -> dict:
    """One row per training of ``second`` (see the module docstring); ``budget``: frames per
    training instead of the scenario's ``edge_budget``."""
    sc = load_scenario(scenario, seed)
    world, graph = sc.world(), sc.graph
    edges = edges_by_name(sc, (first, second))

    def make_env(name: str, start: StartSampler | None = None):
        e = edges[name]
        return EdgeTask(start or source_sampler(world, graph, e), graph.target_region(e),
                        e.safety, world.edge_horizon, world.edge_reward).env_factory(world)

    learner, n = PPOLearner(sc.train), sc.search.eval_episodes
    budget = sc.search.edge_budget if budget is None else budget

    def run(env, gen_seed: int, init=None) -> tuple[dict, Any]:
        t0 = time.perf_counter()
        res = learner.train(env, budget, torch.Generator().manual_seed(gen_seed), init=init)
        ev = evaluate_best_mode(res.policy, env, n)[0]
        return ({"p": ev.p, "frames": res.env_steps, "seconds": time.perf_counter() - t0},
                (res.policy, ev))

    base, (policy, ev) = run(make_env(first), 0)
    print(f"{first}: p={base['p']:.3f} after {base['frames']} frames", flush=True)
    if ev.successes == 0:
        raise RuntimeError(f"bench_warm_start: {first} was not learned (no arrival states)")
    init, arrived = policy.state_dict(), make_env(second, StateSetSampler(ev.arrival_states))
    rows = []
    for t in range(1, tries + 1):
        for how in ("fresh", "warm"):
            r, _ = run(arrived, t, init if how == "warm" else None)
            rows.append({"start": how, "try": t, **r})
            print(f"{second} {how:<5} try {t}: p={r['p']:.3f} frames={r['frames']} "
                  f"{r['seconds']:.0f} s", flush=True)
    return {"scenario": scenario, "seed": seed, "first": {"edge": first, **base},
            "second": second, "budget": budget, "rows": rows}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--first", required=True)
    ap.add_argument("--second", required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tries", type=int, default=2)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    out = compare(args.scenario, args.first, args.second, args.seed, args.tries)
    name = Path(args.scenario).stem
    path = Path(args.out or f"benchmarks/results/warm_start_{name}_seed{args.seed}.json")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1))
    print(f"saved {path}")
    return out


if __name__ == "__main__":
    main()
