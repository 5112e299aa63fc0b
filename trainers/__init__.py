"""Policy learners for one abstract-graph edge, and their evaluation.

* :mod:`~autospec.trainers.protocol` — the :class:`EdgeLearner` contract, :class:`TrainResult`,
  weight save/load;
* :mod:`~autospec.trainers.config` — :class:`PPOConfig` (the scenario's ``[train]`` table) and
  :class:`SACConfig`;
* :mod:`~autospec.trainers.ppo` — :class:`PPOLearner` (clipped PPO, TorchRL parts);
* :mod:`~autospec.trainers.sac` — :class:`SACLearner`;
* :mod:`~autospec.trainers.evaluate` — :func:`evaluate` (one batched rollout) and
  :func:`wilson_interval`.
"""

from .config import PPO_PRESETS, ConfigError, PPOConfig, SACConfig
from .evaluate import (EvalResult, FixedModePolicy, episode_view, evaluate, evaluate_best_mode,
                       wilson_interval)
from .ppo import PPOLearner, make_actor, make_value
from .protocol import (CurvePoint, EdgeLearner, MakeEnv, TrainResult, draw_seed, env_dims,
                       load_policy, save_policy)
from .sac import SACLearner

__all__ = [
    "ConfigError", "PPOConfig", "SACConfig", "PPO_PRESETS", "EvalResult", "evaluate",
    "evaluate_best_mode", "FixedModePolicy", "episode_view",
    "wilson_interval", "PPOLearner", "SACLearner", "make_actor", "make_value", "CurvePoint",
    "EdgeLearner", "MakeEnv", "TrainResult", "draw_seed", "env_dims", "load_policy", "save_policy",
]
