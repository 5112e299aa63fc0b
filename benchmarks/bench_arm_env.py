"""Arm env speed: env-steps/s of ``PandaEnv`` (PyBullet) at N copies, two ways of holding them.

    python -m benchmarks.bench_arm_env [--sizes 1 4 8] [--steps 200] [--repeats 2] [--out FILE]

For each N (panda_wall's wall, starts uniform over START, uniform random actions):

* ``in_process``    one ``PandaEnv(N)``: N PyBullet clients in this process, stepped in turn;
* ``parallel_env``  ``torchrl.envs.ParallelEnv(N, PandaEnv(1))``: one client per worker
  process, the copies stepped at the same time on several cores.

Each timing is a ``rollout(steps)`` with random actions and no resets after the first, the
best of ``--repeats``; env creation is timed on its own. Prints a table and saves JSON
(``--out``, default ``benchmarks/results/arm_env.json``) with the machine's CPU count and load
average, since other jobs on a small shared machine slow these numbers down.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import time
from pathlib import Path
from typing import Any, Callable

import torch

__all__ = ["main", "make_in_process", "make_parallel"]

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "arm_env.json"


def _panda(n: int) -> Any:
    from autospec.envs.panda import make_panda_wall_env

    return make_panda_wall_env(n, backend="pybullet", seed=0)


def make_in_process(n: int) -> Any:
    """N PyBullet clients in one ``PandaEnv``."""
    return _panda(n)


def make_parallel(n: int) -> Any:
    """A ``ParallelEnv`` of N one-client ``PandaEnv`` workers."""
    from torchrl.envs import ParallelEnv

    return ParallelEnv(n, functools.partial(_panda, 1), mp_start_method="fork")


def _time(make: Callable[[int], Any], n: int, steps: int, repeats: int,
          seed: int) -> dict[str, float]:
    t0 = time.perf_counter()
    env = make(n)
    env.set_seed(seed)
    env.reset()
    created = time.perf_counter() - t0
    best = float("inf")
    try:
        for _ in range(repeats):
            t = time.perf_counter()
            env.rollout(steps, auto_reset=False, tensordict=env.reset(),
                        break_when_any_done=False)
            best = min(best, time.perf_counter() - t)
    finally:
        env.close()
    return {"steps_per_s": n * steps / best, "create_s": created, "rollout_s": best}


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 4, 8])
    parser.add_argument("--steps", type=int, default=200, help="steps per copy and timing")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    torch.manual_seed(args.seed)
    rows = []
    for n in args.sizes:
        for name, make in (("in_process", make_in_process), ("parallel_env", make_parallel)):
            r = {"n": n, "mode": name, **_time(make, n, args.steps, args.repeats, args.seed)}
            rows.append(r)
            print(f"N={n:2d} {name:13s} {r['steps_per_s']:8.0f} steps/s  "
                  f"(create {r['create_s']:.1f} s, {n * args.steps} steps in "
                  f"{r['rollout_s']:.2f} s)", flush=True)
    out = {"rows": rows, "steps": args.steps, "repeats": args.repeats,
           "cpu_count": os.cpu_count(), "load_average": list(os.getloadavg()),
           "platform": platform.platform(), "torch": torch.__version__,
           "note": "measured on a 2-core machine shared with several other jobs: indicative"}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"saved {args.out} (load average {out['load_average'][0]:.1f} "
          f"on {out['cpu_count']} CPUs)")
    return rows


if __name__ == "__main__":
    main()
