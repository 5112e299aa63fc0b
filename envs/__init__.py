"""Environments: the worlds, the edge task that turns one into an abstract edge's reach-avoid
task, its shaped reward, and the start-state samplers.

* worlds — :class:`RoomsEnv` (layouts :data:`NINE_ROOMS`, :data:`SIXTEEN_ROOMS`, ...),
  :class:`Point3DEnv`, :class:`PandaEnv` (PyBullet, the ``panda`` extra);
* the edge task — :func:`make_edge_env`, :class:`EdgeTaskTransform`, :class:`EdgeReward`,
  :class:`TargetFeatures`;
* samplers — :class:`RegionSampler`, :class:`StateSetSampler`, :class:`FixedSampler`;
* Gymnasium — :func:`register_gymnasium` (``gymnasium.make("autospec/NineRooms-v0")``).

``autospec.edge_env`` builds the edge env of a scenario's edge from these. Names load on
first use, so importing one module of the package does not import them all.
"""

from __future__ import annotations

from typing import Any

_LAZY = {
    "RoomsEnv": "rooms", "Point3DEnv": "point3d", "Point3DParams": "point3d",
    "PandaEnv": "panda", "PandaParams": "panda",
    "RoomsLayout": "layouts", "NINE_ROOMS": "layouts", "SIXTEEN_ROOMS": "layouts",
    "SIXTEEN_ROOMS_BLOCKED": "layouts", "LAYOUTS": "layouts", "get_layout": "layouts",
    "make_edge_env": "edge_task", "EdgeTaskTransform": "edge_task", "EdgeReward": "edge_task",
    "TargetFeatures": "edge_task",
    "StartSampler": "samplers", "RegionSampler": "samplers", "StateSetSampler": "samplers",
    "FixedSampler": "samplers",
    "register_gymnasium": "gym", "AutoSpecGymEnv": "gym",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
