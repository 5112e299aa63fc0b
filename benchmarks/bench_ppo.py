"""PPO presets on one 9-rooms edge: training success vs env steps and vs seconds.

Runs :class:`~autospec.trainers.PPOLearner` with the ``paper`` preset (one env copy, SB3
settings) and the ``fast`` preset (batched env) on the same edge and budget, evaluates each
final policy on 500 episodes (deterministic), prints a table and writes a JSON file and a
PNG plot::

    python benchmarks/bench_ppo.py                       # 9-rooms edge R00 -> R01
    python benchmarks/bench_ppo.py --target 2 0 --horizon 40 --seeds 0 1 2 --paper-seeds 0
    python benchmarks/bench_ppo.py --env toy             # the 2-D toy edge of the tests

The curve is the success rate of the training episodes that finished in each collected
batch (stochastic policy), as :class:`~autospec.trainers.CurvePoint` records it.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import torch

from autospec.trainers import PPOConfig, PPOLearner, evaluate
from autospec.trainers.protocol import MakeEnv

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "ppo.json"


def rooms_edge(target: tuple[int, int], horizon: int) -> tuple[MakeEnv, str]:
    """``make_env`` for the 9-rooms edge from the centre of room (0, 0) to that of ``target``."""
    from autospec.envs.edge_task import make_edge_env
    from autospec.envs.layouts import NINE_ROOMS
    from autospec.envs.rooms import RoomsEnv
    from autospec.envs.samplers import RegionSampler
    from autospec.specs import EVERYTHING

    start = RegionSampler(NINE_ROOMS.room_centre(0, 0), 2)
    goal = NINE_ROOMS.room_centre(*target)

    def make_env(num_envs: int):
        return make_edge_env(RoomsEnv(NINE_ROOMS, num_envs), goal, EVERYTHING, start, horizon)

    return make_env, f"nine_rooms R00->R{target[0]}{target[1]}, horizon {horizon}"


def toy_edge(horizon: int) -> tuple[MakeEnv, str]:
    """The 2-D point-reach edge of ``tests/toy_envs.py``."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from toy_envs import toy_edge_factory
    return toy_edge_factory(horizon), f"toy point reach, horizon {horizon}"


def first_reaching(curve: Sequence[dict[str, Any]], level: float) -> dict[str, Any] | None:
    """The first curve point whose training success rate is at least ``level``."""
    return next((p for p in curve if (p["success_rate"] or 0.0) >= level), None)


def run_one(make_env: MakeEnv, preset: str, budget: int, seed: int,
            overrides: dict[str, Any]) -> dict[str, Any]:
    """Train one preset with one seed; evaluate the final policy on 500 episodes."""
    cfg = PPOConfig.preset(preset, **overrides)
    result = PPOLearner(cfg).train(make_env, budget, torch.Generator().manual_seed(seed))
    ev = evaluate(result.policy, make_env, 500, generator=torch.Generator().manual_seed(10**6 + seed))
    curve = [p.to_dict() for p in result.curve]
    out = {"preset": preset, "seed": seed, "config": cfg.to_dict(), "env_steps": result.env_steps,
           "wall_time_s": result.wall_time_s, "curve": curve, "eval": ev.summary()}
    for level in (0.5, 0.8, 0.9):
        hit = first_reaching(curve, level)
        out[f"to_{int(level * 100)}"] = (None if hit is None else
                                        {"env_steps": hit["env_steps"],
                                         "wall_time_s": hit["wall_time_s"]})
    return out


def table(runs: list[dict[str, Any]]) -> str:
    """A Markdown table: one row per (preset, seed)."""
    def cell(hit: dict[str, Any] | None) -> str:
        return "—" if hit is None else f"{hit['env_steps'] / 1000:.0f}k / {hit['wall_time_s']:.1f}s"

    rows = ["| preset | seed | frames | wall s | frames/s | train ≥50% | train ≥80% | train ≥90% "
            "| eval p (95% CI) |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in runs:
        ev = r["eval"]
        rows.append(
            f"| {r['preset']} | {r['seed']} | {r['env_steps']} | {r['wall_time_s']:.1f} | "
            f"{r['env_steps'] / r['wall_time_s']:.0f} | {cell(r['to_50'])} | {cell(r['to_80'])} | "
            f"{cell(r['to_90'])} | {ev['success_probability']:.3f} "
            f"({ev['success_ci95'][0]:.3f}–{ev['success_ci95'][1]:.3f}) |")
    return "\n".join(rows)


def plot(runs: list[dict[str, Any]], title: str, path: Path) -> None:
    """Training success vs env steps (left) and vs seconds (right), one line per run."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    colours = {"paper": "tab:orange", "fast": "tab:blue"}
    for r in runs:
        pts = [p for p in r["curve"] if p["success_rate"] is not None]
        xs = [p["env_steps"] for p in pts]
        ts = [p["wall_time_s"] for p in pts]
        ys = [p["success_rate"] for p in pts]
        label = f"{r['preset']} (seed {r['seed']})"
        kw = dict(color=colours.get(r["preset"]), alpha=0.8, label=label)
        axes[0].plot(xs, ys, **kw)
        axes[1].plot(ts, ys, **kw)
    axes[0].set_xlabel("env steps")
    axes[1].set_xlabel("wall time (s)")
    axes[1].set_xscale("log")
    axes[0].set_ylabel("training success rate")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.set_ylim(-0.02, 1.02)
    axes[1].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Command line entry point; returns the JSON-ready results."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env", choices=["rooms", "toy"], default="rooms")
    ap.add_argument("--target", type=int, nargs=2, default=(0, 1), metavar=("ROW", "COL"),
                    help="target room of the 9-rooms edge (its centre square); not (1, 0): "
                         "the zero action already walks there")
    ap.add_argument("--horizon", type=int, default=20)
    ap.add_argument("--presets", nargs="+", default=["paper", "fast"])
    ap.add_argument("--budget", type=int, default=100_000, help="env frames per run")
    ap.add_argument("--paper-budget", type=int, default=None,
                    help="env frames for the paper preset (default: --budget)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--paper-seeds", type=int, nargs="+", default=[0],
                    help="seeds for the paper preset (it is ~50x slower per frame)")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="config overrides applied to every preset (JSON values)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = ap.parse_args(argv)

    make_env, title = (rooms_edge(tuple(args.target), args.horizon) if args.env == "rooms"
                       else toy_edge(args.horizon))
    overrides = {k: json.loads(v) for k, v in (kv.split("=", 1) for kv in args.set)}
    runs = []
    for preset in args.presets:
        budget = args.paper_budget if (preset == "paper" and args.paper_budget) else args.budget
        for seed in (args.paper_seeds if preset == "paper" else args.seeds):
            t = time.perf_counter()
            runs.append(run_one(make_env, preset, budget, seed, overrides))
            print(f"{preset} seed {seed}: {time.perf_counter() - t:.1f}s, "
                  f"eval p = {runs[-1]['eval']['success_probability']:.3f}", flush=True)
    print(f"\n{title}\n\n{table(runs)}")
    results = {"edge": title, "budget": args.budget, "torch_threads": torch.get_num_threads(),
               "machine": platform.processor() or platform.machine(), "runs": runs}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1))
    png = args.out.with_suffix(".png")
    plot(runs, title, png)
    print(f"\nwrote {args.out} and {png}")
    return results


if __name__ == "__main__":
    main()
