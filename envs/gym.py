"""Gymnasium access to the rooms worlds and to the edge tasks of scenarios.

``import autospec`` registers (:func:`register_gymnasium`)::

    import gymnasium, autospec

    world = gymnasium.make("autospec/NineRooms-v0")           # also SixteenRooms(-Blocked)-v0
    edge = gymnasium.make("autospec/EdgeTask-v0", scenario="or_refine", edge="start->MID1")

A rooms world is the bare dynamics of :class:`~autospec.envs.rooms.RoomsEnv`: observation the
position ``(x, y)``, action ``(v, theta)`` in ``[-1, 1]^2``, reward 0, never terminated (it is
truncated after ``max_episode_steps``, 150 by default: DiRL's task horizon). An edge task is
``autospec.edge_env(scenario, edge, num_envs=1, start=...)``: observation ``(x, y, angle,
distance)`` to the target, the shaped edge reward, terminated on success or violation,
truncated after the edge horizon; ``info`` holds ``"state"``, ``"success"`` and ``"violated"``.

Both are :class:`AutoSpecGymEnv`: one copy of a batched TorchRL env (batch size ``[1]``) behind
the Gymnasium API, numpy in and out. TorchRL users should take the TorchRL env itself.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

__all__ = ["AutoSpecGymEnv", "register_gymnasium", "rooms_world", "edge_task", "GYM_IDS"]

GYM_IDS: dict[str, str] = {
    "autospec/NineRooms-v0": "nine_rooms",
    "autospec/SixteenRooms-v0": "sixteen_rooms",
    "autospec/SixteenRoomsBlocked-v0": "sixteen_rooms_blocked",
}
"""the registered rooms worlds and their layouts (``autospec.envs.layouts.LAYOUTS``)"""

EDGE_TASK_ID = "autospec/EdgeTask-v0"
WORLD_STEPS = 150
"""default ``max_episode_steps`` of a rooms world (DiRL's 9-rooms task horizon)"""


class AutoSpecGymEnv(gymnasium.Env):
    """One copy of an AutoSpec TorchRL env (batch size ``[1]``) as a Gymnasium env.

    :param env: the TorchRL env, with ``"observation"``, a ``[1, A]`` action spec and, for
        edge tasks, ``"state"``, ``"success"`` and ``"violated"`` (copied to ``info``).
    """

    metadata = {"render_modes": []}

    def __init__(self, env: Any) -> None:
        if tuple(env.batch_size) != (1,):
            raise ValueError(f"AutoSpecGymEnv wraps one env copy (batch size [1]), got "
                             f"{list(env.batch_size)}")
        self.env = env
        self.observation_space = _box(env.observation_spec["observation"])
        self.action_space = _box(env.action_spec)
        self._td = None

    def _observe(self, td: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs = td["observation"][0].detach().cpu().numpy().astype(np.float32)
        info = {k: td[k][0].detach().cpu().numpy().copy() if k == "state"
                else bool(td[k][0].item()) for k in ("state", "success", "violated")
                if k in td.keys()}
        return obs, info

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            self.env.set_seed(int(seed))
        self._td = self.env.reset()
        return self._observe(self._td)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        import torch
        from torchrl.envs.utils import step_mdp

        if self._td is None:
            raise RuntimeError("AutoSpecGymEnv.step before reset")
        a = torch.as_tensor(np.asarray(action, dtype=np.float32)).reshape(self.action_space.shape)
        td = self._td.set("action", a[None])
        out = self.env.step(td)
        nxt = out["next"]
        self._td = step_mdp(out)
        obs, info = self._observe(nxt)
        truncated = bool(nxt["truncated"].item()) if "truncated" in nxt.keys() else False
        return (obs, float(nxt["reward"].item()), bool(nxt["terminated"].item()), truncated,
                info)

    def close(self) -> None:
        if not self.env.is_closed:
            self.env.close()


def _box(spec: Any) -> gymnasium.spaces.Box:
    """The Box of a ``[1, D]`` TorchRL spec (infinite bounds when it is not ``Bounded``)."""
    from autospec.envs.edge_task import finite_bounds

    shape = tuple(spec.shape[1:])
    bounds = finite_bounds(spec)
    if bounds is None:
        return gymnasium.spaces.Box(-np.inf, np.inf, shape, np.float32)
    low, high = (b.reshape(-1, *shape)[0].detach().cpu().numpy().astype(np.float32)
                 for b in bounds)
    return gymnasium.spaces.Box(low, high, shape, np.float32)


def rooms_world(layout: str = "nine_rooms", *, seed: int = 0) -> AutoSpecGymEnv:
    """A rooms world (a built-in layout by name) as a Gymnasium env; episodes start in the
    centre of room (0, 0)."""
    from autospec.envs.layouts import get_layout
    from autospec.envs.rooms import RoomsEnv

    return AutoSpecGymEnv(RoomsEnv(get_layout(layout), 1, seed=seed))


def edge_task(scenario: Any, edge: Any, *, start: Any = None, seed: int | None = None,
              device: Any = None) -> AutoSpecGymEnv:
    """The task of one edge of a scenario (see :func:`autospec.edge_env`) as a Gymnasium env."""
    from autospec.one_edge import edge_env

    return AutoSpecGymEnv(edge_env(scenario, edge, num_envs=1, start=start, seed=seed,
                                   device=device))


def register_gymnasium() -> None:
    """Register the rooms worlds (:data:`GYM_IDS`) and ``autospec/EdgeTask-v0`` with Gymnasium
    (again: a no-op)."""
    registry = gymnasium.envs.registration.registry
    for gym_id, layout in GYM_IDS.items():
        if gym_id not in registry:
            gymnasium.register(gym_id, entry_point=f"{__name__}:rooms_world",
                               kwargs={"layout": layout}, max_episode_steps=WORLD_STEPS)
    if EDGE_TASK_ID not in registry:
        gymnasium.register(EDGE_TASK_ID, entry_point=f"{__name__}:edge_task")
