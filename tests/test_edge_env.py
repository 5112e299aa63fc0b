"""``autospec.edge_env``: the TorchRL env of one edge, and the own-loop example that trains
on it."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch
from torchrl.envs import StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

import autospec
from autospec.edges import EdgeTask
from autospec.envs import EdgeTaskTransform, RegionSampler, StateSetSampler
from autospec.scenario import load_scenario
from autospec.specs import SpecError
from autospec.trainers import evaluate

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "own_torchrl_loop.py"


@pytest.fixture(scope="module")
def demo():
    return load_scenario("default")


def _base(env):
    return env.base_env


def test_edge_env_is_the_env_the_search_trains_the_edge_on(demo):
    env = autospec.edge_env(demo, "start->MID1", num_envs=8, seed=1)
    assert isinstance(env, TransformedEnv) and env.batch_size == (8,)
    task, counter = env.transform[0], env.transform[1]
    assert isinstance(task, EdgeTaskTransform) and isinstance(counter, StepCounter)
    world, graph = demo.world(), demo.graph
    edge = graph.edge("start", "MID1")
    assert task.target == graph.target_region(edge) and task.safety == edge.safety
    assert counter.max_steps == world.edge_horizon
    assert _base(env).start_sampler == world.initial
    # the search's own factory builds the same env: same seed, same rollout
    same = EdgeTask(world.initial, graph.target_region(edge), edge.safety, world.edge_horizon,
                    world.edge_reward).env_factory(world)(8)
    same.set_seed(1)
    a, b = (e.rollout(5, _follow_policy(), break_when_any_done=False) for e in (env, same))
    assert torch.equal(a["state"], b["state"]) and torch.equal(a["observation"],
                                                               b["observation"])
    check_env_specs(env)


def test_edges_are_named_by_edge_key_or_arrow_string(demo):
    edge = demo.graph.edge("MID1", "GOAL")
    for name in (edge, ("MID1", "GOAL"), "MID1->GOAL", " MID1 -> GOAL "):
        env = autospec.edge_env(demo, name, num_envs=2)
        assert env.transform[0].target == demo.graph.target_region(edge)
    with pytest.raises(SpecError, match=r"no edge A->B in the graph; its edges: \['start->MID1'"):
        autospec.edge_env(demo, "A->B")
    with pytest.raises(SpecError, match="SOURCE->TARGET"):
        autospec.edge_env(demo, "MID1 GOAL")


def test_start_states_from_a_region_or_from_a_predecessors_arrivals(demo):
    mid1 = demo.regions["MID1"].region
    # the source vertex's region by default, or a region named in the scenario
    for start in (None, "MID1", mid1):
        env = autospec.edge_env(demo, "MID1->GOAL", num_envs=64, start=start)
        assert isinstance(_base(env).start_sampler, RegionSampler)
        assert bool(mid1.contains(env.reset()["state"]).all())
    # a trained predecessor's arrival states: here a policy heading for the target's anchor
    ev = evaluate(_follow_policy(), lambda n: autospec.edge_env(demo, "start->MID1",
                                                                num_envs=n), n=64)
    assert ev.successes > 0
    for start in (ev, ev.arrival_states):
        env = autospec.edge_env(demo, "MID1->GOAL", num_envs=32, start=start)
        assert isinstance(_base(env).start_sampler, StateSetSampler)
        starts = env.reset()["state"]
        assert bool((starts[:, None] == ev.arrival_states[None]).all(-1).any(1).all())
    with pytest.raises(SpecError, match="no such region"):
        autospec.edge_env(demo, "MID1->GOAL", start="NOWHERE")
    with pytest.raises(TypeError, match="start must be"):
        autospec.edge_env(demo, "MID1->GOAL", start=3.5)


def test_region_starts_over_several_rooms_avoid_the_walls_between_them():
    # generated:4 is a `past` task: MID is one box over two rooms, with their wall inside it
    scenario = load_scenario("generated:4")
    mid = scenario.regions["MID"].region
    world = scenario.world()
    free = world.free_boxes
    walls = torch.rand(20_000, 2, generator=torch.Generator().manual_seed(0))
    lo, hi = (torch.as_tensor(b, dtype=torch.float32) for b in mid.bounding_box())
    inside_mid = mid.contains(lo + walls * (hi - lo))
    in_free = torch.stack([b.contains(lo + walls * (hi - lo)) for b in free]).any(0)
    assert bool((inside_mid & ~in_free).any()), "the test needs a region that covers a wall"
    env = autospec.edge_env(scenario, "MID->GOAL", num_envs=512, seed=0)
    starts = env.reset()["state"]
    assert bool(mid.contains(starts).all())
    assert bool(torch.stack([b.contains(starts) for b in free]).any(0).all())


def test_a_scenario_by_name_and_the_cpu_device(demo):
    env = autospec.edge_env("or_refine", "start->MID1", num_envs=4, device="cpu")
    assert env.device == torch.device("cpu") and env.rollout(3).batch_size == (4, 3)
    with pytest.raises(ValueError, match="num_envs must be a positive int"):
        autospec.edge_env(demo, "start->MID1", num_envs=0)


def _follow_policy():
    """Full speed along the way to the target: heading 0 in the path frame of rooms edges."""
    from tensordict.nn import TensorDictModule

    return TensorDictModule(
        lambda obs: torch.stack((torch.ones_like(obs[..., -2]), torch.zeros_like(obs[..., -2])),
                                -1),
        in_keys=["observation"], out_keys=["action"])


def _load_example():
    spec = importlib.util.spec_from_file_location("own_torchrl_loop", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_the_own_torchrl_loop_example_learns_the_edge():
    """The README's example, 20k frames (seconds): PPO written with TorchRL parts only learns
    start -> MID1 of the demo scenario — the critic's loss falls and episodes begin to
    succeed (none does at first)."""
    threads = torch.get_num_threads()
    try:
        out = _load_example().train_edge(frames=20_480, seed=0)
    finally:
        torch.set_num_threads(threads)
    rates, losses = out["success_rates"], out["critic_losses"]
    assert len(losses) == 20 and len(rates) >= 10
    assert rates[0] == 0.0 and max(rates[-5:]) >= 0.3
    assert sum(losses[-3:]) / 3 < 0.5 * sum(losses[:3]) / 3
    assert 0.0 <= out["final_p"] <= 1.0
