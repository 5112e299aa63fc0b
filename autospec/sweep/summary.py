"""The sweep's tables: ``trials.csv``, and mean ± std per scenario and variant
(``summary.csv``, ``summary.md``)."""

from __future__ import annotations

import csv
import io
import os
import statistics
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from autospec.sweep.state import TrialRecord

__all__ = ["TRIAL_COLUMNS", "SUMMARY_COLUMNS", "summarize", "summary_markdown", "csv_text",
           "iter_rows"]

TRIAL_COLUMNS: tuple[str, ...] = (
    "scenario", "variant", "seed", "status", "attempts", "success_probability", "ci95_lo",
    "ci95_hi", "env_steps", "wall_time_s", "error", "run_dir")
"""Columns of ``trials.csv``."""

SUMMARY_COLUMNS: tuple[str, ...] = (
    "scenario", "variant", "trials", "done", "failed", "success_mean", "success_std",
    "env_steps_mean", "env_steps_std", "wall_time_s_mean", "wall_time_s_std")
"""Columns of ``summary.csv`` (``*_std``: sample standard deviation, empty below 2 trials)."""


def _mean_std(xs: list[float]) -> tuple[float | None, float | None]:
    if not xs:
        return None, None
    return statistics.fmean(xs), (statistics.stdev(xs) if len(xs) > 1 else None)


def summarize(records: Iterable[TrialRecord]) -> list[dict[str, Any]]:
    """Mean ± std per (scenario, variant) over the finished trials (order of first appearance)."""
    groups: dict[tuple[str, str], list[TrialRecord]] = {}
    for r in records:
        groups.setdefault((r.scenario, r.variant), []).append(r)
    rows = []
    for (scenario, variant), rs in groups.items():
        done = [r for r in rs if r.status == "done"]
        row: dict[str, Any] = {"scenario": scenario, "variant": variant, "trials": len(rs),
                               "done": len(done),
                               "failed": sum(r.status == "failed" for r in rs)}
        for key, attr in (("success", "success_probability"), ("env_steps", "env_steps"),
                          ("wall_time_s", "wall_time_s")):
            row[f"{key}_mean"], row[f"{key}_std"] = _mean_std(
                [float(getattr(r, attr)) for r in done])
        rows.append(row)
    return rows


def csv_text(rows: Iterable[Mapping[str, Any]], columns: Sequence[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in columns})
    return buf.getvalue()


def _pm(mean: float | None, std: float | None, fmt: str) -> str:
    if mean is None:
        return "–"
    return format(mean, fmt) + ("" if std is None else f" ± {format(std, fmt)}")


def summary_markdown(rows: list[dict[str, Any]]) -> str:
    """The summary as a Markdown table (mean ± sample std over finished trials)."""
    lines = ["| scenario | variant | done | success | env steps | wall time (s) |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        failed = f", {r['failed']} failed" if r["failed"] else ""
        lines.append(
            f"| {r['scenario']} | {r['variant']} | {r['done']}/{r['trials']}{failed} | "
            f"{_pm(r['success_mean'], r['success_std'], '.3f')} | "
            f"{_pm(r['env_steps_mean'], r['env_steps_std'], ',.0f')} | "
            f"{_pm(r['wall_time_s_mean'], r['wall_time_s_std'], '.1f')} |")
    return "\n".join(lines) + "\n"


def iter_rows(out_dir: str | os.PathLike) -> Iterator[dict[str, str]]:
    """The rows of ``OUT/trials.csv`` (strings, as :mod:`csv` reads them)."""
    with open(Path(out_dir) / "trials.csv", newline="") as f:
        yield from csv.DictReader(f)
