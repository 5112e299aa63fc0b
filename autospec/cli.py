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

    bench = sub.add_parser("bench", help="speed benchmarks (print a table, save JSON)")
    bench.add_argument("names", nargs="*", help=f"which ones (default all): {list(BENCHMARKS)}")
    bench.set_defaults(func=_cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] | None = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 0
    return func(args)


if __name__ == "__main__":
    raise SystemExit(main())
