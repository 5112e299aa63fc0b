"""Evaluation rollouts of one edge policy, as the refinement operators see them.

A :class:`Rollouts` value holds ``n`` episodes of an edge task as whole state sequences:

* ``states [n, T+1, D]`` — the episode's start state followed by the state after each step;
* ``mask [n, T+1]`` — the valid prefix of each row (``mask[:, 0]`` is always ``True``: the start
  state belongs to the episode; after the step that ended the episode the env kept simulating a
  fresh episode, whose states are masked out);
* ``success [n]`` — the episode reached the edge's target without violating its safety;
* ``violated [n]`` — the episode left the edge's safe region.

The number of steps of an episode is ``lengths = mask.sum(1) - 1``; its last valid state is
``states[i, lengths[i]]``. Everything is on the CPU in ``float64`` (hulls and SVMs are computed
with numpy/scipy/cvxpy anyway), so operators never care where the rollout was simulated.

:meth:`Rollouts.from_tensordict` reads TorchRL data of an edge env: a ``ReplayBuffer``
(``EvalResult.buffer``), the ``[n, T]`` episodes of ``EvalResult.episodes``, an
``env.rollout(...)`` output or a collector batch; :meth:`Rollouts.coerce` is the boundary every
refinement operator passes its ``rollouts`` argument through. :meth:`Rollouts.from_episodes`
reads the episode layout only (keys ``"state"``, ``("next", "state")``, ``"mask"``,
``"success"``, ``"violated"``); :meth:`Rollouts.synthetic` builds one from plain tensors for
tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Mapping, Union

import torch

from autospec.specs.errors import SpecError
from autospec.specs.regions import Region

if TYPE_CHECKING:
    from tensordict import TensorDictBase
    from torchrl.data import ReplayBuffer

__all__ = ["Rollouts", "RolloutError", "RolloutSource"]

RolloutSource = Union["Rollouts", "TensorDictBase", "ReplayBuffer"]
"""What a refinement operator accepts as its ``rollouts`` (see :meth:`Rollouts.coerce`)."""


class RolloutError(SpecError):
    """Rollouts of the wrong shape or content (the message names the offending field)."""


def _as_bool(x: Any, shape: tuple[int, ...], what: str) -> torch.Tensor:
    t = torch.as_tensor(x).detach().cpu()
    if t.ndim == len(shape) + 1 and t.shape[-1] == 1:  # torchrl's trailing singleton dim
        t = t.squeeze(-1)
    if tuple(t.shape) != shape:
        raise RolloutError(f"Rollouts.{what} must have shape {list(shape)}, got "
                           f"{list(t.shape)}")
    if t.dtype != torch.bool:
        if torch.is_floating_point(t) and not torch.all((t == 0) | (t == 1)):
            raise RolloutError(f"Rollouts.{what} must be boolean (0/1), got other values")
        t = t != 0
    return t


@dataclass(frozen=True, eq=False)
class Rollouts:
    """``n`` episodes of one edge task (see the module docstring for the layout).

    The constructor validates and normalises: tensors move to the CPU, ``states`` becomes
    ``float64``, flags become ``bool``; a mask that is not a prefix, a start state that is
    masked out, or a non-finite valid state raise :class:`RolloutError`.
    """

    states: torch.Tensor
    """``[n, T+1, D]`` start state, then the state after each step"""
    mask: torch.Tensor
    """``[n, T+1]`` bool, the valid prefix of each episode (``mask[:, 0]`` is ``True``)"""
    success: torch.Tensor
    """``[n]`` bool, the episode satisfied the edge (target reached, safety kept)"""
    violated: torch.Tensor
    """``[n]`` bool, the episode left the edge's safe region"""

    def __post_init__(self) -> None:
        states = torch.as_tensor(self.states).detach().cpu()
        if states.ndim != 3:
            raise RolloutError(f"Rollouts.states must have shape [episodes, time+1, dim], got "
                               f"{list(states.shape)}")
        n, T1, D = states.shape
        if T1 < 1 or D < 1:
            raise RolloutError(f"Rollouts.states needs at least one state and one dimension per "
                               f"episode, got shape {list(states.shape)}")
        states = states.to(torch.float64)
        mask = _as_bool(self.mask, (n, T1), "mask")
        if n and not bool(mask[:, 0].all()):
            bad = int((~mask[:, 0]).nonzero()[0, 0])
            raise RolloutError(f"Rollouts.mask[:, 0] must be True (the start state is part of "
                               f"every episode); episode {bad} masks it out")
        if T1 > 1 and bool((mask[:, 1:] & ~mask[:, :-1]).any()):
            bad = int((mask[:, 1:] & ~mask[:, :-1]).any(1).nonzero()[0, 0])
            raise RolloutError(f"Rollouts.mask must be a prefix (True then False) in every "
                               f"episode; episode {bad} is not")
        if not bool(torch.isfinite(states[mask]).all()):
            raise RolloutError("Rollouts.states has non-finite values inside the valid prefix")
        object.__setattr__(self, "states", states)
        object.__setattr__(self, "mask", mask)
        object.__setattr__(self, "success", _as_bool(self.success, (n,), "success"))
        object.__setattr__(self, "violated", _as_bool(self.violated, (n,), "violated"))

    # ------------------------------------------------------------------ constructors
    @staticmethod
    def from_episodes(td: Mapping[Any, Any]) -> "Rollouts":
        """From the ``[n, T]`` TensorDict of ``EvalResult.episodes``.

        ``states = cat(td["state"][:, :1], td["next", "state"])``; ``mask[:, 0] = True`` and
        ``mask[:, 1:] = td["mask"]``; ``success`` / ``violated`` are read at ``t = 0`` (they
        are per-episode flags repeated over time).
        """
        try:
            state, nxt = td["state"], td["next", "state"]
            step_mask, success, violated = td["mask"], td["success"], td["violated"]
        except KeyError as e:
            raise RolloutError(f"Rollouts.from_episodes: the episodes lack key {e.args[0]!r} "
                               f"(expected 'state', ('next', 'state'), 'mask', 'success', "
                               f"'violated' as produced by trainers.evaluate)") from None
        state, nxt = torch.as_tensor(state), torch.as_tensor(nxt)
        if state.ndim != 3 or nxt.shape != state.shape:
            raise RolloutError(f"Rollouts.from_episodes: 'state' {list(state.shape)} and "
                               f"('next', 'state') {list(nxt.shape)} must both be [n, T, D]")
        n, T, _ = state.shape
        step_mask = _as_bool(step_mask, (n, T), "mask (episodes)")
        mask = torch.cat([torch.ones(n, 1, dtype=torch.bool), step_mask], dim=1)
        flags = []
        for v in (success, violated):  # per-episode flags repeated over time: read t = 0
            v = torch.as_tensor(v).detach().cpu()
            flags.append(v[:, 0] if v.ndim >= 2 else v)
        return Rollouts(torch.cat([state[:, :1], nxt], dim=1), mask, flags[0], flags[1])

    @staticmethod
    def coerce(data: RolloutSource) -> "Rollouts":
        """``data`` as :class:`Rollouts`: unchanged if it is one, else
        :meth:`from_tensordict`; anything else raises ``TypeError``."""
        if isinstance(data, Rollouts):
            return data
        from tensordict import TensorDictBase
        from torchrl.data import ReplayBuffer

        if isinstance(data, (TensorDictBase, ReplayBuffer)):
            return Rollouts.from_tensordict(data)
        raise TypeError(f"a refinement operator needs rollouts of the edge: Rollouts, a "
                        f"TensorDict (env.rollout output, a collector batch, "
                        f"EvalResult.episodes) or a ReplayBuffer of them; got "
                        f"{type(data).__name__}")

    @staticmethod
    def from_tensordict(data: "TensorDictBase | ReplayBuffer") -> "Rollouts":
        """Episodes of an edge env from TorchRL data.

        * a ``ReplayBuffer``: its stored items (``EvalResult.buffer``: one episode per item),
          then as below;
        * a TensorDict with ``"mask"`` (``EvalResult.episodes``): :meth:`from_episodes`;
        * a collector batch (it has ``("collector", "traj_ids")``): every episode that began
          and ended inside the batch (``split_trajectories``; the start is recognised by its
          ``"step_count"`` of 0, when the env counts steps); episodes cut by the batch's ends
          are left out;
        * any other ``[n, T]`` (or ``[T]``) rollout, e.g. ``env.rollout(...)``: the episode
          that began at ``t = 0`` in each row (``trainers.evaluate.episode_view``).

        Outcomes are read from the edge task's per-step ``("next", "success")`` and
        ``("next", "violated")`` flags.
        """
        from torchrl.data import ReplayBuffer

        from autospec.trainers.evaluate import episode_view

        if isinstance(data, ReplayBuffer):
            if len(data) == 0:
                raise RolloutError("Rollouts.from_tensordict: the replay buffer is empty")
            data = data[:]
        td = data if data.batch_dims >= 2 else data.unsqueeze(0)
        if td.batch_dims != 2:
            raise RolloutError(f"Rollouts.from_tensordict: expected a [episodes, time] or "
                               f"[time] TensorDict, got batch size {list(data.batch_size)}")
        if "mask" in td.keys():
            return Rollouts.from_episodes(td)
        for key in (("next", "state"), ("next", "done"), ("next", "success"),
                    ("next", "violated")):
            if key not in td.keys(True):
                raise RolloutError(f"Rollouts.from_tensordict: the rollout lacks key {key!r} "
                                   f"(expected the data of an edge env, e.g. "
                                   f"autospec.edge_env(...).rollout(...))")
        if ("collector", "traj_ids") in td.keys(True):
            td = _whole_episodes(td)
        return Rollouts.from_episodes(episode_view(td))

    @staticmethod
    def synthetic(states: torch.Tensor, success: Any, *, lengths: Any = None,
                  mask: torch.Tensor | None = None, violated: Any = None) -> "Rollouts":
        """Plain constructor for tests: ``states [n, T+1, D]`` with optional ``lengths`` (steps
        per episode, ``1..T``) or ``mask``; ``violated`` defaults to all ``False``."""
        states = torch.as_tensor(states)
        if states.ndim != 3:
            raise RolloutError(f"Rollouts.synthetic: states must be [n, T+1, D], got "
                               f"{list(states.shape)}")
        n, T1, _ = states.shape
        if lengths is not None and mask is not None:
            raise RolloutError("Rollouts.synthetic: pass lengths or mask, not both")
        if lengths is not None:
            lengths = torch.as_tensor(lengths, dtype=torch.long).reshape(-1)
            if lengths.shape != (n,) or bool((lengths < 0).any() | (lengths > T1 - 1).any()):
                raise RolloutError(f"Rollouts.synthetic: lengths must be {n} step counts in "
                                   f"0..{T1 - 1}")
            mask = torch.arange(T1)[None, :] <= lengths[:, None]
        if mask is None:
            mask = torch.ones(n, T1, dtype=torch.bool)
        if violated is None:
            violated = torch.zeros(n, dtype=torch.bool)
        return Rollouts(states, mask, torch.as_tensor(success), torch.as_tensor(violated))

    # ------------------------------------------------------------------ sizes
    @property
    def n(self) -> int:
        """Number of episodes."""
        return int(self.states.shape[0])

    @property
    def state_dim(self) -> int:
        """``D``."""
        return int(self.states.shape[2])

    @property
    def lengths(self) -> torch.Tensor:
        """``[n]`` steps per episode (valid states minus one)."""
        return self.mask.sum(dim=1) - 1

    @property
    def n_success(self) -> int:
        return int(self.success.sum())

    @property
    def n_violated(self) -> int:
        return int(self.violated.sum())

    # ------------------------------------------------------------------ views
    @property
    def start_states(self) -> torch.Tensor:
        """``[n, D]`` first state of each episode."""
        return self.states[:, 0]

    @property
    def end_states(self) -> torch.Tensor:
        """``[n, D]`` last valid state of each episode."""
        return self.states[torch.arange(self.n), self.lengths]

    def _episodes(self, episodes: torch.Tensor | None) -> torch.Tensor:
        if episodes is None:
            return torch.ones(self.n, dtype=torch.bool)
        sel = torch.as_tensor(episodes).cpu()
        if sel.dtype != torch.bool or sel.shape != (self.n,):
            raise RolloutError(f"episode selection must be a bool tensor of shape [{self.n}], "
                               f"got {sel.dtype} {list(sel.shape)}")
        return sel

    def select(self, episodes: torch.Tensor) -> "Rollouts":
        """The sub-batch of the episodes selected by the bool tensor ``episodes [n]``."""
        sel = self._episodes(episodes)
        return Rollouts(self.states[sel], self.mask[sel], self.success[sel], self.violated[sel])

    def states_where(self, episodes: torch.Tensor | None = None,
                     region: Region | None = None) -> torch.Tensor:
        """``[m, D]`` every valid state of the selected episodes (default: all) that lies in
        ``region`` (default: anywhere), in episode-then-time order."""
        keep = self.mask & self._episodes(episodes)[:, None]
        if region is not None:
            keep = keep & region.contains(self.states)
        return self.states[keep]

    def last_k(self, k: int, episodes: torch.Tensor | None = None) -> torch.Tensor:
        """``[m, D]`` the last ``k`` valid states of each selected episode (all of them when an
        episode has fewer than ``k``)."""
        if int(k) < 1:
            raise RolloutError(f"last_k needs k >= 1, got {k}")
        t = torch.arange(self.states.shape[1])[None, :]
        last = self.lengths[:, None]
        keep = self.mask & (t > last - int(k)) & self._episodes(episodes)[:, None]
        return self.states[keep]

    def midpoints(self, episodes: torch.Tensor | None = None) -> torch.Tensor:
        """``[m, D]`` the state at index ``len // 2`` of each selected episode, where ``len``
        is its number of valid states (AddRefine's ``ζ_i[len(ζ_i)/2]``)."""
        sel = self._episodes(episodes)
        idx = (self.lengths + 1) // 2
        return self.states[torch.arange(self.n), idx][sel]

    def summary(self) -> dict[str, int]:
        """JSON-ready counts."""
        return {"episodes": self.n, "successes": self.n_success, "violations": self.n_violated,
                "valid_states": int(self.mask.sum())}

    def __repr__(self) -> str:
        return (f"Rollouts(n={self.n}, T={self.states.shape[1] - 1}, D={self.state_dim}, "
                f"successes={self.n_success}, violations={self.n_violated})")


def _whole_episodes(batch: "TensorDictBase") -> "TensorDictBase":
    """The episodes of a collector batch that began and ended inside it, one per row
    (``[k, L]``, padding marked done so that ``episode_view`` masks it)."""
    from torchrl.collectors.utils import split_trajectories

    split = split_trajectories(batch)
    valid = split["collector", "mask"]
    done = split["next", "done"].reshape(valid.shape) & valid
    keep = done.any(dim=1)
    if "step_count" in split.keys():
        keep &= split["step_count"][:, 0].reshape(-1) == 0
    if not bool(keep.any()):
        raise RolloutError("Rollouts.from_tensordict: the collector batch holds no whole "
                           "episode (none began and ended inside it); collect more frames per "
                           "batch")
    split = split[keep]
    ended = split["next", "done"] | ~split["collector", "mask"].reshape(
        split["next", "done"].shape)
    split["next", "done"] = ended
    return split
