"""Learner configurations: one frozen dataclass per learner, every field documented.

The scenario file's ``[train]`` table is the configuration of the learner its ``learner`` key
names (:data:`LEARNER_CONFIGS`; default: the world's choice, ``autospec.env_config``)::

    [train]
    learner = "ppo"          # or "sac"
    preset = "paper"         # PPO: "fast" (the default, equal to ``PPOConfig()``) or "paper"
    lr = 1e-3

``PPOConfig.from_dict(table, path)`` rejects unknown keys (with a "did you mean"), wrongly typed
and out-of-range values with a :class:`ConfigError` that names the key and where it came
from; ``to_dict()`` inverts it. The shared machinery is :class:`autospec.settings.ConfigBase`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from autospec.settings import ConfigBase, ConfigError, did_you_mean, setting

__all__ = ["ConfigError", "PPOConfig", "SACConfig", "PPO_PRESETS", "SAC_PRESETS",
           "LEARNER_CONFIGS", "learner_config_class"]


# ---------------------------------------------------------------------------------- PPO
@dataclass(frozen=True)
class PPOConfig(ConfigBase):
    """Clipped PPO on the batched edge env (CleanRL-style: the field list is the documentation).

    Presets: ``fast`` (the default, equal to ``PPOConfig()``: hundreds of batched env copies,
    big minibatches, few epochs — the same learning in far less wall time; see
    ``benchmarks/bench_ppo.py``) and ``paper`` (the AutoSpec paper's stable-baselines3
    settings, one env copy).
    """

    learner: str = setting("ppo", choices=("ppo",))
    """the learner this table configures (the scenario's ``[train] learner``)"""
    num_envs: int = setting(256, gt=0)
    """parallel env copies stepped in one batched call (``make_env(num_envs)``)"""
    frames_per_batch: int = setting(2048, gt=0)
    """env frames collected per PPO update (a multiple of ``num_envs``)"""
    minibatch_size: int = setting(512, gt=0)
    """transitions per gradient step"""
    num_epochs: int = setting(4, gt=0)
    """passes over each collected batch"""
    lr: float = setting(1e-3, gt=0)
    """Adam learning rate (actor and critic)"""
    anneal_lr: bool = False
    """decay the learning rate linearly to 0 over the budget"""
    gamma: float = setting(0.99, ge=0, le=1)
    """discount factor"""
    gae_lambda: float = setting(0.95, ge=0, le=1)
    """GAE lambda"""
    clip_epsilon: float = setting(0.2, gt=0)
    """PPO ratio clipping"""
    entropy_coeff: float = setting(0.0, ge=0)
    """entropy bonus weight"""
    critic_coeff: float = setting(0.5, gt=0)
    """value-loss weight"""
    max_grad_norm: float = setting(0.5, gt=0)
    """gradient-norm clip"""
    normalize_advantage: bool = True
    """standardise advantages per minibatch"""
    reward_scale: float = setting(0.1, gt=0)
    """multiply rewards by this before GAE (keeps value targets O(1) with dense distances)"""
    hidden_sizes: tuple[int, ...] = setting((64, 64), gt=0)
    """hidden layer widths of the actor and the critic MLPs"""
    normalize_observations: bool = False
    """map each observation coordinate from the edge env's bounds (its ``Bounded``
    ``"observation"`` spec) to ``[-1, 1]`` before the networks (a fixed affine layer saved
    with the weights). Mazes need it; off by default, where it hurt the avoid edges"""
    activation: str = setting("tanh", choices=("tanh", "relu", "elu"))
    """hidden activation: tanh | relu | elu"""
    action_bound: float = setting(1.0, ge=1)
    """the policy's TanhNormal covers ``[-action_bound, action_bound]`` per action dimension;
    the env clamps to ``[-1, 1]``. 1: the box exactly, whose faces (full speed, say) only a
    saturated tanh reaches; > 1 puts them at a finite pre-tanh mean"""
    explore_starts: float = setting(0.5, ge=0, lt=1)
    """fraction of training episodes that start at a state recent training episodes visited
    safely instead of at the edge's start states (0: off; see `trainers/starts.py`)"""
    explore_starts_near_target: float = setting(1.0, ge=0, le=1)
    """share of the exploring starts drawn uniformly from the free, safe states no farther
    from the target than the edge's start states (rooms worlds, which map their free space;
    see `trainers/starts.py`); the rest come from the visited states"""
    explore_starts_cells_per_dim: int = setting(0, ge=0)
    """how exploring starts pick a visited state: 0 uniformly; ``G > 0`` a uniform cell of a
    ``G``-per-dimension grid over the visited states first, then a state in it (spreads the
    starts over where training has been, not over where it spends most time)"""
    explore_bonus: float = setting(0.0, ge=0)
    """count-based exploration: add ``explore_bonus / sqrt(N)`` to each training step's reward,
    ``N`` the visits so far of the grid cell its next state lies in (0: off; see
    `trainers/novelty.py`). Evaluation and success rates are unaffected"""
    explore_bonus_cell_side: float = setting(1.0, gt=0)
    """side of the grid cells that `explore_bonus` counts visits in, in state units"""
    restart_after: int = setting(100_000, ge=0)
    """re-initialise the networks (and the optimiser) after this many frames in which no
    training episode succeeded (0: never); every frame still counts against the budget"""
    give_up_after: int = setting(400_000, ge=0)
    """give up on the edge — stop training and leave the rest of the budget unspent — after
    this many frames in which no training episode succeeded, restarts or not (0: never)"""
    early_stop_success: float | None = setting(None, gt=0, le=1)
    """stop once the training success rate of the last `early_stop_window` episodes (those
    that began at the edge's own start states) reaches this (None: use the whole budget)"""
    budget_extension: float = setting(1.0, ge=0)
    """keep training past the budget, by up to this fraction of it, while the success rate
    is still rising: at the budget and after every further quarter of it, training goes on
    only if the rolling success rate (`early_stop_window`) is above zero and above what it was
    a quarter of the budget before (0: stop at the budget)"""
    early_stop_window: int = setting(500, gt=0)
    """episodes the early-stop success rate is taken over (it needs that many finished)"""
    early_stop_check: int = setting(256, ge=0)
    """before stopping early, confirm the rate with this many fresh episodes of the current
    policy from the edge's own start states (one batched rollout, the better of mean and
    sampled actions); when it falls short, training goes on with an emptied window (0: trust
    the window). The window lags the policy: failures take a whole horizon to show up, so a
    policy that just collapsed can still look good there"""
    early_stop_trigger: float = setting(0.8, gt=0, le=1)
    """with `early_stop_check`: the window success rate that starts a check (capped at
    `early_stop_success`: 1 means `early_stop_success` itself). The check still needs
    `early_stop_success`; a lower trigger
    lets a policy whose mean action is already good stop while its sampled actions — what the
    window sees — are still noisy"""
    num_threads: int = setting(1, ge=0)
    """torch threads while training (0: leave torch's setting); 1 is fastest for small MLPs"""
    device: str = "cpu"
    """where the networks, the collector's policy and the loss run: "cpu", "cuda" or "auto"
    (CUDA where available); the env keeps its own device and the policy comes back on it"""
    progress_bar: bool = False
    """show a tqdm progress bar"""

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {}
    DEFAULT_PRESET: ClassVar[str] = "fast"
    RENAMED: ClassVar[dict[str, str]] = {"explore_cells": "explore_starts_cells_per_dim",
                                         "explore_cell": "explore_bonus_cell_side"}

    @property
    def early_stop_from(self) -> float | None:
        """The window success rate from which training considers stopping (checks first when
        `early_stop_check` is set); None: never."""
        if self.early_stop_success is None or not self.early_stop_check:
            return self.early_stop_success
        return min(self.early_stop_success, self.early_stop_trigger)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.frames_per_batch % self.num_envs:
            raise ConfigError(f"must be a multiple of 'num_envs' ({self.num_envs}), got "
                              f"{self.frames_per_batch}", "frames_per_batch")
        if self.minibatch_size > self.frames_per_batch:
            raise ConfigError(f"must not exceed 'frames_per_batch' ({self.frames_per_batch}), "
                              f"got {self.minibatch_size}", "minibatch_size")


PPO_PRESETS: dict[str, dict[str, Any]] = {
    # the field defaults: the batched env, 256 copies x 8 steps per update, 4 epochs of 4
    # minibatches of 512, a larger constant learning rate. Exploring starts (near the target
    # where the world maps its free space), network restarts and budgets that go on while success still rises
    # get PPO past edges whose reward leads into a dead end, rewards are scaled so that the
    # critic's targets stay O(1), and an early stop is confirmed by fresh episodes
    # (docs/results.md has the evidence).
    "fast": {},
    # stable-baselines3 PPO as used in the paper: one env copy, 2048 steps per update,
    # minibatch 64, 10 epochs, lr 3e-4 (constant), gamma 0.99, two hidden layers of 64.
    "paper": dict(num_envs=1, frames_per_batch=2048, minibatch_size=64, num_epochs=10,
                  lr=3e-4, anneal_lr=False, gamma=0.99, gae_lambda=0.95, clip_epsilon=0.2,
                  entropy_coeff=0.0, critic_coeff=0.5, max_grad_norm=0.5, hidden_sizes=(64, 64),
                  explore_starts=0.0, restart_after=0, give_up_after=0, early_stop_check=0,
                  early_stop_trigger=1.0, reward_scale=1.0, budget_extension=0.0),
}
PPOConfig.PRESETS = PPO_PRESETS


# ---------------------------------------------------------------------------------- SAC
@dataclass(frozen=True)
class SACConfig(ConfigBase):
    """Soft actor-critic on the batched edge env (torchrl ``SACLoss``), off-policy."""

    learner: str = setting("sac", choices=("sac",))
    """the learner this table configures (the scenario's ``[train] learner``)"""
    num_envs: int = setting(64, gt=0)
    """parallel env copies stepped in one batched call"""
    frames_per_batch: int = setting(256, gt=0)
    """env frames collected between rounds of gradient steps (a multiple of ``num_envs``)"""
    init_random_frames: int = setting(2048, ge=0)
    """frames of uniform random actions before learning starts"""
    buffer_size: int = setting(100_000, gt=0)
    """replay buffer capacity in transitions"""
    batch_size: int = setting(256, gt=0)
    """transitions per gradient step"""
    utd_ratio: float = setting(0.125, gt=0)
    """gradient steps per collected frame"""
    lr: float = setting(1e-3, gt=0)
    """Adam learning rate (actor, critics and temperature)"""
    gamma: float = setting(0.99, ge=0, le=1)
    """discount factor"""
    tau: float = setting(0.01, gt=0, le=1)
    """target-network soft update rate"""
    alpha_init: float = setting(0.2, gt=0)
    """initial entropy temperature (learned)"""
    reward_scale: float = setting(1.0, gt=0)
    """multiply rewards by this before the loss"""
    hidden_sizes: tuple[int, ...] = setting((64, 64), gt=0)
    """hidden layer widths of the actor and the Q networks"""
    activation: str = setting("relu", choices=("tanh", "relu", "elu"))
    """hidden activation: tanh | relu | elu"""
    early_stop_success: float | None = setting(None, gt=0, le=1)
    """stop once the training success rate of the last `early_stop_window` episodes reaches this"""
    early_stop_window: int = setting(200, gt=0)
    """episodes the early-stop success rate is taken over"""
    num_threads: int = setting(1, ge=0)
    """torch threads while training (0: leave torch's setting)"""
    device: str = "cpu"
    """where the networks, the collector's policy and the loss run: "cpu", "cuda" or "auto"
    (CUDA where available); the env keeps its own device and the policy comes back on it"""
    progress_bar: bool = False
    """show a tqdm progress bar"""

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {}
    DEFAULT_PRESET: ClassVar[str] = "default"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.frames_per_batch % self.num_envs:
            raise ConfigError(f"must be a multiple of 'num_envs' ({self.num_envs}), got "
                              f"{self.frames_per_batch}", "frames_per_batch")


SAC_PRESETS: dict[str, dict[str, Any]] = {"default": {}}
SACConfig.PRESETS = SAC_PRESETS


LEARNER_CONFIGS: dict[str, type[PPOConfig] | type[SACConfig]] = {"ppo": PPOConfig,
                                                                 "sac": SACConfig}
"""the learners a scenario's ``[train] learner`` can name, and the table each one reads"""


def learner_config_class(name: object,
                         where: str = "[train]") -> type[PPOConfig] | type[SACConfig]:
    """The configuration class of the learner ``name``.

    :raises ConfigError: naming ``where`` and the known learners, for any other name.
    """
    if not isinstance(name, str) or name not in LEARNER_CONFIGS:
        hint = did_you_mean(name, list(LEARNER_CONFIGS)) if isinstance(name, str) else ""
        raise ConfigError(f"unknown learner {name!r}; choose one of {sorted(LEARNER_CONFIGS)}"
                          f"{hint}", "learner", where)
    return LEARNER_CONFIGS[name]
