"""The generated suite: oracle bound, DiRL and AutoSpec on generated rooms tasks.

    python -m benchmarks.generated_suite --seeds 0-49 [--variants dirl,autospec]
        [--edge-budget N] [--backend serial|local] [--workers N] [--out runs/generated]

Task seed ``s`` is the scenario ``generated:s`` (:mod:`autospec.envs.tasks`), run with run
seed 0 through ``autospec sweep``'s machinery (finished trials are reused: ``--resume``
semantics always). ``--edge-budget`` (and ``--eval-episodes``) add a ``[search]`` table to
the generated scenario files, written to ``OUT/scenarios/``; without them every task runs on
the defaults. Writes ``benchmarks/results/generated.{md,csv}``: per shape and overall the
oracle bound, each variant's success mean ± std, env steps and wall time; the edges that
ended with no successful rollout while every operator declined; the seeds where AutoSpec
scored below DiRL.
"""

from __future__ import annotations

import argparse
import csv
import io
import statistics
from collections import defaultdict
from pathlib import Path
from collections.abc import Sequence
from typing import Any

from benchmarks import commit_note, save_results
from autospec.envs.tasks import SHAPES, generate_task, task_toml
from autospec.io import read_json
from autospec.refine.operators import OPERATOR_ORDER
from autospec.sweep import parse_seeds, parse_variants, run_sweep

RESULTS = Path(__file__).resolve().parent / "results"
NOISE = 0.05
"""a difference in success below this counts as evaluation noise"""


def scenario_files(seeds: list[int], out: Path, search: dict[str, Any]) -> list[Path]:
    """Write ``generated:<seed>``'s scenario file for each seed (with ``search`` as its
    ``[search]`` table) into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    table = "".join(f"{k} = {v}\n" for k, v in search.items())
    paths = []
    for s in seeds:
        path = out / f"generated_{s}.toml"
        path.write_text(task_toml(generate_task(s)) + (f"\n[search]\n{table}" if table else ""))
        paths.append(path)
    return paths


def declined_edges(result: dict[str, Any]) -> int:
    """Edges of a run that ended with no successful rollout while every operator tried on
    them declined."""
    tried: dict[tuple[str, str], list[bool]] = defaultdict(list)
    for a in result.get("refinements", []):
        tried[tuple(a["edge"])].append(bool(a["declined"]))
    return sum(1 for e in result["edges"] if e["success_probability"] == 0.0
               and tried.get((e["source"], e["target"])) and all(tried[(e["source"],
                                                                        e["target"])]))


def operator_account(result: dict[str, Any]) -> dict[str, dict[str, int]]:
    """Per operator of a run: how often it was tried, declined (no proposal) and accepted."""
    account: dict[str, dict[str, int]] = defaultdict(lambda: {"tried": 0, "declined": 0,
                                                              "accepted": 0})
    for a in result.get("refinements", []):
        row = account[a["operator"]]
        row["tried"] += 1
        row["declined"] += bool(a["declined"])
        row["accepted"] += bool(a["accepted"])
    return dict(account)


def mean_sd(xs: list[float], fmt: str = ".3f") -> str:
    """``mean ± std`` of ``xs`` (population std; ``-`` when empty)."""
    if not xs:
        return "-"
    sd = statistics.pstdev(xs) if len(xs) > 1 else 0.0
    return f"{statistics.fmean(xs):{fmt}} ± {sd:{fmt}}"


def collect(seeds: list[int], variants: list[str],
            runs: Path | Sequence[Path]) -> list[dict[str, Any]]:
    """One row per task seed: the task's annotations and each variant's result (from the
    first of the sweep folders ``runs`` that holds it)."""
    folders = [runs] if isinstance(runs, Path) else list(runs)
    rows = []
    for s in seeds:
        task = generate_task(s)
        row: dict[str, Any] = {"seed": s, "shape": task.shape, "variant": task.variant,
                               "oracle_bound": task.oracle.bound,
                               "only_refinement": task.oracle.only_refinement,
                               "edges": len(task.graph.edges)}
        for v in variants:
            path = next((p for f in folders if (p := f / task.name / f"{v}-seed0" /
                                                 "result.json").exists()), None)
            if path is None:
                continue
            res = read_json(path)
            row[f"{v}_success"] = float(res["success_probability"])
            row[f"{v}_env_steps"] = int(res["env_steps"])
            row[f"{v}_wall_s"] = float(res["wall_time_s"])
            if v == "autospec":
                row["autospec_declined_edges"] = declined_edges(res)
                row["autospec_operators"] = operator_account(res)
        rows.append(row)
    return rows


def markdown(rows: list[dict[str, Any]], variants: list[str], note: str) -> str:
    groups = [(shape, [r for r in rows if r["shape"] == shape]) for shape in SHAPES]
    groups = [(g, rs) for g, rs in groups if rs] + [("all", rows)]
    head = ["shape", "tasks", "oracle bound"] + [f"{v} success" for v in variants] + \
        [f"{v} env steps" for v in variants] + [f"{v} wall s" for v in variants]
    lines = ["# Generated suite", "", note, "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, rs in groups:
        cells = [name, str(len(rs)), mean_sd([r["oracle_bound"] for r in rs])]
        for key, fmt in (("success", ".3f"), ("env_steps", ".0f"), ("wall_s", ".0f")):
            cells += [mean_sd([r[f"{v}_{key}"] for r in rs if f"{v}_{key}" in r], fmt)
                      for v in variants]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    if "autospec" in variants:
        declined = sum(r.get("autospec_declined_edges", 0) for r in rows)
        lines.append(f"- AutoSpec edges that ended with no successful rollout while every "
                     f"operator declined: {declined} (over {len(rows)} tasks)")
    if {"autospec", "dirl"} <= set(variants):
        both = [r for r in rows if "autospec_success" in r and "dirl_success" in r]
        below = [r["seed"] for r in both if r["autospec_success"] < r["dirl_success"]]
        far = [r["seed"] for r in both if r["autospec_success"] < r["dirl_success"] - NOISE]
        lines.append(f"- seeds where AutoSpec < DiRL: {len(below)} of {len(both)} "
                     f"{below or ''}; by more than {NOISE}: {len(far)} {far or ''}")
    if "autospec" in variants:
        lines += ["", "What the operators did, per shape (tried / declined / accepted, "
                  "summed over the shape's AutoSpec runs):", "",
                  "| shape | " + " | ".join(OPERATOR_ORDER) + " |",
                  "|" + "---|" * (1 + len(OPERATOR_ORDER))]
        for name, rs in groups:
            total: dict[str, list[int]] = {op: [0, 0, 0] for op in OPERATOR_ORDER}
            for r in rs:
                for op, c in r.get("autospec_operators", {}).items():
                    t = total.setdefault(op, [0, 0, 0])
                    t[0], t[1], t[2] = t[0] + c["tried"], t[1] + c["declined"], t[2] + c["accepted"]
            lines.append(f"| {name} | " + " | ".join("/".join(map(str, total[op]))
                                                     for op in OPERATOR_ORDER) + " |")
    lines += ["", "Per task:", "", "| seed | shape | oracle bound | only refinement | " +
              " | ".join(variants) + " |", "|" + "---|" * (4 + len(variants))]
    for r in rows:
        lines.append(f"| {r['seed']} | {r['variant']} | {r['oracle_bound']:.2f} | "
                     f"{'yes' if r['only_refinement'] else 'no'} | " +
                     " | ".join(f"{r[f'{v}_success']:.3f}" if f"{v}_success" in r else "-"
                                for v in variants) + " |")
    return "\n".join(lines) + "\n"


def to_csv(rows: list[dict[str, Any]]) -> str:
    rows = [{k: v for k, v in r.items() if not isinstance(v, dict)} for r in rows]
    columns = sorted({k for r in rows for k in r}, key=lambda k: (k not in ("seed", "shape"), k))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, columns)
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-49", help="task seeds: '0-49', '0,2,5' (default 0-49)")
    ap.add_argument("--variants", default="dirl,autospec")
    ap.add_argument("--edge-budget", type=int, default=None,
                    help="[search].edge_budget of every task (default: the default config's)")
    ap.add_argument("--eval-episodes", type=int, default=None,
                    help="[search].eval_episodes and final_episodes (default: the defaults)")
    ap.add_argument("--backend", choices=["serial", "local", "ray"], default="serial")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--out", default="runs/generated")
    ap.add_argument("--note", default="", help="a sentence added to the results file")
    ap.add_argument("--results", default=str(RESULTS / "generated"),
                    help="writes RESULTS.md and RESULTS.csv")
    ap.add_argument("--collect", nargs="+", default=None, metavar="OUT",
                    help="run nothing: write the results from these earlier --out folders")
    args = ap.parse_args(argv)
    seeds, variants = parse_seeds(args.seeds), parse_variants(args.variants)
    if args.collect:
        rows = collect(seeds, variants, [Path(d) / "sweep" for d in args.collect])
        return _write(rows, variants, args, "none (all defaults)")
    search: dict[str, Any] = {}
    if args.edge_budget is not None:
        search["edge_budget"] = args.edge_budget
    if args.eval_episodes is not None:
        search["eval_episodes"] = search["final_episodes"] = args.eval_episodes
    out = Path(args.out)
    files = scenario_files(seeds, out / "scenarios", search)
    run_sweep([str(p) for p in files], seeds=[0], variants=variants, backend=args.backend,
              workers=args.workers, out_dir=out / "sweep", resume=(out / "sweep").exists(),
              plots=False)
    rows = collect(seeds, variants, out / "sweep")
    config = ", ".join(f"{k} = {v}" for k, v in search.items()) or "none (all defaults)"
    return _write(rows, variants, args, config)


def _write(rows: list[dict[str, Any]], variants: list[str], args: argparse.Namespace,
           config: str) -> list[dict[str, Any]]:
    note = commit_note(f"{len(rows)} task seeds ({args.seeds}), run seed 0 each, variants "
                       f"{', '.join(variants)}; [search] overrides: {config}. Oracle bound: "
                       f"the best path of the original graph under greedy geodesic descent "
                       f"(`autospec.envs.tasks`). Success: end-to-end on the original "
                       f"specification.", args.note)
    save_results(args.results, markdown(rows, variants, note), to_csv(rows))
    return rows


if __name__ == "__main__":
    main()
