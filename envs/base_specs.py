"""The specs every AutoSpec base env declares, in one place (:func:`set_base_specs`)."""

from __future__ import annotations

import torch
from torchrl.data import Bounded, Categorical, Composite, TensorSpec, Unbounded
from torchrl.envs import EnvBase

__all__ = ["set_base_specs"]


def set_base_specs(env: EnvBase, state: TensorSpec, observation: TensorSpec,
                   action_dim: int) -> None:
    """Install the base-env specs on ``env`` (``batch_size=[N]``): ``"state"`` and
    ``"observation"`` as given, actions in ``[-1, 1]^action_dim``, a float reward (tasks add
    it) and the done/terminated flags, all ``[N, ...]`` on ``env.device``."""
    n, device = env.batch_size[0], env.device
    env.observation_spec = Composite(state=state, observation=observation, shape=(n,),
                                     device=device)
    env.action_spec = Bounded(low=-1.0, high=1.0, shape=(n, action_dim), dtype=torch.float32,
                              device=device)
    env.reward_spec = Unbounded(shape=(n, 1), dtype=torch.float32, device=device)
    env.done_spec = Composite(
        done=Categorical(2, shape=(n, 1), dtype=torch.bool, device=device),
        terminated=Categorical(2, shape=(n, 1), dtype=torch.bool, device=device),
        shape=(n,), device=device)
