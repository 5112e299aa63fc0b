"""Probe scenarios: the shipped defaults on hand-written tasks that no setting was tuned on.

    python -m benchmarks.probes [--seeds 0-2] [--variants dirl,autospec] [--workers 2]
        [--out runs/probes] [--results benchmarks/results/probes]

The files in ``benchmarks/probes/`` vary what the generated suite keeps fixed: room sizes,
wall thicknesses, door widths and offsets, actuation noise, goals that are polytopes, doors,
unions or rings, a start spread over two rooms, an avoid constraint over a whole sequence,
grids up to 6x6, three-way alternatives, and point3d walls of their own. Each file sets its
world, regions, formula and horizons, and nothing else. Every (file, variant, seed) is one
trial of ``autospec sweep``'s machinery (finished trials in ``OUT`` are reused). For rooms
files the oracle bound (the best path of the original graph under greedy geodesic descent,
:mod:`autospec.envs.oracle`) says what the horizons allow. Writes ``RESULTS.{md,csv}``.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path
from typing import Any

from autospec.io import read_json
from autospec.scenario import Scenario, load_scenario
from autospec.sweep import parse_seeds, parse_variants, run_sweep
from benchmarks import commit_note, save_results
from benchmarks.generated_suite import mean_sd, to_csv

PROBES = Path(__file__).resolve().parent / "probes"
RESULTS = Path(__file__).resolve().parent / "results"


def probe_files() -> list[Path]:
    """The probe scenario files, in name order."""
    return sorted(PROBES.glob("*.toml"))


def oracle_bound(scenario: Scenario) -> float | None:
    """The best original path's success under the geodesic oracle (None outside rooms
    worlds, which have no geodesic field)."""
    oracle = scenario.oracle()
    return None if oracle is None else oracle.bound


def collect(files: list[Path], seeds: list[int], variants: list[str],
            runs: Path) -> list[dict[str, Any]]:
    """One row per probe file: its oracle bound and each variant's results over ``seeds``."""
    rows = []
    for f in files:
        sc = load_scenario(str(f))
        row: dict[str, Any] = {"probe": sc.name, "kind": sc.env.kind,
                               "description": sc.description, "oracle_bound": oracle_bound(sc)}
        for v in variants:
            results = [read_json(p) for s in seeds
                       if (p := runs / sc.name / f"{v}-seed{s}" / "result.json").exists()]
            row[f"{v}_success"] = [float(r["success_probability"]) for r in results]
            row[f"{v}_env_steps"] = [int(r["env_steps"]) for r in results]
            row[f"{v}_wall_s"] = [float(r["wall_time_s"]) for r in results]
            if v == "autospec":
                row["autospec_accepted"] = sorted({a["operator"] for r in results
                                                   for a in r["refinements"] if a["accepted"]})
        rows.append(row)
    return rows


def markdown(rows: list[dict[str, Any]], variants: list[str], note: str) -> str:
    head = ["probe", "what it varies", "oracle bound"] + [f"{v} success" for v in variants] \
        + [f"{v} env steps" for v in variants] + [f"{v} wall s" for v in variants]
    if "autospec" in variants:
        head.append("accepted refinements")
    lines = ["# Probe scenarios", "", note, "", "| " + " | ".join(head) + " |",
             "|" + "---|" * len(head)]
    for r in rows:
        bound = "-" if r["oracle_bound"] is None else f"{r['oracle_bound']:.2f}"
        cells = [r["probe"], r["description"], bound]
        for key, fmt in (("success", ".3f"), ("env_steps", ".0f"), ("wall_s", ".0f")):
            cells += [mean_sd(r[f"{v}_{key}"], fmt) for v in variants]
        if "autospec" in variants:
            cells.append(", ".join(r["autospec_accepted"]) or "none")
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    for v in variants:
        means = [statistics.fmean(r[f"{v}_success"]) for r in rows if r[f"{v}_success"]]
        if means:
            lines.append(f"- {v}: mean success over the {len(means)} probes "
                         f"{statistics.fmean(means):.3f}; lowest {min(means):.3f}")
    missing = [r["probe"] for r in rows if any(not r[f"{v}_success"] for v in variants)]
    if missing:
        lines.append(f"- probes with a trial that did not finish: {', '.join(missing)}")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-2", help="run seeds: '0-2', '0,2' (default 0-2)")
    ap.add_argument("--variants", default="dirl,autospec")
    ap.add_argument("--workers", type=int, default=None, help="trials at once")
    ap.add_argument("--out", default="runs/probes")
    ap.add_argument("--results", default=str(RESULTS / "probes"),
                    help="writes RESULTS.md and RESULTS.csv")
    ap.add_argument("--note", default="", help="a sentence added to the results file")
    args = ap.parse_args(argv)
    seeds, variants = parse_seeds(args.seeds), parse_variants(args.variants)
    files, out = probe_files(), Path(args.out)
    run_sweep([str(f) for f in files], seeds=seeds, variants=variants, workers=args.workers,
              out_dir=out, resume=out.exists(), plots=False)
    rows = collect(files, seeds, variants, out)
    note = commit_note(f"{len(files)} probe files (`benchmarks/probes/`), run seeds "
                       f"{args.seeds}, variants {', '.join(variants)}, every setting at the "
                       f"shipped defaults. Success: end-to-end on the original specification "
                       f"(mean ± std over seeds). Oracle bound: the best original path under "
                       f"greedy geodesic descent, rooms worlds only.", args.note)
    flat = [{k: " ".join(map(str, v)) if isinstance(v, list) else v for k, v in r.items()}
            for r in rows]                                  # per-seed values, space-separated
    save_results(args.results, markdown(rows, variants, note), to_csv(flat))
    return rows


if __name__ == "__main__":
    main()
