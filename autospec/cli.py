"""The ``autospec`` command line."""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path
from typing import Callable

__all__ = ["main"]

BENCHMARKS: dict[str, str] = {
    "semantics": "benchmarks.bench_semantics",
    "envs": "benchmarks.bench_envs",
    "ppo": "benchmarks.bench_ppo",
}


def _cmd_demo(args: argparse.Namespace) -> int:
    from autospec.demo import run_demo

    return run_demo(out=Path(args.out))


def _default_out(scenario_name: str, seed: int, variant: str) -> Path:
    return Path("runs") / scenario_name / f"{variant}-seed{seed}"


def _load(args: argparse.Namespace, command: str):
    """The scenario named on the command line, or None after printing why it cannot load."""
    from autospec.scenario import load_scenario
    from autospec.specs import SpecError

    try:
        return load_scenario(args.scenario, seed=args.seed)
    except SpecError as e:
        print(f"autospec {command}: {e}", file=sys.stderr)
        return None


def _cmd_run(args: argparse.Namespace) -> int:
    from autospec.report import print_summary
    from autospec.run import RunExistsError, check_run_folder
    from autospec.tracking import make_tracker

    scenario = _load(args, "run")
    if scenario is None:
        return 2
    import dataclasses

    if sys.stderr.isatty():  # progress bars for people, not for logs
        scenario = dataclasses.replace(scenario, train=scenario.train.replace(progress_bar=True))
    if args.workers is not None:
        if args.workers < 1:
            print(f"autospec run: --workers must be >= 1, got {args.workers}", file=sys.stderr)
            return 2
        scenario = dataclasses.replace(scenario, search=dataclasses.replace(
            scenario.search, workers=args.workers))
    refine = False if args.no_refine else scenario.search.refine
    variant = "monolithic" if args.baseline == "monolithic" else \
        ("autospec" if refine else "dirl")
    out = Path(args.out) if args.out else _default_out(scenario.name, args.seed, variant)
    if args.baseline != "monolithic":
        try:  # a refused run writes nothing, not even the tracker's files
            check_run_folder(scenario, out, seed=args.seed, refine=refine, resume=args.resume)
        except RunExistsError as e:
            print(f"autospec run: {e}", file=sys.stderr)
            return 2
    tracker = make_tracker(args.logger, out, f"{scenario.name}-{variant}-seed{args.seed}",
                           {"scenario": scenario.name, "seed": args.seed, "variant": variant,
                            "search": scenario.search.to_dict(),
                            "train": scenario.train.to_dict()})
    try:
        if args.baseline == "monolithic":
            from autospec.baseline import run_monolithic

            result = run_monolithic(scenario, seed=args.seed, out_dir=out, resume=args.resume,
                                    metrics=tracker.scalar)
            figures = {}
        else:
            from autospec.plots import run_figures
            from autospec.run import run_scenario

            outcome = run_scenario(scenario, seed=args.seed, refine=refine,
                                   out_dir=out, resume=args.resume, metrics=tracker.scalar)
            for a in outcome.result["refinements"]:
                tracker.event("refine/attempt", a, outcome.result["env_steps"])
            figures = run_figures(outcome, scenario)
            result = outcome.result
        tracker.images(figures)
    except RunExistsError as e:
        print(f"autospec run: {e}", file=sys.stderr)
        return 2
    finally:
        tracker.close()
    print_summary(result, out, figures)
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    from autospec.plots import show_scenario

    scenario = _load(args, "show")
    if scenario is None:
        return 2
    out = Path(args.out) if args.out else Path("runs") / scenario.name / "show"
    for line in show_scenario(scenario, out):
        print(line)
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from autospec.plots import compare_runs

    paths = compare_runs([Path(d) for d in args.dirs], Path(args.out))
    for p in paths:
        print(f"wrote {p}")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from autospec.specs import SpecError
    from autospec.sweep import SweepError, parse_seeds, parse_variants, run_sweep

    try:
        seeds = parse_seeds(args.seeds)
        variants = parse_variants(args.variants)
        outcome = run_sweep(args.scenarios, seeds=seeds, variants=variants, backend=args.backend,
                            address=args.address, workers=args.workers, out_dir=Path(args.out),
                            resume=args.resume, plots=not args.no_plots,
                            search_workers=args.search_workers)
    except (ValueError, SpecError, SweepError) as e:
        print(f"autospec sweep: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"autospec sweep: interrupted; the state is saved in {args.out}; continue with "
              f"--resume", file=sys.stderr)
        return 130
    print((outcome.out_dir / "summary.md").read_text(), end="")
    print(f"wrote {outcome.out_dir / 'trials.csv'}, summary.csv, summary.md, sweep.json")
    for paths in outcome.plots.values():
        for p in paths:
            print(f"wrote {p}")
    for w in outcome.warnings:
        print(f"warning: {w}", file=sys.stderr)
    if outcome.failed:
        print(f"autospec sweep: {len(outcome.failed)} trial(s) failed: "
              f"{', '.join(t.id for t in outcome.failed)} (errors in trials.csv and sweep.json; "
              f"--resume retries them)", file=sys.stderr)
        return 1
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    names = args.names or list(BENCHMARKS)
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        print(f"autospec bench: unknown benchmark(s) {unknown}; choose from {list(BENCHMARKS)}",
              file=sys.stderr)
        return 2
    root = Path(__file__).resolve().parent.parent
    if str(root) not in sys.path:  # benchmarks/ lives beside the package in a checkout
        sys.path.insert(0, str(root))
    for name in names:
        print(f"== {name} ==")
        module = importlib.import_module(BENCHMARKS[name])
        module.main([])
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="autospec",
        description="Specification-guided RL with automatic SpectRL refinement (AutoSpec).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    demo = sub.add_parser("demo", help="run the embedded default scenario end to end")
    demo.add_argument("--out", default="runs/demo", help="output folder (default runs/demo)")
    demo.set_defaults(func=_cmd_demo)

    run = sub.add_parser("run", help="run AutoSpec (or DiRL, or a baseline) on a scenario")
    run.add_argument("scenario", help="a scenario file, a shipped scenario name, or 'default'")
    run.add_argument("--seed", type=int, default=0, help="run seed (and gridworld100 instance)")
    run.add_argument("--no-refine", action="store_true", help="plain DiRL: no refinement")
    run.add_argument("--baseline", choices=["monolithic"], default=None,
                     help="run a baseline instead of the graph search")
    run.add_argument("--out", default=None,
                     help="run folder (default runs/<scenario>/<variant>-seed<N>)")
    run.add_argument("--logger", choices=["csv", "wandb", "none"], default="csv",
                     help="experiment tracker (wandb runs offline unless configured)")
    run.add_argument("--resume", action="store_true",
                     help="continue a run in --out from its last learned edge")
    run.add_argument("--workers", type=int, default=None,
                     help="processes that learn edges ahead of the search, one core each "
                          "(default: the scenario's [search].workers, 1); same result")
    run.set_defaults(func=_cmd_run)

    show = sub.add_parser("show", help="draw a scenario's abstract graph and layout (no training)")
    show.add_argument("scenario")
    show.add_argument("--seed", type=int, default=0)
    show.add_argument("--out", default=None)
    show.set_defaults(func=_cmd_show)

    plot = sub.add_parser("plot", help="figures comparing finished runs")
    plot.add_argument("dirs", nargs="+", help="run folders (each with result.json)")
    plot.add_argument("--out", default="runs/plots")
    plot.set_defaults(func=_cmd_plot)

    sweep = sub.add_parser(
        "sweep", help="run scenarios x variants x seeds in parallel (local processes or Ray)",
        description="Run every (scenario, variant, seed) trial into OUT/<scenario>/<variant>-"
                    "seed<N>/ and aggregate them into OUT/trials.csv, summary.csv, summary.md, "
                    "sweep.json and OUT/plots/. A trial that fails is retried once; --resume "
                    "continues an interrupted sweep without rerunning finished trials.")
    sweep.add_argument("scenarios", nargs="+", metavar="SCENARIO",
                       help="scenario files, shipped scenario names, or 'default'")
    sweep.add_argument("--seeds", default="0", help="seeds: '0-4', '0,2,5' or mixes (default 0)")
    sweep.add_argument("--variants", default="autospec",
                       help="comma-separated: autospec (refine), dirl (no refine), monolithic "
                            "(baseline); default autospec")
    sweep.add_argument("--backend", choices=["local", "ray", "serial"], default="local",
                       help="local: process pool on this machine (default); ray: one Ray task "
                            "per trial; serial: one by one in this process")
    sweep.add_argument("--address", default=None,
                       help="Ray cluster address (ray backend; default RAY_ADDRESS, else a new "
                            "local cluster)")
    sweep.add_argument("--workers", type=int, default=None,
                       help="parallel trials (local: at most the CPU count, default all CPUs; "
                            "ray: CPUs of the local cluster / tasks in flight)")
    sweep.add_argument("--search-workers", type=int, default=1,
                       help="processes each trial's search learns edges in (default 1; the "
                            "result does not depend on it)")
    sweep.add_argument("--out", default="runs/sweep", help="output folder (default runs/sweep)")
    sweep.add_argument("--resume", action="store_true",
                       help="continue the sweep in --out; finished trials are not rerun")
    sweep.add_argument("--no-plots", action="store_true", help="skip the comparison plots")
    sweep.set_defaults(func=_cmd_sweep)

    bench = sub.add_parser("bench", help="speed benchmarks (print a table, save JSON)")
    bench.add_argument("names", nargs="*", help=f"which ones (default all): {list(BENCHMARKS)}")
    bench.set_defaults(func=_cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    import logging

    logging.getLogger("torchrl").setLevel(logging.WARNING)  # its INFO lines drown the progress
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] | None = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 0
    return func(args)


if __name__ == "__main__":
    raise SystemExit(main())
