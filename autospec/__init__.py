"""AutoSpec: specification-guided RL with automatic SpectRL specification refinement.

The few names most users need::

    from autospec import load_scenario, run_scenario
    outcome = run_scenario(load_scenario("or_refine"), seed=0, out_dir="runs/or_refine")

    env = autospec.edge_env("or_refine", "start->MID1", num_envs=64)   # one edge, for TorchRL

and ``register_operator`` for a refinement operator of one's own.

Lower layers: :mod:`autospec.specs` (language, graphs, semantics), :mod:`autospec.envs`
(worlds, edge task), :mod:`autospec.trainers` (learners, evaluation), :mod:`autospec.refine`
(operators, soundness).
"""

from __future__ import annotations

from typing import Any

__all__ = ["load_scenario", "parse_scenario", "run_scenario", "Search", "SearchConfig",
           "World", "run_sweep", "edge_env", "EdgeTask", "WarmStart", "register_operator",
           "Rollouts"]

_LAZY = {
    "load_scenario": "autospec.scenario", "parse_scenario": "autospec.scenario",
    "run_scenario": "autospec.run", "Search": "autospec.search",
    "SearchConfig": "autospec.search", "World": "autospec.world", "run_sweep": "autospec.sweep",
    "edge_env": "autospec.one_edge", "EdgeTask": "autospec.edges", "WarmStart": "autospec.edges",
    "register_operator": "autospec.refine", "Rollouts": "autospec.refine",
}


def __getattr__(name: str) -> Any:  # lazy: `import autospec.specs` must not pull in torchrl
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'autospec' has no attribute {name!r}")


def _register_gymnasium() -> None:
    """``gymnasium.make("autospec/NineRooms-v0")`` and friends (``autospec.envs.gym``)."""
    from autospec.envs.gym import register_gymnasium

    register_gymnasium()


_register_gymnasium()
