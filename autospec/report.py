"""The one-screen summary printed at the end of a run."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["print_summary", "format_summary"]


def format_summary(result: dict[str, Any], out: Path, figures: dict[str, Path] | None = None) -> str:
    """A compact, human-readable account of ``result`` (the result.json dict)."""
    lo, hi = result.get("success_ci95", [0.0, 0.0])
    variant = result.get("variant") or ("AutoSpec" if result.get("refine") else "DiRL")
    lines = [
        f"== {result['scenario']} | {variant} | seed {result['seed']} ==",
        f"end-to-end success (original spec): {result['success_probability']:.3f} "
        f"[{lo:.2f}, {hi:.2f}]",
        f"env steps: {result['env_steps']:,}   wall time: {result['wall_time_s']:.1f} s",
    ]
    if result.get("path"):
        lines.append(f"path: {' -> '.join(result['path'])}")
    edges = result.get("edges", [])
    if edges:
        lines.append(f"{'edge':<28} {'p':>6} {'steps':>10}  status")
        for e in edges:
            name = f"{e['source']} -> {e['target']}"
            lines.append(f"{name:<28} {e['success_probability']:>6.3f} {e['env_steps']:>10,}  "
                         f"{e.get('status', '')}")
    refs = result.get("refinements", [])
    if refs:
        lines.append("refinements:")
        for r in refs:
            score = "declined" if r.get("score") is None else f"{r['score']:.3f}"
            status = f"{score} accepted" if r.get("accepted") else score
            lines.append(f"  {r['operator']:<5} on {'->'.join(r['edge'])}: {status}"
                         + (f" ({r['reason']})" if r.get("reason") else ""))
    s = result.get("soundness")
    if s:
        lines.append(f"soundness: {s['violations']} violation(s) in {s['checked_trajectories']} "
                     f"checked trajectories; containments "
                     f"{'verified' if s.get('containments_ok', True) else 'FAILED'}")
    lines.append(f"results: {out / 'result.json'}")
    for name, p in (figures or {}).items():
        lines.append(f"figure {name}: {p}")
    return "\n".join(lines)


def print_summary(result: dict[str, Any], out: Path, figures: dict[str, Path] | None = None) -> None:
    print(format_summary(result, out, figures))
