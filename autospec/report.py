"""The one-screen summary printed at the end of a run."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from autospec.result import RunResult

__all__ = ["print_summary", "format_summary"]


def format_summary(result: RunResult | Mapping[str, Any], out: Path,
                   figures: dict[str, Path] | None = None) -> str:
    """A compact, human-readable account of ``result`` (a :class:`RunResult`, or the
    result.json dict it reads from)."""
    r = result if isinstance(result, RunResult) else RunResult.from_json(result)
    lo, hi = r.success_ci95
    variant = r.variant or ("AutoSpec" if r.refine else "DiRL")
    lines = [
        f"== {r.scenario} | {variant} | seed {r.seed} ==",
        f"end-to-end success (original spec): {r.success_probability:.3f} [{lo:.2f}, {hi:.2f}]",
        f"env steps: {r.env_steps:,}   wall time: {r.wall_time_s:.1f} s"
        + (f" over {r.sessions} sessions (+{r.reload_eval_steps:,} steps re-evaluating "
           f"reloaded edges)" if r.sessions > 1 else ""),
    ]
    if r.path:
        lines.append(f"path: {' -> '.join(r.path)}")
    if r.edges:
        lines.append(f"{'edge':<28} {'p':>6} {'steps':>10}  status")
        for e in r.edges:
            name = f"{e['source']} -> {e['target']}"
            lines.append(f"{name:<28} {e['success_probability']:>6.3f} {e['env_steps']:>10,}  "
                         f"{e.get('status', '')}")
    if r.refinements:
        lines.append("refinements:")
        for a in r.refinements:
            score = "declined" if a.get("score") is None else f"{a['score']:.3f}"
            status = f"{score} accepted" if a.get("accepted") else score
            lines.append(f"  {a['operator']:<5} on {'->'.join(a['edge'])}: {status}"
                         + (f" ({a['reason']})" if a.get("reason") else ""))
    for c in r.retrained_checkpoints:
        lines.append(f"learned again: {c['file']} ({c['reason']})")
    s = r.soundness
    if s:
        lines.append(f"soundness: {s['violations']} violation(s) in {s['checked_trajectories']} "
                     f"checked trajectories; containments "
                     f"{'verified' if s.get('containments_ok', True) else 'FAILED'}")
    lines.append(f"results: {out / 'result.json'}")
    for name, p in (figures or {}).items():
        lines.append(f"figure {name}: {p}")
    return "\n".join(lines)


def print_summary(result: RunResult | Mapping[str, Any], out: Path,
                  figures: dict[str, Path] | None = None) -> None:
    print(format_summary(result, out, figures))
