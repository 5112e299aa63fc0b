"""DiRL's rooms benchmark suites: plain DiRL (refinement off) and the monolithic baseline.

    python -m benchmarks.dirl_suites [--suite 9rooms|16rooms] [--specs 1-5] [--seeds 0-4]
                                     [--variants dirl,monolithic] [--workers 2] [--out DIR]

Each (spec, seed, variant) is one real run (``autospec.run``), written to its own folder; the
script prints a table (mean ± std over seeds) and saves it as JSON and Markdown. Edges get
60 steps instead of DiRL's 20, because a step here moves at most one unit and the detour
around R10 in ``achieve R20 ensuring !R10`` is about 25 units plus the steps walls refuse.
"""

from __future__ import annotations

import argparse
import json
import statistics
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from autospec.sweep import parse_seeds
from benchmarks import current_commit

SCENARIO = """
name = "{name}"
[env]
kind = "rooms"
layout = "{layout}"
start = "R00"
edge_horizon = 60
task_horizon = {task_horizon}
[spec]
formula = "{formula}"
[search]
edge_budget = {budget}
eval_episodes = 500
final_episodes = 500
refine = false
workers = {search_workers}
"""

LAYOUTS = {"9rooms": ("nine_rooms", 150), "16rooms": ("sixteen_rooms", 180)}



def scenario_text(suite: str, index: int, budget: int, search_workers: int = 1) -> str:
    from autospec.envs.suites import get_suite

    s = get_suite(suite)
    layout, horizon = LAYOUTS[suite]
    body = SCENARIO.format(name=f"dirl_{suite}_{index}", layout=layout, task_horizon=horizon,
                           formula=s.specs[index - 1], budget=budget,
                           search_workers=search_workers)
    regions = "\n".join(f"{n} = {{ centre = [{n[1]}, {n[2]}] }}" for n in s.regions())
    return body.replace("[spec]", f"[regions]\n{regions}\n[spec]")


def _trial(args: tuple[str, int, int, str, int, str, int]) -> dict[str, Any]:
    import torch

    torch.set_num_threads(1)
    from autospec.baseline import run_monolithic
    from autospec.run import run_scenario
    from autospec.scenario import parse_scenario

    suite, index, seed, variant, budget, out, search_workers = args
    scen = parse_scenario(scenario_text(suite, index, budget, search_workers),
                          f"{suite}[{index}]")
    folder = Path(out) / f"{suite}_{index}" / f"{variant}-seed{seed}"
    if (folder / "result.json").exists():
        return json.loads((folder / "result.json").read_text())
    quiet = lambda s: None  # noqa: E731
    if variant == "monolithic":
        return run_monolithic(scen, seed=seed, out_dir=folder, resume=True, log=quiet)
    return run_scenario(scen, seed=seed, refine=False, out_dir=folder, resume=True,
                        log=quiet).result


def _mean_std(xs: list[float]) -> str:
    if not xs:
        return "—"
    sd = statistics.stdev(xs) if len(xs) > 1 else 0.0
    return f"{statistics.mean(xs):.3g} ± {sd:.2g}"


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="9rooms", choices=sorted(LAYOUTS))
    ap.add_argument("--specs", default="1-5")
    ap.add_argument("--seeds", default="0-4")
    ap.add_argument("--variants", default="dirl")
    ap.add_argument("--budget", type=int, default=600_000,
                    help="frames per edge (edges stop early at the world's confirmed success rate)")
    ap.add_argument("--workers", type=int, default=2, help="trials run at once")
    ap.add_argument("--search-workers", type=int, default=1,
                    help="processes each run learns edges in ([search] workers)")
    ap.add_argument("--out", default="runs/dirl_suites")
    ap.add_argument("--results", default=None,
                    help="name of the table in benchmarks/results (default dirl_<suite>)")
    args = ap.parse_args(argv)
    trials = [(args.suite, i, s, v, args.budget, args.out, args.search_workers)
              for i in parse_seeds(args.specs)
              for v in args.variants.split(",") for s in parse_seeds(args.seeds)]
    from benchmarks.bench_ppo import machine_speed

    speed_before = machine_speed()
    with ProcessPoolExecutor(args.workers, mp_context=get_context("spawn")) as pool:
        results = list(pool.map(_trial, trials))
    speeds = [speed_before, machine_speed()]
    rows = []
    for i in parse_seeds(args.specs):
        for v in args.variants.split(","):
            rs = [r for t, r in zip(trials, results) if t[1] == i and t[3] == v]
            rows.append({
                "spec": i, "variant": v, "seeds": len(rs),
                "success": _mean_std([r["success_probability"] for r in rs]),
                "env_steps": _mean_std([r["env_steps"] for r in rs]),
                "wall_time_s": _mean_std([r["wall_time_s"] for r in rs]),
                "edges_learned": _mean_std([len(r["edges"]) for r in rs]),
                "success_values": [r["success_probability"] for r in rs],
                "wall_values": [r["wall_time_s"] for r in rs]})
    header = "| spec | variant | success | env steps | wall time (s) | edges learned |"
    lines = [header, "|---|---|---|---|---|---|"]
    lines += [f"| {args.suite} {r['spec']} | {r['variant']} | {r['success']} | {r['env_steps']} | "
              f"{r['wall_time_s']} | {r['edges_learned']} |" for r in rows]
    print("\n".join(lines))
    print(f"PPO yardstick (benchmarks.bench_ppo.machine_speed): {speeds[0]:.0f} frames/s before, "
          f"{speeds[1]:.0f} after")
    out = Path("benchmarks/results")
    out.mkdir(parents=True, exist_ok=True)
    commit = current_commit()
    summary = {"commit": commit, "suite": args.suite, "seeds": args.seeds,
               "budget_per_edge": args.budget,
               "search_workers": args.search_workers, "trials_at_once": args.workers,
               "ppo_frames_per_s_before_after": [round(v) for v in speeds],
               "rows": rows}
    name = args.results or f"dirl_{args.suite}"
    (out / f"{name}.json").write_text(json.dumps(summary, indent=2))
    (out / f"{name}.md").write_text("\n".join(lines) + "\n")
    return summary


if __name__ == "__main__":
    main()
