"""Gymnasium: the rooms worlds and the edge tasks, registered by ``import autospec``."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import autospec  # noqa: F401  (registers the ids)
from autospec.envs.gym import GYM_IDS, AutoSpecGymEnv


@pytest.mark.parametrize("gym_id", sorted(GYM_IDS))
def test_the_rooms_worlds_pass_gymnasiums_env_checker(gym_id):
    env = gymnasium.make(gym_id)
    check_env(env.unwrapped)
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.float32 and obs.shape == (2,)
    assert env.observation_space.contains(obs)
    assert 3.0 <= obs[0] <= 5.0 and 3.0 <= obs[1] <= 5.0            # room (0, 0)'s centre
    obs2, _ = env.reset(seed=3)
    assert np.array_equal(obs, obs2)
    steps, truncated = 0, False
    while not truncated:
        obs, reward, terminated, truncated, info = env.step(np.array([1.0, 0.5], np.float32))
        steps += 1
        assert reward == 0.0 and not terminated
    assert steps == 150                                              # max_episode_steps
    assert obs[1] > 5.0                                              # it moved along +y
    env.close()


def test_an_edge_task_steps_to_success_under_gymnasium():
    env = gymnasium.make("autospec/EdgeTask-v0", scenario="default", edge="start->MID1")
    check_env(env.unwrapped)
    obs, info = env.reset(seed=0)
    assert obs.shape == (4,) and set(info) == {"state", "success", "violated"}
    total, done = 0.0, False
    while not done:                 # full speed along the way (the rooms edges' path frame)
        obs, reward, terminated, truncated, info = env.step(np.array([1.0, 0.0], np.float32))
        total += reward
        done = terminated or truncated
    assert terminated and info["success"] and not info["violated"]
    assert total > 0.0
    env.close()


def test_a_batched_env_is_refused():
    with pytest.raises(ValueError, match="one env copy"):
        AutoSpecGymEnv(autospec.edge_env("default", "start->MID1", num_envs=2))
