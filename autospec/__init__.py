"""AutoSpec: specification-guided RL with automatic SpectRL specification refinement.

The few names most users need::

    from autospec import load_scenario, run_scenario
    outcome = run_scenario(load_scenario("or_refine"), seed=0, out_dir="runs/or_refine")

Lower layers: :mod:`autospec.specs` (language, graphs, semantics), :mod:`autospec.envs`
(worlds, edge task), :mod:`autospec.trainers` (learners, evaluation), :mod:`autospec.refine`
(operators, soundness).
"""

from __future__ import annotations

from typing import Any

__all__ = ["load_scenario", "parse_scenario", "run_scenario", "Search", "SearchConfig",
           "World", "run_sweep"]

_LAZY = {
    "load_scenario": "autospec.scenario", "parse_scenario": "autospec.scenario",
    "run_scenario": "autospec.run", "Search": "autospec.search",
    "SearchConfig": "autospec.search", "World": "autospec.world", "run_sweep": "autospec.sweep",
}


def __getattr__(name: str) -> Any:  # lazy: `import autospec.specs` must not pull in torchrl
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'autospec' has no attribute {name!r}")
