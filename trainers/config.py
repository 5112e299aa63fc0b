"""Learner configurations: one frozen dataclass per learner, every field documented.

:class:`PPOConfig` is also the scenario file's ``[train]`` table::

    [train]
    preset = "fast"          # or "paper"; the remaining keys override the preset
    lr = 1e-3
    early_stop_success = 0.95

``PPOConfig.from_dict(table, path)`` rejects unknown keys and wrongly typed values with a
:class:`ConfigError` that names the key and where it came from; ``to_dict()`` inverts it.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, fields
from typing import Any, ClassVar, Mapping, TypeVar

__all__ = ["ConfigError", "PPOConfig", "SACConfig", "PPO_PRESETS", "SAC_PRESETS"]

C = TypeVar("C", bound="_ConfigBase")


class ConfigError(ValueError):
    """A learner configuration is malformed; the message names the key and its source."""


def _check_value(name: str, hint: Any, value: Any, where: str) -> Any:
    """Coerce ``value`` to the field type ``hint`` (ints to floats, lists to tuples) or raise."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(hint)
        if value is None and type(None) in args:
            return None
        (hint,) = [a for a in args if a is not type(None)]
        origin = typing.get_origin(hint)
    if origin is tuple:
        (elem, _) = typing.get_args(hint)
        if not isinstance(value, (list, tuple)) or not value:
            raise ConfigError(f"{where}: '{name}' must be a non-empty list of {elem.__name__}, "
                              f"got {value!r}")
        return tuple(_check_value(name, elem, v, where) for v in value)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: '{name}' must be true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: '{name}' must be an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: '{name}' must be a number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: '{name}' must be a string, got {value!r}")
        return value
    raise TypeError(f"unsupported config field type {hint!r} for '{name}'")  # pragma: no cover


@dataclass(frozen=True)
class _ConfigBase:
    """Shared ``from_dict`` / ``to_dict`` / ``preset`` machinery of the learner configs."""

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {}
    DEFAULT_PRESET: ClassVar[str] = ""

    @classmethod
    def preset(cls: type[C], name: str, **overrides: Any) -> C:
        """The named preset, with ``overrides`` applied (checked like :meth:`from_dict`)."""
        return cls.from_dict({"preset": name, **overrides}, path=f"{cls.__name__}.preset")

    @classmethod
    def from_dict(cls: type[C], d: Mapping[str, Any], path: str = "[train]") -> C:
        """Build a config from a mapping (e.g. a TOML table).

        The optional key ``preset`` picks the base values (default: the class's default
        preset); every other key overrides one field. Unknown keys, unknown presets and
        wrongly typed values raise :class:`ConfigError` naming the key and ``path``.
        """
        if not isinstance(d, Mapping):
            raise ConfigError(f"{path}: expected a table of settings, got {type(d).__name__}")
        d = dict(d)
        name = d.pop("preset", cls.DEFAULT_PRESET)
        if not isinstance(name, str) or name not in cls.PRESETS:
            raise ConfigError(f"{path}: unknown preset {name!r}; choose one of "
                              f"{sorted(cls.PRESETS)}")
        hints = typing.get_type_hints(cls)
        known = [f.name for f in fields(cls)]
        for key in d:
            if key not in known:
                raise ConfigError(f"{path}: unknown key {key!r} for {cls.__name__}; known keys: "
                                  f"preset, {', '.join(known)}")
        values = {**cls.PRESETS[name], **d}
        checked = {k: _check_value(k, hints[k], v, path) for k, v in values.items()}
        try:
            return cls(**checked)
        except ConfigError as e:
            raise ConfigError(f"{path}: {e}") from None

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python values (tuples as lists, ``None`` fields left out: TOML has no null).

        ``from_dict(to_dict())`` gives back an equal config.
        """
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None:
                continue
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    def replace(self: C, **changes: Any) -> C:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)


def _positive(cfg: Any, *names: str) -> None:
    for n in names:
        if not getattr(cfg, n) > 0:
            raise ConfigError(f"'{n}' must be > 0, got {getattr(cfg, n)!r}")


def _non_negative(cfg: Any, **units: str) -> None:
    """``name=unit`` pairs: each field must be >= 0 (the unit text says what 0 means)."""
    for n, unit in units.items():
        if getattr(cfg, n) < 0:
            raise ConfigError(f"'{n}' must be >= 0 {unit}, got {getattr(cfg, n)!r}")


# ---------------------------------------------------------------------------------- PPO
@dataclass(frozen=True)
class PPOConfig(_ConfigBase):
    """Clipped PPO on the batched edge env (CleanRL-style: the field list is the documentation).

    Presets: ``paper`` (the AutoSpec paper's stable-baselines3 settings, one env copy) and
    ``fast`` (default: hundreds of batched env copies, big minibatches, few epochs — the
    same learning in far less wall time; see ``benchmarks/bench_ppo.py``).
    """

    num_envs: int = 256
    """parallel env copies stepped in one batched call (``make_env(num_envs)``)"""
    frames_per_batch: int = 2048
    """env frames collected per PPO update (a multiple of ``num_envs``)"""
    minibatch_size: int = 512
    """transitions per gradient step"""
    num_epochs: int = 4
    """passes over each collected batch"""
    lr: float = 1e-3
    """Adam learning rate (actor and critic)"""
    anneal_lr: bool = False
    """decay the learning rate linearly to 0 over the budget"""
    gamma: float = 0.99
    """discount factor"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    clip_epsilon: float = 0.2
    """PPO ratio clipping"""
    entropy_coeff: float = 0.0
    """entropy bonus weight"""
    critic_coeff: float = 0.5
    """value-loss weight"""
    max_grad_norm: float = 0.5
    """gradient-norm clip"""
    normalize_advantage: bool = True
    """standardise advantages per minibatch"""
    reward_scale: float = 1.0
    """multiply rewards by this before GAE (keeps value targets O(1) with dense distances)"""
    hidden_sizes: tuple[int, ...] = (64, 64)
    """hidden layer widths of the actor and the critic MLPs"""
    normalize_observations: bool = False
    """map each observation coordinate from the edge env's bounds (its ``Bounded``
    ``"observation"`` spec) to ``[-1, 1]`` before the networks (a fixed affine layer saved
    with the weights). A maze setting (gridworld100 needs it), off by default: on the 9-rooms
    avoid edge it lost 9 of 10 seeds (benchmarks/results/avoid_edge_norm.json)"""
    activation: str = "tanh"
    """hidden activation: tanh | relu | elu"""
    action_bound: float = 1.0
    """the policy's TanhNormal covers ``[-action_bound, action_bound]`` per action dimension;
    the env clamps to ``[-1, 1]``. 1: the box exactly, whose faces (full speed, say) only a
    saturated tanh reaches; > 1 puts them at a finite pre-tanh mean"""
    explore_starts: float = 0.0
    """fraction of training episodes that start at a state recent training episodes visited
    safely instead of at the edge's start states (0: off; see `trainers/starts.py`)"""
    explore_cells: int = 0
    """how exploring starts pick a visited state: 0 uniformly; ``G > 0`` a uniform cell of a
    ``G``-per-dimension grid over the visited states first, then a state in it (spreads the
    starts over where training has been, not over where it spends most time)"""
    explore_bonus: float = 0.0
    """count-based exploration: add ``explore_bonus / sqrt(N)`` to each training step's reward,
    ``N`` the visits so far of the grid cell its next state lies in (0: off; see
    `trainers/novelty.py`). Evaluation and success rates are unaffected"""
    explore_cell: float = 1.0
    """side of the grid cells that `explore_bonus` counts visits in, in state units"""
    restart_after: int = 0
    """re-initialise the networks (and the optimiser) after this many frames in which no
    training episode succeeded (0: never); every frame still counts against the budget"""
    give_up_after: int = 0
    """give up on the edge — stop training and leave the rest of the budget unspent — after
    this many frames in which no training episode succeeded, restarts or not (0: never)"""
    early_stop_success: float | None = None
    """stop once the training success rate of the last `early_stop_window` episodes (those
    that began at the edge's own start states) reaches this (None: use the whole budget)"""
    early_stop_window: int = 500
    """episodes the early-stop success rate is taken over (it needs that many finished)"""
    early_stop_check: int = 0
    """before stopping early, confirm the rate with this many fresh episodes of the current
    policy from the edge's own start states (one batched rollout, the better of mean and
    sampled actions); when it falls short, training goes on with an emptied window (0: trust
    the window). The window lags the policy: failures take a whole horizon to show up, so a
    policy that just collapsed can still look good there"""
    early_stop_trigger: float = 1.0
    """with `early_stop_check`: the window success rate that starts a check (capped at
    `early_stop_success`: 1 means `early_stop_success` itself). The check still needs
    `early_stop_success`; a lower trigger
    lets a policy whose mean action is already good stop while its sampled actions — what the
    window sees — are still noisy"""
    num_threads: int = 1
    """torch threads while training (0: leave torch's setting); 1 is fastest for small MLPs"""
    device: str = "cpu"
    """where the networks, the collector's policy and the loss run: "cpu", "cuda" or "auto"
    (CUDA where available); the env keeps its own device and the policy comes back on it"""
    progress_bar: bool = False
    """show a tqdm progress bar"""

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {}
    DEFAULT_PRESET: ClassVar[str] = "fast"

    @property
    def early_stop_from(self) -> float | None:
        """The window success rate from which training considers stopping (checks first when
        `early_stop_check` is set); None: never."""
        if self.early_stop_success is None or not self.early_stop_check:
            return self.early_stop_success
        return min(self.early_stop_success, self.early_stop_trigger)

    def __post_init__(self) -> None:
        _positive(self, "num_envs", "frames_per_batch", "minibatch_size", "num_epochs", "lr",
                  "early_stop_window")
        if self.frames_per_batch % self.num_envs:
            raise ConfigError(f"'frames_per_batch' ({self.frames_per_batch}) must be a multiple "
                              f"of 'num_envs' ({self.num_envs})")
        if self.minibatch_size > self.frames_per_batch:
            raise ConfigError(f"'minibatch_size' ({self.minibatch_size}) must not exceed "
                              f"'frames_per_batch' ({self.frames_per_batch})")
        if not (0.0 <= self.gamma <= 1.0 and 0.0 <= self.gae_lambda <= 1.0):
            raise ConfigError(f"'gamma' and 'gae_lambda' must lie in [0, 1], got "
                              f"{self.gamma}, {self.gae_lambda}")
        if self.activation not in _ACTIVATIONS:
            raise ConfigError(f"'activation' must be one of {sorted(_ACTIVATIONS)}, got "
                              f"{self.activation!r}")
        if any(h <= 0 for h in self.hidden_sizes):
            raise ConfigError(f"'hidden_sizes' must be positive, got {list(self.hidden_sizes)}")
        if self.early_stop_success is not None and not 0.0 < self.early_stop_success <= 1.0:
            raise ConfigError(f"'early_stop_success' must lie in (0, 1], got "
                              f"{self.early_stop_success}")
        if not 0.0 < self.early_stop_trigger <= 1.0:
            raise ConfigError(f"'early_stop_trigger' must lie in (0, 1], got "
                              f"{self.early_stop_trigger}")
        if not self.action_bound >= 1.0:
            raise ConfigError(f"'action_bound' must be >= 1 (the env's action box is [-1, 1]), "
                              f"got {self.action_bound!r}")
        if not self.explore_cell > 0:
            raise ConfigError(f"'explore_cell' must be > 0, got {self.explore_cell!r}")
        _non_negative(self, explore_bonus="(0: off)", give_up_after="frames (0: never)",
                      early_stop_check="episodes (0: off)",
                      restart_after="frames (0: never)",
                      explore_cells="cells per dimension (0: uniform over states)")
        if not 0.0 <= self.explore_starts < 1.0:
            raise ConfigError(f"'explore_starts' must lie in [0, 1), got {self.explore_starts}")


_ACTIVATIONS = {"tanh", "relu", "elu"}

PPO_PRESETS: dict[str, dict[str, Any]] = {
    # stable-baselines3 PPO as used in the paper: one env copy, 2048 steps per update,
    # minibatch 64, 10 epochs, lr 3e-4 (constant), gamma 0.99, two hidden layers of 64.
    "paper": dict(num_envs=1, frames_per_batch=2048, minibatch_size=64, num_epochs=10,
                  lr=3e-4, anneal_lr=False, gamma=0.99, gae_lambda=0.95, clip_epsilon=0.2,
                  entropy_coeff=0.0, critic_coeff=0.5, max_grad_norm=0.5, hidden_sizes=(64, 64),
                  explore_starts=0.0, restart_after=0, give_up_after=0, early_stop_check=0),
    # the batched env: 256 copies x 8 steps per update, 4 epochs of 4 minibatches of 512, a
    # larger constant learning rate. (anneal_lr = true steadied a long 150k-frame run but
    # starved short budgets: an edge that learns at 30k frames without it did not with it.)
    # Half of the training episodes begin at exploring starts, and the networks restart after
    # 100k frames without a single success: without them PPO stops in front of R10 on 9-rooms
    # `achieve R20 ensuring !R10`; with them 10 of 10 seeds reach p = 1.0
    # (benchmarks/bench_avoid_edge.py, whose --variants plain,explore,fast compares the three).
    # The early-stop check starts at a window of 0.8 (the mean action is usually ahead of the
    # sampled ones). action_bound stays 1: 1.1 and 1.2 sped up a tight 20-step edge but lost
    # the avoid edge on 2-3 of 10 seeds (benchmarks/results/avoid_edge_bound.json). The
    # count-based bonus 0.3 over unit cells stays off: it solved the avoid edge on 10 of 10
    # bench seeds (avoid_edge_bonus3_trigger.json) but the 9-rooms suite with it failed the
    # same share of runs and took longer on spec 5 (dirl_9rooms_bonus.md). Rewards are scaled by
    # 0.1 before GAE (value targets of dense distance rewards of about -1 instead of about -10,
    # by estimate, which the smooth-L1 critic fits faster): the avoid edge on 10 of 10 seeds in
    # 248k frames on average, unscaled on 9 of 10 in 388k, measured side by side
    # (avoid_edge_scaled.json).
    "fast": dict(num_envs=256, frames_per_batch=2048, minibatch_size=512, num_epochs=4,
                 lr=1e-3, anneal_lr=False, gamma=0.99, gae_lambda=0.95, clip_epsilon=0.2,
                 entropy_coeff=0.0, critic_coeff=0.5, max_grad_norm=0.5, hidden_sizes=(64, 64),
                 explore_starts=0.5, restart_after=100_000, give_up_after=400_000,
                 early_stop_check=256, early_stop_trigger=0.8, reward_scale=0.1),
}
PPOConfig.PRESETS = PPO_PRESETS


# ---------------------------------------------------------------------------------- SAC
@dataclass(frozen=True)
class SACConfig(_ConfigBase):
    """Soft actor-critic on the batched edge env (torchrl ``SACLoss``), off-policy."""

    num_envs: int = 64
    """parallel env copies stepped in one batched call"""
    frames_per_batch: int = 256
    """env frames collected between rounds of gradient steps (a multiple of ``num_envs``)"""
    init_random_frames: int = 2048
    """frames of uniform random actions before learning starts"""
    buffer_size: int = 100_000
    """replay buffer capacity in transitions"""
    batch_size: int = 256
    """transitions per gradient step"""
    utd_ratio: float = 0.125
    """gradient steps per collected frame"""
    lr: float = 1e-3
    """Adam learning rate (actor, critics and temperature)"""
    gamma: float = 0.99
    """discount factor"""
    tau: float = 0.01
    """target-network soft update rate"""
    alpha_init: float = 0.2
    """initial entropy temperature (learned)"""
    reward_scale: float = 1.0
    """multiply rewards by this before the loss"""
    hidden_sizes: tuple[int, ...] = (64, 64)
    """hidden layer widths of the actor and the Q networks"""
    activation: str = "relu"
    """hidden activation: tanh | relu | elu"""
    early_stop_success: float | None = None
    """stop once the training success rate of the last `early_stop_window` episodes reaches this"""
    early_stop_window: int = 200
    """episodes the early-stop success rate is taken over"""
    num_threads: int = 1
    """torch threads while training (0: leave torch's setting)"""
    device: str = "cpu"
    """where the networks, the collector's policy and the loss run: "cpu", "cuda" or "auto"
    (CUDA where available); the env keeps its own device and the policy comes back on it"""
    progress_bar: bool = False
    """show a tqdm progress bar"""

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {}
    DEFAULT_PRESET: ClassVar[str] = "default"

    def __post_init__(self) -> None:
        _positive(self, "num_envs", "frames_per_batch", "buffer_size", "batch_size",
                  "utd_ratio", "lr", "tau", "alpha_init", "early_stop_window")
        if self.frames_per_batch % self.num_envs:
            raise ConfigError(f"'frames_per_batch' ({self.frames_per_batch}) must be a multiple "
                              f"of 'num_envs' ({self.num_envs})")
        if self.activation not in _ACTIVATIONS:
            raise ConfigError(f"'activation' must be one of {sorted(_ACTIVATIONS)}, got "
                              f"{self.activation!r}")


SAC_PRESETS: dict[str, dict[str, Any]] = {"default": {}}
SACConfig.PRESETS = SAC_PRESETS
