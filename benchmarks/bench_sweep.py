"""Wall time of a 10-trial sweep: one by one in process vs a local process pool vs Ray.

    python -m benchmarks.bench_sweep [--trials 10] [--workers N] [--edge-budget 8192]
                                     [--backends serial,local,ray] [--out FILE]

Every trial is the same tiny one-edge 9-rooms scenario with another seed (AutoSpec, no
refinement budget, so every trial does the same amount of work). Each backend sweeps into
its own temporary folder with :func:`autospec.sweep.run_sweep` (no plots):

* ``serial`` — one by one in this process (``autospec.run`` is imported before the clock
  starts, so this is the trials' own cost plus the sweep's bookkeeping);
* ``local`` — the spawn-context process pool; its wall time includes starting the workers
  (each imports torch and torchrl);
* ``ray`` — a local Ray cluster with ``num_cpus = workers``; ``startup_s`` is ``ray.init``
  (timed apart), ``wall_s`` the sweep on the running cluster.

``trial_s`` sums the seconds workers spent inside the trials (parse + run + writes).
``overhead_per_trial_s = (wall_s x workers - trial_s) / trials``: worker-seconds not spent on
trials (start-up, scheduling, the idle tail when trials do not divide evenly), per trial.
On a shared or oversubscribed machine the trials themselves also get slower in parallel; the
table shows ``trial_s`` so that can be seen. Prints a table and saves JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import tempfile
import time
from pathlib import Path
from typing import Any

from autospec.sweep import BACKENDS, available_cpus, run_sweep

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "sweep.json"

TINY = Path(__file__).resolve().parents[1] / "tests" / "data" / "tiny.toml"
"""The one-edge scenario the tests use (the benchmark runs from the repository)."""


def scenario_text(edge_budget: int) -> str:
    """``tests/data/tiny.toml`` with this benchmark's name, edge budget and evaluation sizes."""
    text = TINY.read_text()
    for key, value in (("name", '"bench_sweep"'), ("edge_budget", edge_budget),
                       ("eval_episodes", 128), ("final_episodes", 128)):
        text, found = re.subn(rf"^{key} = .*$", f"{key} = {value}", text, count=1, flags=re.M)
        if not found:
            raise ValueError(f"{TINY}: no line '{key} = ...' to set")
    return text


def _measure(backend: str, scenario: Path, seeds: str, workers: int, root: Path) -> dict[str, Any]:
    out = root / backend
    startup = 0.0
    ray = None
    if backend == "ray":
        import ray

        t0 = time.perf_counter()
        ray.init(address="local", num_cpus=workers, include_dashboard=False, log_to_driver=False)
        startup = time.perf_counter() - t0
    try:
        t0 = time.perf_counter()
        outcome = run_sweep([str(scenario)], seeds=seeds, variants="autospec", backend=backend,
                            workers=None if backend == "ray" else workers, out_dir=out,
                            plots=False, log=lambda m: None)
        wall = time.perf_counter() - t0
    finally:
        if ray is not None:
            ray.shutdown()
    n = len(outcome.trials)
    used = 1 if backend == "serial" else workers
    trial_s = sum(t.trial_wall_s or 0.0 for t in outcome.trials)
    return {"backend": backend, "workers": used, "trials": n,
            "done": sum(t.status == "done" for t in outcome.trials),
            "startup_s": startup, "wall_s": wall, "trial_s": trial_s,
            "run_s": sum(t.wall_time_s or 0.0 for t in outcome.trials),
            "overhead_per_trial_s": (wall * used - trial_s) / n}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=10, help="trials (seeds 0..N-1)")
    ap.add_argument("--workers", type=int, default=available_cpus(),
                    help="parallel trials for local and ray (default: the CPU count)")
    ap.add_argument("--edge-budget", type=int, default=8192, help="PPO frames per trial")
    ap.add_argument("--backends", default="serial,local,ray",
                    help=f"comma-separated, of {list(BACKENDS)}")
    ap.add_argument("--out", default=str(DEFAULT_OUT), help="JSON file to write")
    args = ap.parse_args(argv)
    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    unknown = [b for b in backends if b not in BACKENDS]
    if unknown:
        ap.error(f"unknown backend(s) {unknown}; choose from {list(BACKENDS)}")

    import autospec.run  # noqa: F401 - the serial baseline should not time this import

    rows: list[dict[str, Any]] = []
    skipped: dict[str, str] = {}
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        root = Path(tmp)
        scenario = root / "bench_sweep.toml"
        scenario.write_text(scenario_text(args.edge_budget))
        for backend in backends:
            if backend == "ray":
                try:
                    import ray  # noqa: F401
                except ImportError as e:
                    skipped["ray"] = f"ray is not installed ({e})"
                    continue
            print(f"running {args.trials} trials with the {backend} backend ...", flush=True)
            rows.append(_measure(backend, scenario, f"0-{args.trials - 1}", args.workers, root))

    serial = next((r["wall_s"] for r in rows if r["backend"] == "serial"), None)
    for r in rows:
        r["speedup_vs_serial"] = serial / r["wall_s"] if serial else None
    print(f"\n{'backend':<8} {'workers':>7} {'done':>5} {'startup s':>9} {'wall s':>8} "
          f"{'trials s':>9} {'speedup':>8} {'overhead/trial s':>17}")
    for r in rows:
        speed = f"{r['speedup_vs_serial']:.2f}x" if r["speedup_vs_serial"] else "-"
        print(f"{r['backend']:<8} {r['workers']:>7} {r['done']:>5} {r['startup_s']:>9.1f} "
              f"{r['wall_s']:>8.1f} {r['trial_s']:>9.1f} {speed:>8} "
              f"{r['overhead_per_trial_s']:>17.2f}")
    for b, why in skipped.items():
        print(f"{b}: skipped ({why})")
    result = {"trials": args.trials, "edge_budget": args.edge_budget, "workers": args.workers,
              "cpus": available_cpus(), "load_average": list(os.getloadavg()),
              "platform": platform.platform(), "python": platform.python_version(),
              "rows": rows, "skipped": skipped}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out}")
    return result


if __name__ == "__main__":
    main()
