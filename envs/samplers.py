"""Start-state samplers: where the episodes of an edge task begin.

A sampler is any callable ``(n, generator) -> Tensor[n, state_dim]``. Every base environment
of ``autospec.envs`` holds one (``env.set_start_sampler(s)``) and calls it in ``_reset`` for the
rows being reset, with the env's own ``torch.Generator`` — collectors never pass reset inputs,
so the start distribution belongs to the env. The samplers here draw on the generator's device
(an env on a GPU holds a generator there) and return states on it.
"""

from __future__ import annotations

import functools
import operator
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Callable, Protocol

import torch

from autospec.specs import Box, Region, SpecError

__all__ = ["StartSampler", "RegionSampler", "StateSetSampler", "FixedSampler",
           "NearTargetSampler", "StartSamplerSlot", "free_part"]


class StartSampler(Protocol):
    def __call__(self, n: int, generator: torch.Generator) -> torch.Tensor:
        """``n`` start states, shape ``[n, state_dim]``."""
        ...


@dataclass(frozen=True)
class RegionSampler:
    """Uniform over a region (rejection sampling); the region's dims must be ``0..D-1``."""

    region: Region
    state_dim: int

    def __post_init__(self) -> None:
        if tuple(self.region.dims) != tuple(range(self.state_dim)):
            raise SpecError(f"RegionSampler: region {self.region.describe()} is over dims "
                            f"{self.region.dims}, the state has dims 0..{self.state_dim - 1}")

    def __call__(self, n: int, generator: torch.Generator) -> torch.Tensor:
        if generator.device.type == "cpu":
            return self.region.sample(n, generator)
        # region sampling runs on the CPU: seed a CPU generator from the device's one
        seed = int(torch.randint(2**62, (), generator=generator, device=generator.device))
        return self.region.sample(n, torch.Generator().manual_seed(seed)).to(generator.device)


@dataclass(frozen=True, eq=False)
class StateSetSampler:
    """Uniform with replacement over a finite set of states (e.g. arrival states of an edge).

    ``sim_states`` (optional, ``[n, S]``, row for row with ``states``): the simulator's full
    state at each of them (an env's ``"sim_state"``, e.g. the arm's joint positions and
    velocities), which envs that can restore it read through :meth:`draw`."""

    states: torch.Tensor
    sim_states: torch.Tensor | None = None

    def __post_init__(self) -> None:
        if self.states.ndim != 2 or self.states.shape[0] == 0:
            raise SpecError(f"StateSetSampler needs a non-empty [n, d] tensor of states, got "
                            f"shape {tuple(self.states.shape)}")
        if self.sim_states is not None and (self.sim_states.ndim != 2 or
                                            self.sim_states.shape[0] != self.states.shape[0]):
            raise SpecError(f"StateSetSampler: sim_states must be [{self.states.shape[0]}, S], "
                            f"one row per state, got shape {tuple(self.sim_states.shape)}")

    def draw(self, n: int, generator: torch.Generator
             ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """``n`` states and, when known, their simulator states (the same rows)."""
        idx = torch.randint(self.states.shape[0], (n,), generator=generator,
                            device=generator.device)
        states = self.states.to(idx.device)[idx].to(torch.float32)
        sims = None if self.sim_states is None else self.sim_states.to(idx.device)[idx]
        return states, sims

    def __call__(self, n: int, generator: torch.Generator) -> torch.Tensor:
        return self.draw(n, generator)[0]


@dataclass(frozen=True, eq=False)
class FixedSampler:
    """Always the same state (useful in tests)."""

    state: torch.Tensor

    def __call__(self, n: int, generator: torch.Generator) -> torch.Tensor:
        return self.state.to(generator.device, torch.float32).expand(n, -1).clone()


@dataclass(frozen=True, eq=False)
class NearTargetSampler:
    """Uniform over the free, safe states outside the target that are at most ``radius`` from
    it under ``distance`` (rejection sampling from the free boxes, weighted by area).

    ``distance`` maps states ``[k, D]`` to their distance to the target ``[k]`` (the edge
    reward's own measure: the geodesic field, or the straight line); ``inf`` where the target
    cannot be reached. Exploring starts draw from it (``trainers/starts.py``)."""

    free_boxes: tuple[Box, ...]
    target: Region
    safety: Region
    distance: Callable[[torch.Tensor], torch.Tensor]
    radius: float

    def __post_init__(self) -> None:
        lo = torch.tensor([b.lo for b in self.free_boxes], dtype=torch.float64)
        hi = torch.tensor([b.hi for b in self.free_boxes], dtype=torch.float64)
        object.__setattr__(self, "_boxes", (lo, hi, (hi - lo).prod(-1)))  # once, not per reset

    def __call__(self, n: int, generator: torch.Generator) -> torch.Tensor:
        gen = generator
        if generator.device.type != "cpu":
            seed = int(torch.randint(2**62, (), generator=generator, device=generator.device))
            gen = torch.Generator().manual_seed(seed)
        lo, hi, area = self._boxes
        chunks, got = [], 0
        for _ in range(64):
            m = max(4 * n, 1024)
            box = torch.multinomial(area, m, replacement=True, generator=gen)
            x = (lo[box] + torch.rand(m, lo.shape[1], generator=gen, dtype=torch.float64)
                 * (hi[box] - lo[box])).to(torch.float32)
            d = self.distance(x)
            keep = ((d <= self.radius) & torch.isfinite(d) & self.safety.contains(x)
                    & ~self.target.contains(x))
            chunks.append(x[keep])
            got += int(keep.sum())
            if got >= n:
                break
        if got < n:
            raise SpecError(f"NearTargetSampler: only {got} of the draws lie within "
                            f"{self.radius:g} of the target in free, safe space")
        return torch.cat(chunks)[:n].to(generator.device)


def free_part(region: Region, free_boxes: Sequence[Box] | None) -> Region:
    """``region`` without the walls: its intersection with the union of ``free_boxes`` (a
    world's free space; ``None``: the world has no map and ``region`` is returned as it is).
    A region over several rooms covers the walls between them, where no episode may begin."""
    if not free_boxes:
        return region
    lo, hi = region.bounding_box()
    inside = (all(a <= x for a, x in zip(b.lo, lo)) and all(x <= c for c, x in zip(b.hi, hi))
              for b in free_boxes)
    if tuple(region.dims) == tuple(free_boxes[0].dims) and any(inside):
        return region      # inside one free box: nothing to cut, and it samples the same states
    return region & functools.reduce(operator.or_, free_boxes)


class StartSamplerSlot:
    """The start-sampler part of the base-env contract, shared by every AutoSpec base env.

    Subclasses set ``self._sampler`` in ``__init__`` and draw from it in ``_reset``.
    """

    _sampler: StartSampler
    state_dim: int

    def set_start_sampler(self, sampler: StartSampler) -> None:
        """Use ``sampler(n, generator) -> Tensor[n, state_dim]`` for the rows reset from now on."""
        if not callable(sampler):
            raise TypeError(f"{type(self).__name__}.set_start_sampler needs a callable "
                            f"(n, generator) -> Tensor[n, {self.state_dim}], got "
                            f"{type(sampler).__name__}")
        self._sampler = sampler

    @property
    def start_sampler(self) -> StartSampler:
        """The sampler resets draw from."""
        return self._sampler
