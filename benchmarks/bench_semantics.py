"""Time to evaluate many trajectories against a DiRL 16-rooms graph (16 edges).

    python -m benchmarks.bench_semantics [--batch 10000] [--steps 200] [--out FILE]

Prints a table and saves JSON. Goal on a 2-core machine: 10,000 x 200 in under 1 s.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from autospec.envs.suites import load_suite
from autospec.specs.graph import compile_graph
from autospec.specs.semantics import graph_value


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=10_000)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default="benchmarks/results/semantics.json")
    args = ap.parse_args(argv)

    spec, _ = load_suite("16rooms", 5)
    graph = compile_graph(spec)
    g = torch.Generator().manual_seed(0)
    start = torch.rand(args.batch, 1, 2, generator=g) * 38
    states = start + torch.randn(args.batch, args.steps, 2, generator=g).cumsum(1)
    lengths = torch.randint(1, args.steps + 1, (args.batch,), generator=g)
    mask = torch.arange(args.steps)[None] < lengths[:, None]
    graph_value(graph, states[:16], mask[:16])  # warm-up
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        graph_value(graph, states, mask)
        times.append(time.perf_counter() - t0)
    best, median = min(times), sorted(times)[len(times) // 2]
    result = {"batch": args.batch, "steps": args.steps, "edges": len(graph.edges),
              "vertices": len(graph.vertices), "best_s": best, "median_s": median,
              "trajectory_steps_per_s": args.batch * args.steps / median,
              "threads": torch.get_num_threads(), "goal_s": 1.0}
    print(f"{'batch':>7} {'steps':>6} {'edges':>6} {'best s':>8} {'median s':>9} {'Msteps/s':>9}")
    print(f"{args.batch:>7} {args.steps:>6} {len(graph.edges):>6} {best:>8.3f} {median:>9.3f} "
          f"{result['trajectory_steps_per_s'] / 1e6:>9.2f}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
