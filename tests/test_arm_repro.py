"""Reproducible arm runs: the same seed and actions give the same PyBullet trajectories, in this
process and in another, and an edge learned in a worker is the edge learned here."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

pytest.importorskip("panda_gym", reason="panda-gym is not installed (pip install -e '.[panda]')")

ROOT = Path(__file__).resolve().parents[1]


def trajectory(n: int = 2, steps: int = 80, seed: int = 0) -> torch.Tensor:
    """Observations ``[steps + 1, n, 6]`` of ``n`` panda_wall copies under fixed random actions,
    with a reset of every other copy every 20 steps (the arm reaches the table, where contacts
    begin: without sorted contact pairs the trajectories then part in most runs)."""
    from autospec.envs.panda import make_panda_wall_env

    env = make_panda_wall_env(n, seed=seed)
    actions = torch.rand(steps, n, 3, generator=torch.Generator().manual_seed(1)) * 2 - 1
    env.set_seed(seed)
    obs = [env.reset()["observation"]]
    for t, a in enumerate(actions):
        obs.append(env.step(TensorDict({"action": a}, [n]))["next", "observation"])
        if t % 20 == 19:
            rows = (torch.arange(n) % 2 == (t // 20) % 2)[:, None]
            env.reset(TensorDict({"_reset": rows}, [n]))
    env.close()
    return torch.stack(obs)


def test_the_same_seed_gives_the_same_observations_after_resets_and_fixed_actions():
    first = trajectory()
    for _ in range(8):
        assert torch.equal(trajectory(), first)
    assert not torch.equal(trajectory(seed=1)[0], first[0])      # the seed draws the starts


def test_another_process_gives_the_same_observations(tmp_path):
    out = tmp_path / "obs.pt"
    code = ("import sys, torch; sys.path.insert(0, sys.argv[2]); "
            "from test_arm_repro import trajectory; torch.save(trajectory(), sys.argv[1])")
    subprocess.run([sys.executable, "-c", code, str(out), str(ROOT / "tests")], check=True,
                   cwd=ROOT, capture_output=True, timeout=120)
    assert torch.equal(torch.load(out), trajectory())


def _digest(outcome) -> tuple[str, float, list[float]]:
    h = hashlib.sha256()
    for _, v in sorted(outcome.policy.state_dict().items()):
        h.update(v.detach().contiguous().numpy().tobytes())
    return h.hexdigest(), outcome.p, outcome.evaluation.end_states.flatten().tolist()


@pytest.mark.slow
def test_an_arm_edge_learned_in_a_worker_is_the_edge_learned_in_the_main_process():
    from autospec.edges import EdgeOutcome, EdgeTask, learn_payload, learn_task
    from autospec.pool import EdgePool
    from autospec.scenario import load_scenario
    from autospec.trainers.config import PPOConfig
    from autospec.trainers.ppo import PPOLearner

    scenario = load_scenario("panda_wall")
    world = scenario.world()
    learner = PPOLearner(PPOConfig.preset("fast", num_envs=4, frames_per_batch=256,
                                          minibatch_size=64, reward_scale=1.0))
    graph = scenario.graph
    edge = graph.out_edges(graph.source)[0]
    task = EdgeTask(world.initial, graph.target_region(edge), edge.safety, world.edge_horizon,
                    world.edge_reward)
    here = _digest(learn_task(world, learner, task, "edge", 512, 8))
    pool = EdgePool(scenario.world, learner, 1)
    try:
        pool.submit("edge", learn_payload, task, "edge", 512, 8)
        there = _digest(EdgeOutcome.from_payload(pool.take("edge"), learner))
    finally:
        pool.close()
    assert there == here
