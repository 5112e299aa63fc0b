"""The hardest 9-rooms edge, alone: ``achieve R20 ensuring !R10`` from R00, over many seeds.

    python -m benchmarks.bench_avoid_edge [--seeds 0-9] [--budget 600000] [--variants ...]

The straight line from R00 to R20 runs through R10's centre, so distance shaping leads PPO
into a dead end in front of it. Variants (PPO ``fast`` preset, 60-step edges, early stop at
95% training success):

* ``plain``    exploring starts and restarts off;
* ``explore``  exploring starts only;
* ``fast``     the preset as shipped (exploring starts + restart after 100k frames without
  any success);
* ``restarts`` restarts only (no exploring starts);
* ``bonus``, ``bonus3``  ``fast`` plus the count-based exploration bonus 0.1 / 0.3 over unit
  cells (``explore_bonus``);
* ``box``      ``fast`` without ``early_stop_trigger``: the early stop is checked only once the
  training window reaches the target;
* ``trigger``  ``fast`` as shipped, spelled out (``action_bound = 1``);
* ``bound11``, ``bound12``  ``fast`` with the policy on ``[-1.1, 1.1]`` / ``[-1.2, 1.2]``;
* ``norm``     ``fast`` with ``normalize_observations``; ``normscaled`` also ``reward_scale``
  0.1 (what gridworld100's long maze edges needed); ``scaled``: ``reward_scale`` 0.1 alone.

Each trained policy is evaluated on 500 episodes (mean action, falling back to sampled
actions, as the search does). Prints a table and saves ``benchmarks/results/avoid_edge.json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import torch

from autospec.envs.edge_task import make_edge_env
from autospec.envs.layouts import NINE_ROOMS
from autospec.envs.rooms import RoomsEnv
from autospec.envs.samplers import RegionSampler
from autospec.envs.suites import room_centre_regions
from autospec.specs import EVERYTHING
from autospec.sweep import parse_seeds
from autospec.trainers import PPOConfig, PPOLearner, evaluate_best_mode

VARIANTS = {"plain": dict(explore_starts=0.0, restart_after=0),
            "explore": dict(restart_after=0),
            "fast": {},
            "restarts": dict(explore_starts=0.0),
            "bonus": dict(explore_bonus=0.1, explore_bonus_cell_side=1.0),
            "bonus3": dict(explore_bonus=0.3, explore_bonus_cell_side=1.0),
            "box": dict(action_bound=1.0, early_stop_trigger=1.0),
            "trigger": dict(action_bound=1.0),
            "bound11": dict(action_bound=1.1),
            "bound12": dict(action_bound=1.2),
            "norm": dict(normalize_observations=True),
            "normscaled": dict(normalize_observations=True, reward_scale=0.1),
            "scaled": dict(reward_scale=0.1)}



def make_env(n: int):
    regions = room_centre_regions(3, 3)
    return make_edge_env(RoomsEnv(NINE_ROOMS, n), regions["R20"], EVERYTHING - regions["R10"],
                         RegionSampler(regions["R00"], 2), horizon=60)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--budget", type=int, default=600_000)
    ap.add_argument("--variants", default="fast")
    ap.add_argument("--out", default="benchmarks/results/avoid_edge.json")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    rows = []
    for name in args.variants.split(","):
        cfg = PPOConfig.preset("fast", early_stop_success=0.95, **VARIANTS[name])
        for seed in parse_seeds(args.seeds):
            t0 = time.perf_counter()
            res = PPOLearner(cfg).train(make_env, args.budget, torch.Generator().manual_seed(seed))
            ev, deterministic, _ = evaluate_best_mode(res.policy, make_env, 500)
            rows.append({"variant": name, "seed": seed, "p": ev.p, "frames": res.env_steps,
                         "wall_s": time.perf_counter() - t0,
                         "restarts": res.info.get("restarts", 0), "deterministic": deterministic})
            print(f"{name:8s} seed {seed}: p = {ev.p:.3f}  frames {res.env_steps}  "
                  f"{rows[-1]['wall_s']:.1f} s  restarts {rows[-1]['restarts']}", flush=True)
    summary = {}
    for name in args.variants.split(","):
        rs = [r for r in rows if r["variant"] == name]
        ps = [r["p"] for r in rs]
        summary[name] = {"seeds": len(rs), "solved_p_ge_0.9": sum(p >= 0.9 for p in ps),
                         "mean_p": statistics.mean(ps),
                         "mean_frames": statistics.mean(r["frames"] for r in rs),
                         "mean_wall_s": statistics.mean(r["wall_s"] for r in rs)}
        print(f"{name}: {summary[name]['solved_p_ge_0.9']}/{len(rs)} seeds reach p >= 0.9, "
              f"mean p {summary[name]['mean_p']:.3f}")
    result = {"budget": args.budget, "rows": rows, "summary": summary}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
