"""What a search run hands back: :class:`RunOutcome`, shared by the runner and the figures.

It lives apart from :mod:`autospec.run` so that readers of a run (:mod:`autospec.plots`) can
name its type without importing the runner.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from autospec.specs.graph import AbstractGraph

if TYPE_CHECKING:
    from autospec.composed import ComposedResult
    from autospec.result import RunResult
    from autospec.search import Search

__all__ = ["RunOutcome"]


@dataclass
class RunOutcome:
    """What :func:`~autospec.run.run_scenario` returns (``result`` is what result.json holds)."""

    result: RunResult
    out_dir: Path
    graph: AbstractGraph
    path: tuple[str, ...] | None
    composed: ComposedResult | None
    search: Search
    progress: list[dict[str, Any]] = field(default_factory=list)
