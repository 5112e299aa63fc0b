"""The ``autospec`` command line."""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
from pathlib import Path
from typing import Any, Callable

from autospec.tracking import LOGGERS

__all__ = ["main"]

MAX_SEED = 2**32 - 1
"""the largest run seed (seeds are 32-bit: every random draw of a run derives from one)"""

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


def _seed(text: str) -> int:
    """``--seed``: an integer in [0, MAX_SEED] (argparse reports the error, exit 2)."""
    try:
        seed = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if not 0 <= seed <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"must lie in [0, {MAX_SEED}], got {seed}")
    return seed


def _fail(command: str, message: Any) -> int:
    print(f"autospec {command}: {message}", file=sys.stderr)
    return 2


def _load(args: argparse.Namespace, command: str):
    """The scenario named on the command line, or None after printing why it cannot load."""
    from autospec.scenario import load_scenario
    from autospec.specs import SpecError

    try:
        return load_scenario(args.scenario, seed=args.seed,
                             learner=getattr(args, "learner", None))
    except SpecError as e:
        _fail(command, e)
        return None


def _out_problem(out: Path) -> str | None:
    """Why ``out`` cannot be an output folder (a file, unwritable), or None; creates nothing."""
    probe = out
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        return f"--out {out}: {probe} is a file, not a folder"
    if not os.access(probe, os.W_OK | os.X_OK):
        return f"--out {out}: {probe} is not writable"
    return None


def _make_out(out: Path) -> str | None:
    """Create the output folder; why it cannot be, or None."""
    problem = _out_problem(out)
    if problem is None:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            problem = f"--out {out}: cannot create it ({e.strerror or e})"
    return problem


def _resumable(out: Path, resume: bool) -> str | None:
    """Why the run cannot start in ``out`` (an earlier run without --resume, a corrupt
    run.json with it), or None."""
    state = out / "run.json"
    if not state.exists():
        return None
    if not resume:
        return f"{out} already holds a run; pass --resume to continue it or choose another --out"
    try:
        info = json.loads(state.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        return (f"{state} is corrupt ({e}); it cannot be resumed: move it away to start "
                f"afresh, or choose another --out")
    if not isinstance(info, dict):
        return f"{state} is corrupt (not a JSON object); it cannot be resumed"
    return None


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _cmd_run(args: argparse.Namespace) -> int:
    from autospec.report import print_summary
    from autospec.run import RunExistsError, check_run_folder
    from autospec.tracking import run_tracker

    scenario = _load(args, "run")
    if scenario is None:
        return 2
    import dataclasses

    if sys.stderr.isatty():  # progress bars for people, not for logs
        scenario = dataclasses.replace(scenario, train=scenario.train.replace(progress_bar=True))
    workers = args.workers if args.workers is not None else scenario.search.workers
    if workers < 1:
        return _fail("run", f"--workers must be >= 1, got {workers}")
    if workers > _cpu_count():
        print(f"autospec run: warning: {workers} workers on {_cpu_count()} CPUs; using "
              f"{_cpu_count()}", file=sys.stderr)
        workers = _cpu_count()
    scenario = dataclasses.replace(scenario, search=dataclasses.replace(
        scenario.search, workers=workers))
    if args.baseline == "monolithic" and scenario.learner_name != "ppo":
        return _fail("run", f"the monolithic baseline trains with PPO; the scenario's learner "
                            f"is {scenario.learner_name!r} (drop --learner or [train] learner)")
    refine = False if args.no_refine else scenario.search.refine
    variant = "monolithic" if args.baseline == "monolithic" else \
        ("autospec" if refine else "dirl")
    out = Path(args.out) if args.out else _default_out(scenario.name, args.seed, variant)
    problem = _out_problem(out) or _resumable(out, args.resume) or _make_out(out)
    if problem:
        return _fail("run", problem)
    if args.baseline != "monolithic":
        try:  # a refused run writes nothing, not even the tracker's files
            check_run_folder(scenario, out, seed=args.seed, refine=refine, resume=args.resume)
        except RunExistsError as e:
            return _fail("run", str(e))
    tracker = run_tracker(args.logger, out, scenario, variant, args.seed)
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
                                   out_dir=out, resume=args.resume, metrics=tracker.scalar,
                                   events=tracker.event, progress_bar=True)
            figures = run_figures(outcome, scenario)
            result = outcome.result
        tracker.images(figures, result["env_steps"])
    except RunExistsError as e:
        return _fail("run", e)
    except KeyboardInterrupt:
        print(f"autospec run: interrupted; the state is saved in {out}; continue with "
              f"--resume", file=sys.stderr)
        return 130
    finally:
        tracker.close()
    print_summary(result, out, figures)
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    if args.format:
        from autospec.scenario_reference import reference_markdown

        print(reference_markdown(), end="")
        return 0
    if args.scenario is None:
        return _fail("show", "name a scenario (or pass --format for the file format)")
    from autospec.plots import show_scenario

    scenario = _load(args, "show")
    if scenario is None:
        return 2
    out = Path(args.out) if args.out else Path("runs") / scenario.name / "show"
    problem = _make_out(out)
    if problem:
        return _fail("show", problem)
    for line in show_scenario(scenario, out):
        print(line)
    return 0


def _result_problem(run_dir: Path) -> str | None:
    """Why ``run_dir`` holds no readable result.json, or None."""
    path = run_dir / "result.json"
    if not path.is_file():
        return f"{run_dir} has no result.json (is the run finished?)"
    from autospec.result import ResultError, RunResult

    try:
        RunResult.load(path)
    except (OSError, ResultError) as e:
        return f"{path} is corrupt ({e})" if isinstance(e, OSError) else str(e)
    return None


def _cmd_plot(args: argparse.Namespace) -> int:
    from autospec.plots import compare_runs

    dirs = [Path(d) for d in args.dirs]
    problem = next((p for p in map(_result_problem, dirs) if p), None) or \
        _out_problem(Path(args.out))
    if problem:
        return _fail("plot", problem)
    try:
        paths = compare_runs(dirs, Path(args.out))
    except (KeyError, TypeError, ValueError) as e:  # a result.json of the wrong shape
        return _fail("plot", f"cannot plot these results ({type(e).__name__}: {e})")
    for p in paths:
        print(f"wrote {p}")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from autospec.specs import SpecError
    from autospec.sweep import SweepError, parse_seeds, parse_variants, run_sweep

    from autospec.scenario import find_scenario, read_scenario_file

    problem = _out_problem(Path(args.out))
    if problem:
        return _fail("sweep", problem)
    try:
        for name in args.scenarios:  # a folder or a binary file: a clear error, not a traceback
            path = find_scenario(name)
            if path is not None:
                read_scenario_file(path)
        seeds = parse_seeds(args.seeds)
        variants = parse_variants(args.variants)
        outcome = run_sweep(args.scenarios, seeds=seeds, variants=variants, backend=args.backend,
                            address=args.address, workers=args.workers, out_dir=Path(args.out),
                            resume=args.resume, plots=not args.no_plots,
                            search_workers=args.search_workers, logger=args.logger,
                            learner=args.learner)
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
    if not (root / "benchmarks" / "__init__.py").exists():
        print("autospec bench: the benchmarks are repo-only (benchmarks/ of a source checkout, "
              "not in an installed package); run it from a checkout's editable install",
              file=sys.stderr)
        return 2
    if str(root) not in sys.path:  # benchmarks/ lives beside the package in a checkout
        sys.path.insert(0, str(root))
    for name in names:
        print(f"== {name} ==")
        module = importlib.import_module(BENCHMARKS[name])
        module.main([])
    return 0


def _learner_flag(command: argparse.ArgumentParser) -> None:
    from autospec.trainers.config import LEARNER_CONFIGS

    command.add_argument("--learner", choices=sorted(LEARNER_CONFIGS), default=None,
                         help="the edge learner, overriding the file's [train] learner "
                              "(default: the file's, else the world's)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="autospec",
        description="Specification-guided RL with automatic SpectRL refinement (AutoSpec).")
    parser.add_argument("-v", "--verbose", action="store_true",
                        help="also print TorchRL's INFO lines (quiet by default)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    demo = sub.add_parser("demo", help="run the default scenario (the shipped or_refine) end "
                                       "to end")
    demo.add_argument("--out", default="runs/demo", help="output folder (default runs/demo)")
    demo.set_defaults(func=_cmd_demo)

    run = sub.add_parser("run", help="run AutoSpec (or DiRL, or a baseline) on a scenario")
    run.add_argument("scenario", help="a scenario file, a shipped scenario name, or 'default'")
    run.add_argument("--seed", type=_seed, default=0,
                     help=f"run seed in [0, {MAX_SEED}] (and the gridworld100 instance)")
    run.add_argument("--no-refine", action="store_true", help="plain DiRL: no refinement")
    run.add_argument("--baseline", choices=["monolithic"], default=None,
                     help="run a baseline instead of the graph search")
    run.add_argument("--out", default=None,
                     help="run folder (default runs/<scenario>/<variant>-seed<N>)")
    run.add_argument("--logger", choices=LOGGERS, default="csv",
                     help="experiment tracker (wandb runs offline unless configured)")
    run.add_argument("--resume", action="store_true",
                     help="continue a run in --out from its last learned edge")
    run.add_argument("--workers", type=int, default=None,
                     help="processes that learn edges ahead of the search, one core each, at "
                          "most the CPU count (default: the scenario's [search].workers); "
                          "same result")
    _learner_flag(run)
    run.set_defaults(func=_cmd_run)

    show = sub.add_parser("show", help="draw a scenario's abstract graph and layout (no "
                                       "training), or print the scenario file format")
    show.add_argument("scenario", nargs="?", default=None)
    show.add_argument("--seed", type=_seed, default=0)
    show.add_argument("--out", default=None)
    show.add_argument("--format", action="store_true",
                      help="print the scenario file format's reference (every table and key)")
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
    _learner_flag(sweep)
    sweep.add_argument("--resume", action="store_true",
                       help="continue the sweep in --out; finished trials are not rerun")
    sweep.add_argument("--no-plots", action="store_true", help="skip the comparison plots")
    sweep.add_argument("--logger", choices=LOGGERS, default="csv",
                       help="each trial's experiment tracker (wandb: one run per trial, "
                            "grouped by the sweep folder's name; offline unless configured)")
    sweep.set_defaults(func=_cmd_sweep)

    bench = sub.add_parser("bench", help="speed benchmarks (print a table, save JSON; repo-only: "
                                         "needs a source checkout)")
    bench.add_argument("names", nargs="*", help=f"which ones (default all): {list(BENCHMARKS)}")
    bench.set_defaults(func=_cmd_bench)
    for command in sub.choices.values():  # -v after the command too
        command.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS,
                             help="also print TorchRL's INFO lines (quiet by default)")
    return parser


def main(argv: list[str] | None = None) -> int:
    from autospec.progress import set_console_level

    parser = build_parser()
    args = parser.parse_args(argv)
    set_console_level(args.verbose)
    func: Callable[[argparse.Namespace], int] | None = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 0
    try:
        return func(args)
    except KeyboardInterrupt:  # outside a run's own handler (loading, drawing): nothing to keep
        print(f"autospec {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:    # the reader went away (`autospec show ... | head`): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    raise SystemExit(main())
