"""One compact record per run of a finished sweep: what a results table rests on.

    python -m benchmarks.sweep_runs SWEEP_DIR --out FILE [--command "autospec sweep ..."]
                                    [--commit C] [--machine "..."]

For every trial in ``SWEEP_DIR/trials.csv`` that finished, it reads the run's
``result.json`` (:class:`autospec.result.RunResult`) and keeps the end-to-end success and its
interval, the path estimate, the chosen path, every edge learned as ``[source, target, p]`` in
the order the search learned them, the composed run's ``stages_completed``, and the
refinements as ``[operator, edge, score, baseline]`` (``accepted`` and ``tried``). The file
also records the command, the commit and the machine it was measured with.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path
from typing import Any

from autospec.io import atomic_write_json
from autospec.result import RunResult
from benchmarks import current_commit


def run_record(variant: str, seed: int, result: RunResult) -> dict[str, Any]:
    """The compact record of one run."""
    def attempt(a: dict[str, Any]) -> list[Any]:
        return [a["operator"], a["edge"], a["score"], a["baseline"]]

    final = result.final_evaluation or {}
    return {
        "variant": variant, "seed": seed,
        "success_probability": result.success_probability,
        "success_ci95": list(result.success_ci95),
        "path_probability_estimate": result.path_probability_estimate,
        "path": result.path,
        "edges": [[e["source"], e["target"], e["success_probability"]] for e in result.edges],
        "stages_completed": final.get("stages_completed", []),
        "env_steps": result.env_steps, "wall_time_s": result.wall_time_s,
        "accepted": [attempt(a) for a in result.refinements if a["accepted"]],
        "tried": [attempt(a) for a in result.refinements],
    }


def collect(sweep_dir: Path) -> list[dict[str, Any]]:
    """Records of every finished trial of ``sweep_dir``, in the order of its ``trials.csv``."""
    trials = sweep_dir / "trials.csv"
    if not trials.is_file():
        raise SystemExit(f"{trials}: no such file; pass the --out folder of a finished "
                         f"`autospec sweep`")
    rows = []
    with open(trials, newline="") as f:
        for trial in csv.DictReader(f):
            if trial["status"] != "done":
                continue
            result = RunResult.load(sweep_dir / trial["run_dir"] / "result.json")
            rows.append(run_record(trial["variant"], int(trial["seed"]), result))
    return rows


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep_dir", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--command", default="", help="the sweep command, as recorded")
    ap.add_argument("--commit", default=None, help="default: this checkout's HEAD")
    ap.add_argument("--machine", default="", help="the machine, in words")
    args = ap.parse_args(argv)
    rows = collect(args.sweep_dir)
    atomic_write_json(args.out, {"commit": args.commit or current_commit(), "command": args.command,
                                 "machine": args.machine, "rows": rows})
    for r in rows:
        print(f"{r['variant']:>9} seed {r['seed']}: {r['success_probability']:.3f} "
              f"(estimate {r['path_probability_estimate']:.3f}), "
              f"accepted {[a[0] for a in r['accepted']]}, {r['wall_time_s']:.0f} s")
    print(f"saved {args.out}")


if __name__ == "__main__":
    main()
