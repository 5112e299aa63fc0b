"""Exploring starts: begin some training episodes where earlier training episodes have been.

Distance-shaped edge rewards have local optima at walls and in front of avoid regions: in
9 rooms, ``achieve R20 ensuring !R10`` asks for a detour around the centre of the room in
between, and a policy that mostly starts at R00 learns to stop in front of it long before it
ever finds the way round. Starting a fraction of the training episodes from states that
recent training episodes visited (safely) lets the policy learn the second half of the detour
from there, and the first half afterwards — a reverse curriculum that needs no knowledge of
the task. Evaluation is unaffected: it always starts from the edge's own start states, and
the early-stop success rate only counts training episodes that started there
(:meth:`ExploringStarts.issued_by_pool` tells them apart).

Where the policy stops short of an obstacle (lava on the way, say) the visited states never
pass it. In worlds with a map of their free space a share of the exploring starts is therefore
drawn uniformly from the free, safe states no farther from the target than the edge's own
start states (:class:`~autospec.envs.samplers.NearTargetSampler`): near the target episodes
succeed from the first batch on, and the critic learns the way back from there.

Randomness: every draw uses the generator the env passes to its start sampler, so runs stay
reproducible; the pool itself is filled deterministically (the newest states are kept).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs import Compose, EnvBase

from autospec.envs.samplers import StartSampler

__all__ = ["ExploringStarts"]


class ExploringStarts:
    """A start sampler that replaces a ``fraction`` of the draws of ``base`` by visited states.

    :param base: the edge's own start sampler.
    :param fraction: probability that one reset starts from the pool (once it is non-empty).
    :param pool_size: visited states kept (the newest ones).
    :param cells: 0 draws pool states uniformly; ``G > 0`` draws a *cell* uniformly first —
        the pool's bounding box cut into ``G`` cells per state dimension — then a state in it
        (Go-Explore's choice of where to restart): rarely visited places, such as the far end
        of a corridor in a maze, get as many restarts as the dead end the policy keeps
        returning to.
    """

    def __init__(self, base: StartSampler, fraction: float, pool_size: int = 8192,
                 cells: int = 0, near: StartSampler | None = None,
                 near_share: float = 0.0) -> None:
        if not 0.0 < fraction < 1.0:
            raise ValueError(f"ExploringStarts: fraction must lie in (0, 1), got {fraction}")
        if cells < 0:
            raise ValueError(f"ExploringStarts: cells must be >= 0, got {cells}")
        self.base = base
        self.fraction = float(fraction)
        self.pool_size = int(pool_size)
        self.cells = int(cells)
        self.near = near if near_share > 0 else None
        self.near_share = float(near_share)
        self.pool: torch.Tensor | None = None
        self._issued: torch.Tensor | None = None
        self._by_cell: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None

    @classmethod
    def install(cls, env: EnvBase, fraction: float, cells: int = 0,
                near_share: float = 0.0) -> "ExploringStarts | None":
        """Wrap the start sampler of ``env``'s base env (None when ``fraction`` is 0 or the env
        has no start sampler to wrap); ``near_share`` of the exploring starts come from near
        the target where the edge task can say where that is."""
        base_env = getattr(env, "base_env", env)
        if fraction <= 0.0 or not hasattr(base_env, "set_start_sampler"):
            return None
        near = None
        if near_share > 0:
            transform = getattr(env, "transform", None)
            for t in transform if isinstance(transform, Compose) else [transform]:
                if hasattr(t, "near_target_sampler"):
                    near = t.near_target_sampler(base_env)
        starts = cls(base_env.start_sampler, fraction, cells=cells, near=near,
                     near_share=near_share)
        base_env.set_start_sampler(starts)
        return starts

    def _draw_pool(self, k: int, generator: torch.Generator) -> torch.Tensor:
        """``k`` pool states: uniform over states, or over occupied cells then within one."""
        assert self.pool is not None
        if not self.cells:
            return self.pool[torch.randint(self.pool.shape[0], (k,), generator=generator)]
        if self._by_cell is None:
            self._by_cell = _group_by_cell(self.pool, self.cells)
        order, first, count = self._by_cell
        cell = torch.randint(first.shape[0], (k,), generator=generator)
        within = (torch.rand(k, generator=generator) * count[cell]).long()
        return self.pool[order[first[cell] + within.clamp(max=count[cell] - 1)]]

    def __call__(self, n: int, generator: torch.Generator) -> torch.Tensor:
        return self.draw(n, generator)[0]

    def draw(self, n: int, generator: torch.Generator
             ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """``n`` start states and the simulator states of those the base sampler drew, where
        it knows them (rows replaced by exploring starts get ``nan``: the env places them)."""
        base_draw = getattr(self.base, "draw", None)
        out, sims = base_draw(n, generator) if base_draw is not None else \
            (self.base(n, generator), None)
        out = out.clone()
        if self.pool is None and self.near is None:
            return out, sims
        rows = self._explore(out, n, generator)
        if sims is not None and rows is not None:
            sims = sims.clone().to(torch.float32)
            sims[rows] = float("nan")
        return out, sims

    def _explore(self, out: torch.Tensor, n: int, generator: torch.Generator
                 ) -> torch.Tensor | None:
        """Replace rows of ``out`` by exploring starts in place; the rows replaced."""
        u = torch.rand(n, generator=generator)
        pick = u < self.fraction
        near = pick & (u < self.fraction * self.near_share) if self.near is not None else None
        if near is not None:
            pick = pick & ~near
        if self.pool is None:
            pick = torch.zeros_like(pick)
        for rows, draw in ((pick, self._draw_pool), (near, self.near)):
            k = int(rows.sum()) if rows is not None else 0
            if k:
                drawn = draw(k, generator).to(out.device)
                out[rows] = drawn.to(out.dtype)
                issued = drawn if self._issued is None else torch.cat((self._issued, drawn))
                self._issued = issued[-self.pool_size:]
        return pick if near is None else pick | near

    def observe(self, data: TensorDictBase) -> None:
        """Add the safe, not yet successful next-states of a collected batch to the pool.

        States the step did not change (a refused step, e.g. against a wall) are left out: they
        add nothing new, and one of them may be an own start state, which must stay
        recognisable as such (:meth:`issued_by_pool`).
        """
        nxt = data["next"]
        dim = nxt["state"].shape[-1]
        moved = (data["state"] != nxt["state"]).reshape(-1, dim).any(-1)
        keep = ~(nxt["violated"] | nxt["success"]).reshape(-1) & moved
        states = nxt["state"].reshape(-1, dim)[keep]
        if states.shape[0]:
            pool = states if self.pool is None else torch.cat((self.pool, states))
            self.pool = pool[-self.pool_size:].clone()
            self._by_cell = None

    def issued_by_pool(self, states: torch.Tensor) -> torch.Tensor:
        """Which of ``states`` ``[k, D]`` (episode start states) came from the pool: ``[k]``."""
        if self._issued is None or states.shape[0] == 0:
            return torch.zeros(states.shape[0], dtype=torch.bool)
        return torch.isin(_row_keys(states), _row_keys(self._issued))


def _group_by_cell(pool: torch.Tensor, cells: int) -> tuple[torch.Tensor, torch.Tensor,
                                                             torch.Tensor]:
    """Pool rows sorted by grid cell (``cells`` per dim over the pool's bounding box): the
    sort order and, per occupied cell, its first position in that order and its row count."""
    lo, hi = pool.min(0).values, pool.max(0).values
    idx = ((pool - lo) / (hi - lo).clamp(min=1e-9) * cells).long().clamp(0, cells - 1)
    key = torch.zeros(pool.shape[0], dtype=torch.long)
    for j in range(pool.shape[1]):                # over state dims, not rows
        key = key * cells + idx[:, j]
    key, order = torch.sort(key, stable=True)
    _, count = torch.unique_consecutive(key, return_counts=True)
    first = torch.cumsum(count, 0) - count
    return order, first, count


_MIX = 0x9E3779B97F4A7C15 - 2**64  # odd 64-bit constant (as a signed int64)


def mix_columns(ints: torch.Tensor) -> torch.Tensor:
    """One int64 per row of an int64 tensor ``[..., D]`` (a wrapping multiply-add over the
    columns): rows are then matched or counted with sort-based ops instead of a pairwise
    comparison. Distinct rows collide with probability ~2^-64 per pair."""
    key = torch.zeros(ints.shape[:-1], dtype=torch.int64)
    for j in range(ints.shape[-1]):     # over state dims (2 or 3), not over rows
        key = key * _MIX + ints[..., j]
    return key


def _row_keys(states: torch.Tensor) -> torch.Tensor:
    """One int64 per row from the float32 bit patterns (see :func:`mix_columns`); a collision
    would only drop one episode from the early-stop count."""
    return mix_columns(states.to(torch.float32).contiguous().view(torch.int32).to(torch.int64))
