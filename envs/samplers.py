"""Start-state samplers: where the episodes of an edge task begin.

A sampler is any callable ``(n, generator) -> Tensor[n, state_dim]``. Every base environment
of ``autospec.envs`` holds one (``env.set_start_sampler(s)``) and calls it in ``_reset`` for the
rows being reset, with the env's own ``torch.Generator`` — collectors never pass reset inputs,
so the start distribution belongs to the env. The samplers here draw on the generator's device
(an env on a GPU holds a generator there) and return states on it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import torch

from autospec.specs import Region, SpecError

__all__ = ["StartSampler", "RegionSampler", "StateSetSampler", "FixedSampler",
           "StartSamplerSlot"]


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
    """Uniform with replacement over a finite set of states (e.g. arrival states of an edge)."""

    states: torch.Tensor

    def __post_init__(self) -> None:
        if self.states.ndim != 2 or self.states.shape[0] == 0:
            raise SpecError(f"StateSetSampler needs a non-empty [n, d] tensor of states, got "
                            f"shape {tuple(self.states.shape)}")

    def __call__(self, n: int, generator: torch.Generator) -> torch.Tensor:
        idx = torch.randint(self.states.shape[0], (n,), generator=generator,
                            device=generator.device)
        return self.states.to(idx.device)[idx].to(torch.float32)


@dataclass(frozen=True, eq=False)
class FixedSampler:
    """Always the same state (useful in tests)."""

    state: torch.Tensor

    def __call__(self, n: int, generator: torch.Generator) -> torch.Tensor:
        return self.state.to(generator.device, torch.float32).expand(n, -1).clone()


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
