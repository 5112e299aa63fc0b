"""A world: what the search needs to know about an environment family.

The search never builds environments itself; it asks the world for base envs of a given batch
size and wraps them in edge tasks. A world is small and picklable-by-recipe, so sweeps can
rebuild it in worker processes from the scenario that described it.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any, Callable

import torch
from torchrl.envs import EnvBase

from autospec.envs.edge_task import EdgeReward
from autospec.envs.samplers import RegionSampler, StartSampler, StateSetSampler
from autospec.specs import Box, Region

__all__ = ["World", "sampler_fingerprint"]


@dataclass(frozen=True)
class World:
    """An environment family and its task horizons."""

    name: str
    """a short label (used in logs and results)"""
    make_base_env: Callable[[int], EnvBase]
    """``make_base_env(n)``: a base env with ``n`` copies (keys "state", "observation")"""
    initial: StartSampler
    """where episodes of the whole task begin (the source vertex's start states)"""
    state_dim: int
    """dimension of "state", the vector regions talk about"""
    edge_horizon: int = 20
    """steps allowed for one edge (DiRL: 20 in the rooms worlds)"""
    task_horizon: int = 150
    """steps allowed for the whole task by one policy (the monolithic baseline); the composed
    policy gets the sum of its path's edge horizons instead (``autospec/composed.py``)"""
    regions: tuple[tuple[str, Region], ...] = ()
    """named regions of the world, for drawings"""
    draw: Callable[..., Any] | None = None
    """``draw(ax, regions=..., trajectories=..., success=...)``: a picture of the world"""
    edge_reward: EdgeReward = EdgeReward()
    """the shaped reward of every edge task (the scenario's ``[reward]`` table)"""
    free_boxes: tuple[Box, ...] | None = None
    """boxes whose union is free space, for worlds that have such a map (the rooms worlds);
    lets the search skip edges whose target no path reaches (``edges.unreachable_reason``)"""
    max_step: float | None = None
    """the farthest one step can move the state (rooms: 1 unit), if bounded; with
    ``free_boxes`` it lets the search skip edges whose target lies farther along every path
    than ``edge_horizon`` steps can go"""
    max_copies: int | None = None
    """the most env copies one evaluation builds at once (None: one per episode). Worlds whose
    copies are costly simulators (PyBullet's arm: ~0.1 s and ~90 MB each) evaluate in rounds
    of this many copies (``autospec.trainers.evaluate.rollouts_in_rounds``)"""


def sampler_fingerprint(sampler: StartSampler) -> str:
    """A stable hash of what a start sampler draws from (part of an edge task's identity)."""
    h = hashlib.sha256()
    if isinstance(sampler, StateSetSampler):
        states = sampler.states.detach().to(torch.float32).contiguous().cpu()
        h.update(b"states")
        h.update(str(tuple(states.shape)).encode())
        h.update(states.numpy().tobytes())
        if sampler.sim_states is not None:
            h.update(b"sim")
            h.update(sampler.sim_states.detach().to(torch.float32).contiguous().cpu()
                     .numpy().tobytes())
    elif isinstance(sampler, RegionSampler):
        h.update(b"region")
        h.update(json.dumps(sampler.region.to_dict(), sort_keys=True).encode())
    else:
        h.update(repr(sampler).encode())
    return h.hexdigest()[:16]
