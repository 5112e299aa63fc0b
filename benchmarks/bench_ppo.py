"""PPO presets on one 9-rooms edge: success vs env steps and vs seconds.

Runs :class:`~autospec.trainers.PPOLearner` with the ``paper`` preset (one env copy, SB3
settings) and the ``fast`` preset (batched env) on the same edge and budget. Every
``--eval-every`` training frames the current policy is evaluated deterministically on
``--eval-episodes`` episodes (one batched rollout; its time is left out of the training
clock and its frames out of the training frames); the final policy gets 500 episodes. Prints
a table and writes a JSON file and a PNG plot::

    python benchmarks/bench_ppo.py                       # 9-rooms edge R00 -> R01
    python benchmarks/bench_ppo.py --target 2 0 --horizon 40 --seeds 0 1 2 --paper-seeds 0
    python benchmarks/bench_ppo.py --env toy             # the 2-D toy edge of the tests

The JSON also keeps the training curve (:class:`~autospec.trainers.CurvePoint`: success of
the stochastic policy's training episodes, per batch and over a window of recent episodes).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any, Sequence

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


LEVELS = (0.5, 0.8, 0.9)


def machine_speed(frames: int = 40_960) -> float:
    """PPO training frames per second of the ``fast`` preset on a 9-rooms edge that never
    succeeds (no early stop, no restart): a yardstick for wall times taken on a shared host."""
    import time

    make_env, _ = rooms_edge((2, 2), 60)
    cfg = PPOConfig.preset("fast", give_up_after=0, restart_after=0)
    t0 = time.perf_counter()
    result = PPOLearner(cfg).train(make_env, frames, torch.Generator().manual_seed(0))
    return result.env_steps / (time.perf_counter() - t0)


def first_reaching(points: Sequence[dict[str, Any]], key: str,
                   level: float) -> dict[str, Any] | None:
    """``{env_steps, wall_time_s}`` of the first point whose ``key`` is at least ``level``."""
    hit = next((p for p in points if (p[key] or 0.0) >= level), None)
    return None if hit is None else {"env_steps": hit["env_steps"],
                                     "wall_time_s": hit["wall_time_s"]}


def run_one(make_env: MakeEnv, preset: str, budget: int, seed: int, overrides: dict[str, Any],
            eval_every: int, eval_episodes: int) -> dict[str, Any]:
    """Train one preset with one seed, evaluating along the way; final evaluation: 500 episodes."""
    cfg = PPOConfig.preset(preset, **overrides)
    evals: list[dict[str, Any]] = []

    def on_batch(point, policy) -> None:
        if evals and point.env_steps - evals[-1]["env_steps"] < eval_every:
            return
        ev = evaluate(policy, make_env, eval_episodes,
                      generator=torch.Generator().manual_seed(seed + len(evals)))
        evals.append({"env_steps": point.env_steps, "wall_time_s": point.wall_time_s,
                      "p": ev.p, "ci": list(ev.ci)})

    result = PPOLearner(cfg, on_batch=on_batch).train(make_env, budget,
                                                      torch.Generator().manual_seed(seed))
    final = evaluate(result.policy, make_env, 500,
                     generator=torch.Generator().manual_seed(10**6 + seed))
    evals.append({"env_steps": result.env_steps, "wall_time_s": result.wall_time_s,
                  "p": final.p, "ci": list(final.ci)})
    curve = [p.to_dict() for p in result.curve]
    out = {"preset": preset, "seed": seed, "config": cfg.to_dict(), "env_steps": result.env_steps,
           "wall_time_s": result.wall_time_s, "evals": evals, "curve": curve,
           "final": final.summary()}
    for level in LEVELS:
        out[f"eval_to_{int(level * 100)}"] = first_reaching(evals, "p", level)
        out[f"train_to_{int(level * 100)}"] = first_reaching(curve, "window_success_rate", level)
    return out


def table(runs: list[dict[str, Any]]) -> str:
    """A Markdown table: one row per (preset, seed); cells are ``frames / seconds``."""
    def cell(hit: dict[str, Any] | None) -> str:
        if hit is None:
            return "—"
        return f"{hit['env_steps'] / 1000:.1f}k / {hit['wall_time_s']:.1f}s"

    rows = ["| preset | seed | frames | train s | frames/s | eval ≥50% | eval ≥80% "
            "| eval ≥90% | train ≥80% | final p (95% CI) |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in runs:
        fin = r["final"]
        rows.append(
            f"| {r['preset']} | {r['seed']} | {r['env_steps']} | {r['wall_time_s']:.1f} | "
            f"{r['env_steps'] / r['wall_time_s']:.0f} | {cell(r['eval_to_50'])} | "
            f"{cell(r['eval_to_80'])} | {cell(r['eval_to_90'])} | {cell(r['train_to_80'])} | "
            f"{fin['success_probability']:.3f} "
            f"({fin['success_ci95'][0]:.3f}–{fin['success_ci95'][1]:.3f}) |")
    return "\n".join(rows)


def plot(runs: list[dict[str, Any]], title: str, path: Path) -> None:
    """Evaluation success (solid) and windowed training success (dotted) vs env steps (left)
    and vs seconds (right), one colour per preset."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    colours = {"paper": "tab:orange", "fast": "tab:blue"}
    for r in runs:
        colour = colours.get(r["preset"])
        ev = r["evals"]
        tr = [p for p in r["curve"] if p["window_success_rate"] is not None]
        for ax, x in ((axes[0], "env_steps"), (axes[1], "wall_time_s")):
            ax.plot([p[x] for p in ev], [p["p"] for p in ev], color=colour, alpha=0.85,
                    label=f"{r['preset']} seed {r['seed']} (eval)")
            ax.plot([p[x] for p in tr], [p["window_success_rate"] for p in tr], color=colour,
                    alpha=0.5, linestyle=":")
    axes[0].set_xlabel("training env steps")
    axes[1].set_xlabel("training wall time (s)")
    axes[1].set_xscale("log")
    axes[0].set_ylabel("success probability")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.set_ylim(-0.02, 1.02)
    axes[1].legend(fontsize=8)
    fig.suptitle(f"{title} — deterministic eval (solid), training episodes (dotted)")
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
    ap.add_argument("--eval-every", type=int, default=4096,
                    help="training frames between evaluations of the current policy")
    ap.add_argument("--eval-episodes", type=int, default=200)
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
            runs.append(run_one(make_env, preset, budget, seed, overrides, args.eval_every,
                                args.eval_episodes))
            print(f"{preset} seed {seed}: {time.perf_counter() - t:.1f}s, "
                  f"final p = {runs[-1]['final']['success_probability']:.3f}", flush=True)
    print(f"\n{title}\n\n{table(runs)}")
    results = {"edge": title, "budget": args.budget, "eval_every": args.eval_every,
               "eval_episodes": args.eval_episodes,
               "machine": f"{platform.machine()}, {os.cpu_count()} cpus",
               "load_average": os.getloadavg(), "runs": runs}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1))
    png = args.out.with_suffix(".png")
    plot(runs, title, png)
    print(f"\nwrote {args.out} and {png}")
    return results


if __name__ == "__main__":
    main()
