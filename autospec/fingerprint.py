"""What defines a run, as flat ``{"table.key": value}`` data that a resume compares.

A run's fingerprint holds the scenario file's parsed content (every table but ``[search]``
and ``[train]``, whose every resolved value is taken from the configs instead, defaults
included), the run's seed and variant, and the package version. Settings that do not change
what is learned (:data:`NOT_IDENTITY`) are left out, so ``--workers`` or a progress bar can
differ between a run and its resume.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

__all__ = ["NOT_IDENTITY", "package_version", "scenario_fingerprint", "run_fingerprint",
           "fingerprint_diff"]

NOT_IDENTITY = frozenset({"progress_bar", "num_threads", "workers"})
"""config keys that change how fast a run goes, never what it learns"""

_NOT_CONTENT = ("description", "search", "train")


def package_version() -> str:
    """The installed ``autospec`` version ("unknown" outside an installation)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("autospec")
    except PackageNotFoundError:
        return "unknown"


def _flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping) and v:
            flat.update(_flatten(v, f"{name}."))
        else:
            flat[name] = v
    return flat


def _identity(config: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in config.items() if k not in NOT_IDENTITY}


def scenario_fingerprint(scenario: Any, search: Any = None) -> dict[str, Any]:
    """The fingerprint of ``scenario`` (a :class:`~autospec.scenario.Scenario`) with search
    configuration ``search`` (default: the scenario's), as JSON-plain values."""
    search = scenario.search if search is None else search
    content = {k: v for k, v in scenario.raw.items() if k not in _NOT_CONTENT}
    data = {"autospec": package_version(), "scenario": content,
            "search": _identity(search.to_dict()), "train": _identity(scenario.train.to_dict())}
    return json.loads(json.dumps(_flatten(data), default=str))


def run_fingerprint(scenario: Any, search: Any, seed: int) -> dict[str, Any]:
    """:func:`scenario_fingerprint` plus the run's seed (the variant is ``search.refine``)."""
    return {**scenario_fingerprint(scenario, search), "seed": seed}


def fingerprint_diff(before: Mapping[str, Any], now: Mapping[str, Any]) -> list[str]:
    """``["search.edge_budget: 2000 -> 8000", ...]`` for every key whose value differs."""
    missing = object()
    lines = []
    for key in sorted(set(before) | set(now)):
        a, b = before.get(key, missing), now.get(key, missing)
        if a != b:
            show = (lambda v: "(absent)" if v is missing else json.dumps(v))
            lines.append(f"{key}: {show(a)} -> {show(b)}")
    return lines
