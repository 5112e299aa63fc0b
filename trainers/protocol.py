"""The contract between the search and a policy learner.

The search learns one policy per abstract-graph edge. It does not care how: anything with a
``train`` method of the shape below plugs in (:class:`~autospec.trainers.ppo.PPOLearner` and
:class:`~autospec.trainers.sac.SACLearner` are two). A user with their own TorchRL stack
writes a class like::

    class MyLearner:
        def train(self, make_env, budget, generator) -> TrainResult:
            env = make_env(64)                       # the edge env, 64 parallel copies
            env.set_seed(int(torch.randint(2**31 - 1, (), generator=generator)))
            ...                                      # learn for at most ~budget env frames
            return TrainResult(policy, curve, env_steps)

        def build_policy(self, obs_dim, action_dim) -> TensorDictModule: ...

Conventions every learner follows:

* ``make_env(num_envs)`` builds the edge env (a TorchRL ``EnvBase``) with ``num_envs``
  parallel copies: keys ``"observation"`` (agent input), ``"state"``, ``"action"`` in
  ``[-1, 1]^A``, ``"reward"``, ``"done"``/``"terminated"``/``"truncated"`` and the bool flags
  ``("next", "success")``, ``("next", "violated")``.
* ``budget`` is in env frames (one frame = one copy stepped once). A learner may stop early
  and may round up to a whole batch; it reports what it used in ``TrainResult.env_steps``.
* All randomness comes from ``generator``: seed torch (inside ``torch.random.fork_rng``)
  and the env (``env.set_seed``) from draws of it, so equal generators give equal results.
* Devices: the env decides where its tensors live (``env.device``). A learner may train on
  another one (``PPOConfig.device``: the networks, the collector's policy and the loss there;
  batches cross over once per update) and hands the policy back on the env's device.
* The returned policy maps ``"observation" -> "action"`` on any batch, samples when the
  exploration type is RANDOM and is deterministic under
  ``set_exploration_type(ExplorationType.DETERMINISTIC)`` (evaluation).
* Weights travel as a ``state_dict``: ``save_policy`` writes one, ``load_policy`` rebuilds
  the module with ``learner.build_policy(obs_dim, action_dim)`` and loads it with
  ``torch.load(weights_only=True)``.
* Warm starts (optional): with ``[search] warm_start`` the search calls
  ``train(make_env, budget, generator, init=weights)``, ``weights`` being the ``state_dict``
  of a policy this learner returned for another edge of the same world; the learner starts
  from them. Learners without an ``init`` keyword are never called with one unless that
  option is set.
"""

from __future__ import annotations

import copy
import os
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Protocol, runtime_checkable

import torch
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.envs import EnvBase

from .config import ConfigError

__all__ = ["CurvePoint", "TrainResult", "EdgeLearner", "SeededLearner", "MakeEnv", "OnBatch", "save_policy",
           "load_policy", "load_init", "env_dims", "draw_seed", "torch_threads", "seeded_torch",
           "seeded_env",
           "resolve_device", "DEVICES",
           "env_device", "same_device", "on_device", "make_collector", "copies_per_call"]

MakeEnv = Callable[[int], EnvBase]
"""``make_env(num_envs) -> EnvBase``: builds the edge env with that many parallel copies.
A factory may carry a ``max_copies`` attribute (see :func:`copies_per_call`)."""


def copies_per_call(make_env: object, n: int) -> int:
    """How many copies an evaluation of ``n`` episodes builds at once: ``n``, or fewer where
    the factory (or the :class:`~autospec.world.World`) has a ``max_copies`` (worlds whose
    copies are costly simulators, such as PyBullet's, evaluate in rounds of that many)."""
    cap = getattr(make_env, "max_copies", None)
    return n if cap is None else max(1, min(n, int(cap)))

OnBatch = Callable[["CurvePoint", TensorDictModule], "bool | None"]
"""Optional learner hook ``on_batch(point, policy)``, called after each collected batch with
its curve point and the policy that collected it (e.g. to evaluate it every k frames). Its
time is excluded from ``wall_time_s``; it must not draw from torch's global RNG unforked.
Returning True asks the learner to stop after this batch (``PPOLearner`` honours it: a
benchmark stops at a target success rate)."""


@dataclass(frozen=True)
class CurvePoint:
    """One point of a learning curve, taken after a collected batch."""

    env_steps: int
    """env frames simulated so far (all copies, including this batch)"""
    wall_time_s: float
    """seconds since ``train`` began"""
    success_rate: float | None
    """success rate of the training episodes that finished in this batch (None: none did).
    Noisy with short batches: the copies start in step, so one batch may see mostly the quick
    successes and the next mostly the horizon time-outs"""
    episodes: int
    """training episodes that finished in this batch"""
    window_success_rate: float | None = None
    """success rate of the last ``early_stop_window`` finished training episodes (smoother)"""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {"env_steps": self.env_steps, "wall_time_s": self.wall_time_s,
                "success_rate": self.success_rate, "episodes": self.episodes,
                "window_success_rate": self.window_success_rate}


@dataclass
class TrainResult:
    """What a learner hands back for one edge."""

    policy: TensorDictModule
    """maps ``"observation"`` -> ``"action"``; deterministic under ExplorationType.DETERMINISTIC"""
    curve: list[CurvePoint] = field(default_factory=list)
    """learning curve, one point per collected batch"""
    env_steps: int = 0
    """every env frame simulated while training"""
    wall_time_s: float = 0.0
    """seconds spent in ``train``"""
    stopped_early: bool = False
    """True when the early-stop success target was reached before the budget ran out"""
    info: dict[str, Any] = field(default_factory=dict)
    """learner-specific extras (e.g. last losses), JSON-ready"""


@runtime_checkable
class EdgeLearner(Protocol):
    """Anything that learns an edge policy from an env factory, a frame budget and a generator."""

    def train(self, make_env: MakeEnv, budget: int, generator: torch.Generator) -> TrainResult:
        """Learn a policy for the edge env built by ``make_env``, using about ``budget`` frames
        (learners that support warm starts take an extra ``init`` keyword: see above)."""
        ...

    def build_policy(self, obs_dim: int, action_dim: int) -> TensorDictModule:
        """A fresh (untrained) policy module of the architecture ``train`` returns."""
        ...


class SeededLearner:
    """The public ``train`` shared by the learners here: resolve ``config.device``, seed
    torch's global RNG from ``generator`` inside ``fork_rng`` (:func:`seeded_torch`, so the
    caller's RNG state is untouched) with ``config.num_threads`` threads, and run the
    learner's ``_train``."""

    config: Any

    def train(self, make_env: MakeEnv, budget: int, generator: torch.Generator, *,
              init: dict[str, torch.Tensor] | None = None) -> TrainResult:
        """Learn on ``make_env(config.num_envs)`` for ``budget`` frames (rounded up to a
        batch); ``init``: warm-start actor weights. The networks run on ``config.device``;
        the env keeps its own device and the returned policy is on it."""
        device = resolve_device(self.config.device)
        with seeded_torch(generator, self.config.num_threads, device):
            return self._train(make_env, budget, generator, init, device)

    def _train(self, make_env: MakeEnv, budget: int, generator: torch.Generator,
               init: dict[str, torch.Tensor] | None, device: torch.device) -> TrainResult:
        raise NotImplementedError


def load_init(actor: torch.nn.Module, init: dict[str, torch.Tensor] | None,
              keep: tuple[str, ...] = ()) -> None:
    """Load warm-start weights ``init`` into ``actor`` (nothing when None), except the entries
    named ``keep`` (the last component of the state-dict name; e.g. the observation scaler's
    buffers, built for this edge's env).

    :raises ValueError: when ``init`` does not fit ``actor``'s architecture (names the keys).
    """
    if init is None:
        return
    own = actor.state_dict()
    weights = {k: (own[k] if k in own and k.rsplit(".", 1)[-1] in keep else v)
               for k, v in init.items()}
    missing, unexpected = set(own) - set(weights), set(weights) - set(own)
    if missing or unexpected:
        raise ValueError(f"warm start: the weights do not fit this policy (missing "
                         f"{sorted(missing)}, unexpected {sorted(unexpected)})")
    try:
        actor.load_state_dict(weights)
    except RuntimeError as e:
        raise ValueError(f"warm start: the weights do not fit this policy ({e})") from None


def env_dims(env: EnvBase) -> tuple[int, int]:
    """``(obs_dim, action_dim)`` of an edge env (last dims of ``"observation"`` and the action)."""
    return int(env.observation_spec["observation"].shape[-1]), int(env.action_spec.shape[-1])


def draw_seed(generator: torch.Generator) -> int:
    """A 31-bit seed drawn from ``generator`` (for torch, an env, a sampler)."""
    return int(torch.randint(2**31 - 1, (), generator=generator))


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run the block with ``torch.set_num_threads(n)`` and restore the old value (``n <= 0``:
    leave it). Small batched MLPs are fastest on one thread; on a busy machine more
    threads lose time handing work between them."""
    old = torch.get_num_threads()
    if n > 0:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


DEVICES = ("auto", "cpu", "cuda")
"""the values of a learner's ``device`` setting (``"cuda:K"`` picks one GPU)"""


def resolve_device(name: str, where: str = "[train] device") -> torch.device:
    """The torch device a learner's ``device`` setting names: ``"auto"`` is CUDA where
    ``torch.cuda.is_available()``, else the CPU.

    :raises ConfigError: for another name, or for CUDA on a machine without it (naming
        ``where``).
    """
    if not isinstance(name, str) or not (name in DEVICES or name.startswith("cuda:")):
        raise ConfigError(f"{where}: must be one of {list(DEVICES)} (or 'cuda:K'), got {name!r}")
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cpu":
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise ConfigError(f"{where}: {name!r} asked for, but torch finds no CUDA device here; "
                          f"use 'cpu' or 'auto'")
    device = torch.device(name)
    # indexed, so that the collector sees the policy already on its device and does not copy it
    return device if device.index is not None else torch.device("cuda", torch.cuda.current_device())


@contextmanager
def seeded_torch(generator: torch.Generator, num_threads: int = 0,
                 device: torch.device | str = "cpu") -> Iterator[None]:
    """Run the block with torch's global RNG seeded from ``generator`` inside ``fork_rng`` (the
    caller's RNG state, and that of ``device`` when it is a GPU, is restored afterwards) and
    ``torch_threads(num_threads)``: the learner convention of the module docstring."""
    dev = torch.device(device)
    devices = [dev] if dev.type == "cuda" else []
    with torch.random.fork_rng(devices=devices), torch_threads(num_threads):
        torch.manual_seed(draw_seed(generator))
        yield


def seeded_env(make_env: MakeEnv, num_envs: int, generator: torch.Generator) -> EnvBase:
    """``make_env(num_envs)`` seeded with a draw of ``generator``."""
    env = make_env(num_envs)
    env.set_seed(draw_seed(generator))
    return env


def env_device(env: EnvBase) -> torch.device:
    """The device of ``env``'s tensors (the CPU for an env that declares none)."""
    return torch.device(env.device) if env.device is not None else torch.device("cpu")


def on_device(module: torch.nn.Module, device: torch.device) -> torch.nn.Module:
    """``module`` itself when its parameters and buffers are on ``device``, else a copy there
    (e.g. the policy a GPU learner trains, for an evaluation on a CPU env)."""
    if all(same_device(t.device, device) for t in [*module.parameters(), *module.buffers()]):
        return module
    return copy.deepcopy(module).to(device)


def make_collector(env: EnvBase, policy: TensorDictModule, device: torch.device,
                   **kwargs: Any) -> Collector:
    """A ``Collector`` whose policy runs on ``device`` and whose env and batches stay on the
    env's own device (the learner moves a batch to ``device`` for the update)."""
    home = env_device(env)
    if not same_device(home, device):    # on one device the collector needs no casts
        kwargs.update(policy_device=device, env_device=home, storing_device=home)
    return Collector(env, policy, auto_register_policy_transforms=False, **kwargs)


def same_device(a: torch.device | str, b: torch.device | str) -> bool:
    """Whether two device names mean the same device (``"cuda"`` is ``"cuda:0"``)."""
    a, b = torch.device(a), torch.device(b)
    return a.type == b.type and (a.index or 0) == (b.index or 0)


def save_policy(policy: torch.nn.Module, path: str | os.PathLike) -> None:
    """Write the policy's ``state_dict`` (tensors only, loadable with ``weights_only=True``)."""
    torch.save(policy.state_dict(), path)


def load_policy(learner: EdgeLearner, obs_dim: int, action_dim: int,
                path: str | os.PathLike) -> TensorDictModule:
    """Rebuild ``learner``'s policy architecture and load the weights saved at ``path``."""
    policy = learner.build_policy(obs_dim, action_dim)
    policy.load_state_dict(torch.load(path, weights_only=True))
    return policy
