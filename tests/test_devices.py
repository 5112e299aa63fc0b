"""Devices: every env, sampler and learner runs on the CPU and, where torch finds one, on CUDA."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from autospec.envs.edge_task import make_edge_env
from autospec.envs.layouts import NINE_ROOMS
from autospec.envs.point3d import Point3DEnv, Point3DParams
from autospec.envs.rooms import RoomsEnv
from autospec.envs.samplers import FixedSampler, RegionSampler, StateSetSampler
from autospec.envs.spec_monitor import MONITOR_KEY, make_task_env
from autospec.scenario import parse_scenario
from autospec.specs import EVERYTHING, Box, compile_graph, parse
from autospec.trainers.config import ConfigError, PPOConfig, SACConfig
from autospec.trainers.ppo import PPOLearner
from autospec.trainers.protocol import resolve_device
from autospec.trainers.sac import SACLearner

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
"""the devices of this machine (CUDA only where torch finds it)"""

L = NINE_ROOMS
START, TARGET = L.room_centre(0, 0), L.room_centre(1, 0)


def on(device: str, *tensors: torch.Tensor) -> bool:
    return all(t.device.type == device for t in tensors)


def edge_factory(device: str):
    return lambda n: make_edge_env(RoomsEnv(L, n, seed=1, device=device), TARGET, EVERYTHING,
                                   RegionSampler(START, 2), 20)


@pytest.mark.parametrize("device", DEVICES)
def test_a_rooms_env_keeps_its_state_tables_generator_and_specs_on_its_device(device):
    env = RoomsEnv(L, 16, seed=0, action_noise=0.05, device=device)
    check_env_specs(env)
    ro = env.rollout(6)
    assert env.device.type == device and env.generator.device.type == device
    assert on(device, env.tables.gaps_flat, env.positions, ro["next", "state"],
              ro["next", "reward"], ro["next", "done"], env.action_spec.space.low,
              env.observation_spec["state"].space.high)
    assert bool((ro["next", "state"] != ro["state"]).any())      # the random actions moved it


@pytest.mark.parametrize("device", DEVICES)
def test_the_rooms_dynamics_agree_across_devices(device):
    actions = torch.rand(10, 32, 2, generator=torch.Generator().manual_seed(3)) * 2 - 1
    paths = {}
    for dev in ("cpu", device):
        env = RoomsEnv(L, 32, start_sampler=FixedSampler(torch.tensor([4.0, 4.0])), device=dev)
        td, states = env.reset(), []
        for a in actions:
            td["action"] = a.to(dev)
            td = env.step(td)["next"]
            states.append(td["state"].cpu())
        paths[dev] = torch.stack(states)
    assert torch.allclose(paths["cpu"], paths[device], atol=1e-5)


@pytest.mark.parametrize("device", DEVICES)
def test_a_point3d_env_runs_on_its_device(device):
    wall = Box((-0.15, 0.05, 0.0), (0.15, 0.07, 0.3))
    env = Point3DEnv(8, Point3DParams(wall=wall), seed=2, device=device)
    check_env_specs(env)
    ro = env.rollout(5)
    assert env.generator.device.type == device
    assert on(device, ro["next", "state"], ro["next", "reward"], *env._t.values())
    assert not bool(wall.contains(ro["next", "state"].cpu()).any())


@pytest.mark.parametrize("device", DEVICES)
def test_samplers_draw_on_the_generator_device_and_reproduce(device):
    states = torch.tensor([[4.0, 4.0], [12.0, 4.0], [4.0, 12.0]])
    for sampler in (RegionSampler(START, 2), StateSetSampler(states),
                    FixedSampler(torch.tensor([4.0, 4.0]))):
        a = sampler(50, torch.Generator(device=device).manual_seed(7))
        b = sampler(50, torch.Generator(device=device).manual_seed(7))
        assert a.shape == (50, 2) and a.dtype == torch.float32 and on(device, a)
        assert torch.equal(a, b)
    drawn = RegionSampler(START, 2)(200, torch.Generator(device=device).manual_seed(0))
    assert bool(START.contains(drawn.cpu()).all())


@pytest.mark.parametrize("device", DEVICES)
def test_the_edge_env_and_the_task_env_follow_their_base_env_device(device):
    env = edge_factory(device)(8)
    check_env_specs(env)
    ro = env.rollout(25, break_when_any_done=False)
    assert on(device, ro["next", "observation"], ro["next", "reward"], ro["next", "success"])
    graph = compile_graph(parse("achieve R10", {"R10": TARGET.named("R10")}))
    task = make_task_env(RoomsEnv(L, 8, device=device), graph, 15)
    check_env_specs(task)
    ro = task.rollout(15, break_when_any_done=False)
    assert on(device, ro["next", MONITOR_KEY], ro["next", "observation"], ro["next", "reward"])


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("learner", ["ppo", "sac"])
def test_a_learner_trains_on_its_device_and_hands_the_policy_back_on_the_env_device(
        device, learner):
    if learner == "ppo":
        algo = PPOLearner(PPOConfig.preset("fast").replace(
            num_envs=16, frames_per_batch=256, minibatch_size=128, num_epochs=1, device=device))
    else:
        algo = SACLearner(SACConfig(num_envs=16, frames_per_batch=64, init_random_frames=64,
                                    batch_size=64, device=device))
    result = algo.train(edge_factory("cpu"), 512, torch.Generator().manual_seed(0))
    assert result.env_steps >= 512
    assert all(p.device.type == "cpu" for p in result.policy.parameters())
    assert result.info["config"]["device"] == device


def test_auto_is_cuda_where_available_and_a_missing_or_unknown_device_is_refused():
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    assert resolve_device("cpu") == torch.device("cpu")
    with pytest.raises(ConfigError, match=r"\[train\] device.*'gpu'"):
        resolve_device("gpu")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="no CUDA device"):
            resolve_device("cuda")
        with pytest.raises(ConfigError, match="no CUDA device"):
            PPOLearner(PPOConfig.preset("fast").replace(device="cuda")).train(
                edge_factory("cpu"), 64, torch.Generator().manual_seed(0))


def test_a_scenario_sets_the_training_device_in_its_train_table():
    tiny = Path(__file__).parent / "data" / "tiny.toml"
    text = tiny.read_text().replace("[train]\n", '[train]\ndevice = "auto"\n')
    assert parse_scenario(text, str(tiny)).train.device == "auto"
    assert parse_scenario(tiny.read_text(), str(tiny)).train.device == "cpu"
