"""The composed policy: stages keep their edges' horizons, and end to end it scores what the
path estimate (the product of its edges' evaluations) predicts."""

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict.nn import TensorDictModule

from autospec.composed import ComposedPolicy, Stage, path_horizon
from autospec.envs.point3d import Point3DEnv
from autospec.envs.samplers import FixedSampler
from autospec.run import run_scenario
from autospec.scenario import parse_scenario
from autospec.specs import Box
from autospec.trainers.evaluate import wilson_interval


class _Constant(torch.nn.Module):
    """Always the same action (a scripted edge policy)."""

    def __init__(self, action: list[float]) -> None:
        super().__init__()
        self.register_buffer("action", torch.tensor(action))

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.action.expand(*observation.shape[:-1], -1).clone()


def _constant(action: list[float]) -> TensorDictModule:
    return TensorDictModule(_Constant(action), in_keys=["observation"], out_keys=["action"])


START = torch.tensor([0.0, -0.10, 0.15])
NEAR = Box((-0.15, -0.01, 0.0), (0.15, 0.15, 0.3))   # 2 steps of +y from START
FAR = Box((-0.2, 0.12, -0.1), (0.2, 0.2, 0.4))      # 3 more steps of +y


def _run(horizons: tuple[int | None, int | None], steps: int) -> tuple[torch.Tensor, torch.Tensor]:
    env = Point3DEnv(4, start_sampler=FixedSampler(START), seed=0)
    up = _constant([0.0, 1.0, 0.0])
    stages = [Stage.of(up, NEAR, 3, horizon=horizons[0]), Stage.of(up, FAR, 3, horizon=horizons[1])]
    policy = ComposedPolicy(stages, 3)
    policy.reset()
    with torch.no_grad():
        ro = env.rollout(steps, policy, break_when_any_done=False)
    return ro["stage"][0], ro["next", "state"][0]


def test_a_stage_that_reaches_its_target_in_its_horizon_hands_over_and_completes_the_path():
    stage, states = _run((2, 3), 6)
    assert stage.tolist() == [0, 0, 1, 1, 1, 2]
    assert FAR.contains(states[4:5]).all()


def test_a_stage_that_spends_its_horizon_gives_up_and_stands_still():
    stage, states = _run((2, 2), 6)
    assert stage.tolist() == [0, 0, 1, 1, 3, 3]          # 3 = gave up (k + 1)
    assert torch.equal(states[3], states[5])              # the zero action from then on
    assert not FAR.contains(states).any()


def test_a_stage_without_a_horizon_runs_until_it_arrives():
    stage, _ = _run((None, None), 6)
    assert stage.tolist() == [0, 0, 1, 1, 1, 2]
    assert path_horizon([Stage.of(None, NEAR, 3, horizon=None)]) is None
    assert path_horizon([Stage.of(None, NEAR, 3, horizon=2), Stage.of(None, FAR, 3, horizon=3)]) == 5


class _PerRow(torch.nn.Module):
    """Fixed actions by position in the batch a stage is handed (copies move at varied speeds)."""

    def __init__(self, actions: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("actions", actions)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.actions[: observation.shape[0]].clone()


@settings(max_examples=25, deadline=None)
@given(horizons=st.lists(st.integers(1, 4), min_size=1, max_size=3),
       edges=st.lists(st.floats(-0.08, 0.14), min_size=3, max_size=3), seed=st.integers(0, 99))
def test_no_copy_spends_more_than_a_stages_horizon_in_it_and_stages_only_move_on(
        horizons: list[int], edges: list[float], seed: int) -> None:
    n = 16
    speeds = torch.rand(n, generator=torch.Generator().manual_seed(seed))
    actions = torch.stack([torch.zeros(n), speeds, torch.zeros(n)], dim=1)
    env = Point3DEnv(n, start_sampler=FixedSampler(START), seed=0)
    stages = []
    for h, y in zip(horizons, sorted(edges)):
        policy = TensorDictModule(_PerRow(actions), in_keys=["observation"], out_keys=["action"])
        stages.append(Stage.of(policy, Box((-0.2, y, -0.1), (0.2, 0.2, 0.4)), 3, horizon=h))
    composed = ComposedPolicy(stages, 3)
    composed.reset()
    with torch.no_grad():
        stage = env.rollout(sum(horizons) + 2, composed, break_when_any_done=False)["stage"]
    k = len(stages)
    for j, h in enumerate(horizons):
        assert int((stage == j).sum(dim=1).max()) <= h
    assert bool((stage[:, 1:] >= stage[:, :-1]).all())          # never back to an earlier stage
    assert set(stage.unique().tolist()) <= set(range(k + 2))


def test_a_stage_horizon_must_be_a_positive_int():
    with pytest.raises(ValueError, match="horizon"):
        Stage.of(None, NEAR, 3, horizon=0)


# The point3d twin of panda_wall, as plain DiRL: START -> RED straight ahead, RED -> GREEN only
# from the part of RED near the gap within its 3 steps. The task horizon (12) is longer than
# the path's 6 steps, so a composed policy that let RED -> GREEN run on would beat the estimate.
TWIN = """
name = "panda_wall_point3d"
[env]
kind = "point3d"
start = "START"
wall_box = [[-0.15, 0.14, 0.29], [-0.14, 0.15, 0.3]]   # out of the way: the horizon limits
edge_horizon = 3
task_horizon = 12
[regions]
START = { box = [[-0.12, -0.10, 0.14], [0.12, -0.06, 0.18]] }
RED = { box = [[-0.14, 0.0, 0.10], [0.14, 0.04, 0.22]] }
GREEN = { box = [[0.09, 0.09, 0.10], [0.14, 0.14, 0.22]] }
[spec]
formula = "(achieve RED ensuring !WALL); (achieve GREEN ensuring !WALL)"
[search]
edge_budget = 8192
eval_episodes = 2048
final_episodes = 4096
refine = false
[train]
preset = "fast"
num_envs = 256
frames_per_batch = 2048
minibatch_size = 512
reward_scale = 1.0
"""


@pytest.mark.slow
def test_the_composed_policy_scores_the_path_estimate_on_the_point3d_twin_of_panda_wall(tmp_path):
    out = run_scenario(parse_scenario(TWIN, "twin.toml"), seed=0, out_dir=tmp_path,
                       log=lambda s: None)
    res = out.result
    assert res["path"] == ["start", "RED", "GREEN"]
    edges = [e for e in res["edges"] if e["status"] == "learned"]
    estimate = res["path_probability_estimate"]
    assert 0.05 < estimate < 0.95                  # neither edge trivial: the check can fail
    c_lo, c_hi = res["success_ci95"]
    # a two-sample test at 99.9%: each edge's evaluation is binomial on its episodes, counted
    # twice because a later edge's start states are a resample of a finite set of arrivals
    # (over seeds the two sides differ by 0.03 rms at 512 and 1024 episodes, with no bias).
    # Overlapping the composed interval with the product of the edges' intervals would leave
    # that second variance out: on one CPU it failed a run whose estimate and composed score
    # were 1.7 and 2.3 sigma either side of what 4096 fresh episodes gave
    se_composed = (c_hi - c_lo) / (2 * 1.96)
    se_estimate = estimate * math.sqrt(sum(
        2 * ((e["success_ci95"][1] - e["success_ci95"][0]) / (2 * 1.96)
             / e["success_probability"]) ** 2 for e in edges))
    assert abs(estimate - res["success_probability"]) <= \
        3.29 * math.hypot(se_composed, se_estimate), (estimate, res["success_ci95"])
    final = res["final_evaluation"]
    assert final["horizon"] == 6
    first, both = final["stages_completed"]
    k = final["episodes"]
    assert both == round(res["success_probability"] * k)
    p1 = edges[0]["success_probability"]
    assert wilson_interval(first, k)[0] - 0.03 <= p1 <= wilson_interval(first, k)[1] + 0.03


def test_a_path_frame_stage_acts_as_its_edge_env_does():
    """A stage whose edge learned in the path frame turns its policy's heading by the same
    angle feature as the edge env: one stage walks the edge env's trajectories."""
    from autospec.envs.edge_task import EdgeReward, make_edge_env
    from autospec.envs.layouts import NINE_ROOMS, room_box, room_centre
    from autospec.envs.rooms import RoomsEnv

    target, start = room_centre(1, 0), FixedSampler(torch.tensor([2.5, 5.5]))
    along = _constant([1.0, 0.0])                  # full speed along the way to the target
    edge = make_edge_env(RoomsEnv(NINE_ROOMS, 2, seed=0), target, start_sampler=start,
                         horizon=15, reward=EdgeReward(action_frame="path"))
    with torch.no_grad():
        expected = edge.rollout(8, along, break_when_any_done=False)["next", "state"]
    base = RoomsEnv(NINE_ROOMS, 2, seed=0, start_sampler=start)
    policy = ComposedPolicy([Stage.of(along, target, 2, horizon=15, path_frame=True)], 2)
    policy.reset()
    with torch.no_grad():
        got = base.rollout(8, policy, break_when_any_done=False)["next", "state"]
    assert torch.equal(got, expected) and bool(room_box(1, 0).contains(got[:, -1]).all())
