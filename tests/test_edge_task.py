"""The edge-task transform: features, shaped reward, terminations, collectors and rollouts."""

from __future__ import annotations

import math

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs.utils import check_env_specs

from autospec.envs.edge_task import (
    EdgeReward,
    make_edge_env,
    num_target_features,
    target_anchor,
    target_features,
)
from autospec.envs.layouts import NINE_ROOMS, room_box, room_centre
from autospec.envs.rooms import RoomsEnv
from autospec.envs.samplers import FixedSampler, RegionSampler, StateSetSampler
from autospec.specs import EVERYTHING, NOTHING, Ball, Box, Halfspace, SpecError


R00, R10, R20 = room_centre(0, 0), room_centre(1, 0), room_centre(2, 0)
DIAMETER = math.hypot(28.0, 28.0)  # the 9-rooms state box


class Constant:
    """A policy that always takes the same action."""

    def __init__(self, action):
        self.action = torch.tensor(action, dtype=torch.float32)

    def __call__(self, td):
        return td.set("action", self.action.expand(*td.batch_size, 2).clone())


def edge_env(n=4, target=R10, safety=EVERYTHING, start=None, horizon=20, **kw):
    base = RoomsEnv(NINE_ROOMS, n, seed=0)
    return make_edge_env(base, target, safety, start or RegionSampler(R00, 2), horizon, **kw)


# ---------------------------------------------------------------------- features
def test_target_features_2d_are_angle_and_distance():
    state = torch.tensor([[0.0, 0.0], [4.0, 4.0], [1.0, 1.0]])
    f = target_features(state, torch.tensor([4.0, 4.0]))
    assert f.shape == (3, 2)
    assert f[0].tolist() == pytest.approx([math.pi / 4, math.hypot(4, 4)])
    assert f[1].tolist() == [0.0, 0.0]
    f = target_features(torch.tensor([[5.0, 2.0]]), torch.tensor([[5.0, -1.0]]))
    assert f[0].tolist() == pytest.approx([-math.pi / 2, 3.0])
    # plain tensors of any batch shape, as the composed policy uses it
    assert target_features(torch.zeros(2, 5, 2), torch.ones(2)).shape == (2, 5, 2)


def test_target_features_general_dimension_and_free_coordinates():
    f = target_features(torch.tensor([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]]),
                        torch.tensor([1.0, 2.0, 3.0]))
    assert f.shape == (2, 4) and num_target_features(3) == 4
    assert f[0].tolist() == [0.0, 0.0, 0.0, 0.0]
    assert f[1].tolist() == pytest.approx([1 / math.sqrt(14), 2 / math.sqrt(14),
                                           3 / math.sqrt(14), math.sqrt(14)])
    # nan anchor coordinates are ignored
    g = target_features(torch.tensor([[0.0, 7.0]]), torch.tensor([3.0, math.nan]))
    assert g[0].tolist() == pytest.approx([0.0, 3.0])
    with pytest.raises(ValueError, match="anchor has 2 coordinates"):
        target_features(torch.zeros(1, 3), torch.zeros(2))


def test_target_anchor_centre_and_fallbacks():
    assert target_anchor(R20, 2).tolist() == [24.0, 4.0]
    assert target_anchor(Ball((1.0, 2.0, 3.0), 1.0), 3).tolist() == [1.0, 2.0, 3.0]
    half = target_anchor(Halfspace((1.0, 0.0), 5.0), 2)          # x <= 5
    assert half[0].item() == 5.0 and math.isnan(half[1].item())
    assert torch.isnan(target_anchor(EVERYTHING - R20, 2)).all()
    only_y = target_anchor(Box((2.0,), (4.0,), (1,)), 3)
    assert math.isnan(only_y[0]) and only_y[1].item() == 3.0 and math.isnan(only_y[2])
    with pytest.raises(SpecError, match="only 2 dimension"):
        target_anchor(Box((0.0,) * 3, (1.0,) * 3), 2)


# ---------------------------------------------------------------------- the env
def test_specs_keys_and_observation():
    env = edge_env()
    check_env_specs(env)
    td = env.reset()
    assert td["observation"].shape == (4, 4)
    assert torch.equal(td["observation"][:, :2], td["state"])
    assert torch.allclose(td["observation"][:, 2:], target_features(td["state"],
                                                                    torch.tensor([14.0, 4.0])))
    assert not td["success"].any() and not td["violated"].any()
    out = env.rollout(3, Constant([0.0, 0.0]))
    nxt = out["next"]
    for key in ("success", "violated", "terminated", "truncated", "done"):
        assert nxt[key].shape == (4, 3, 1) and nxt[key].dtype == torch.bool
    assert torch.equal(nxt["observation"][..., :2], nxt["state"])


def test_reaching_the_target_succeeds_with_the_documented_reward():
    # start 0.6 above R10 = [13, 15] x [3, 5]; one step of +1 in x enters it
    env = edge_env(n=2, start=FixedSampler(torch.tensor([12.4, 4.0])))
    out = env.rollout(5, Constant([1.0, 0.0]), break_when_any_done=False)
    nxt = out["next"]
    assert nxt["success"][:, 0].all() and nxt["terminated"][:, 0].all()
    assert not nxt["violated"].any()
    rho = 0.4  # at x = 13.4 the box's nearest face is 0.4 away
    assert nxt["reward"][0, 0].item() == pytest.approx(rho / DIAMETER + 1.0, abs=1e-5)
    # the next step starts a fresh episode from the start sampler
    assert out["state"][0, 1].tolist() == pytest.approx([12.4, 4.0])


def test_leaving_the_safe_region_is_violated_and_penalised():
    safety = EVERYTHING - Box((0.0, 5.0), (8.0, 8.0))    # stay out of y > 5 in room (0, 0)
    env = edge_env(n=3, safety=safety, start=FixedSampler(torch.tensor([4.0, 4.6])), horizon=7)
    out = env.rollout(2, Constant([0.0, 0.5]), break_when_any_done=False)  # +0.5 in y
    nxt = out["next"]
    assert nxt["violated"][:, 0].all() and not nxt["success"].any()
    assert nxt["terminated"][:, 0].all() and nxt["done"][:, 0].all()
    rho_target = -math.hypot(13.0 - 4.0, 5.1 - 5.0)      # R10 seen from (4, 5.1)
    assert nxt["reward"][0, 0].item() == pytest.approx(rho_target / DIAMETER - 7.0, abs=1e-5)


def test_progress_shaping_pays_the_change_of_distance_so_a_detour_nets_zero():
    # away from R10 for 3 unit steps (angle pi), back for 3: the shaping terms cancel; a
    # standstill (speed -1 -> 0) pays nothing
    start = torch.tensor([6.0, 4.0])
    env = edge_env(n=1, start=FixedSampler(start), horizon=20,
                   reward=EdgeReward(shaping="progress"))
    away = env.rollout(3, Constant([1.0, 1.0]), break_when_any_done=False)
    back = env.rollout(3, Constant([1.0, 0.0]), break_when_any_done=False,
                       auto_reset=False, tensordict=away[..., -1]["next"].exclude("reward"))
    r_away, r_back = away["next", "reward"].sum().item(), back["next", "reward"].sum().item()
    assert r_away == pytest.approx(-3.0 / DIAMETER, abs=1e-5)   # R10's face is at x = 13
    assert r_away + r_back == pytest.approx(0.0, abs=1e-5)
    wait = env.rollout(4, Constant([-1.0, 0.0]), break_when_any_done=False)
    assert wait["next", "reward"].abs().max().item() < 1e-6
    plain = edge_env(n=1, start=FixedSampler(start)).rollout(1, Constant([-1.0, 0.0]))
    assert plain["next", "reward"].item() == pytest.approx(-7.0 / DIAMETER, abs=1e-5)
    with pytest.raises(ValueError, match="shaping must be one of"):
        EdgeReward(shaping="sparse")


def test_target_and_violation_on_the_same_step_is_a_violation():
    env = edge_env(n=1, target=Box((0.0, 5.0), (8.0, 8.0)), safety=EVERYTHING - Box((0.0, 5.0),
                   (8.0, 8.0)), start=FixedSampler(torch.tensor([4.0, 4.6])))
    nxt = env.rollout(1, Constant([0.0, 0.5]))["next"]
    assert nxt["violated"].all() and not nxt["success"].any()


def test_horizon_truncates_and_rewards_stay_finite_for_infinite_robustness():
    for target in (NOTHING, EVERYTHING):
        env = edge_env(n=2, target=target, horizon=3)
        out = env.rollout(7, Constant([0.0, 0.0]), break_when_any_done=False)
        r = out["next", "reward"]
        assert torch.isfinite(r).all()
        if target is NOTHING:
            assert (r == -1.0).all()
            assert out["next", "truncated"][:, :, 0].tolist() == [[False, False, True] * 2
                                                                  + [False]] * 2
            assert out["next", "step_count"].max() == 3
        else:
            assert out["next", "success"].all()
            assert (r == 2.0).all()              # +1 (clamped robustness) + 1 (bonus)


def test_reward_parameters_are_used_and_checked():
    env = edge_env(n=1, target=NOTHING, reward=EdgeReward(scale=10.0, success_bonus=0.0,
                                                          violation_penalty=3.0))
    assert env.rollout(1, Constant([0.0, 0.0]))["next", "reward"].item() == -1.0
    with pytest.raises(ValueError, match="scale must be > 0"):
        EdgeReward(scale=0.0)


def test_start_sampler_is_installed_on_the_base_env():
    states = torch.tensor([[24.0, 24.0], [14.0, 24.0]])
    env = edge_env(n=64, target=R20, start=StateSetSampler(states))
    s = env.reset()["state"]
    assert ((s == states[0]).all(-1) | (s == states[1]).all(-1)).all()
    assert env.base_env.start_sampler.states is states


def test_clear_errors():
    base = RoomsEnv(NINE_ROOMS, 2)
    with pytest.raises(ValueError, match="horizon must be a positive int"):
        make_edge_env(base, R10, EVERYTHING, RegionSampler(R00, 2), 0)
    with pytest.raises(SpecError, match="only 2 dimension"):
        make_edge_env(base, Box((0.0,) * 3, (1.0,) * 3), EVERYTHING, None, 5)
    with pytest.raises(ValueError, match=r"expected \(2, 2\)"):
        make_edge_env(base, R10, EVERYTHING, StateSetSampler(torch.zeros(4, 3)), 5)
    with pytest.raises(ValueError, match="not an AutoSpec base env"):
        make_edge_env(object(), R10)


# ---------------------------------------------------------------------- collectors, rollouts
def test_collector_gives_batched_output_with_auto_resets():
    env = edge_env(n=8, target=R20, horizon=5)
    collector = Collector(env, Constant([0.3, 0.0]), frames_per_batch=8 * 12, total_frames=8 * 24,
                          auto_register_policy_transforms=False)
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2
    b = batches[1]
    assert b.batch_size == (8, 12)
    assert b["next", "success"].shape == (8, 12, 1)
    # the horizon truncates every 5 steps, and the next step starts again in R00
    trunc = b["next", "truncated"][..., 0]
    assert trunc.sum(1).min() >= 2
    after = b["state"][:, 1:][trunc[:, :-1]]
    assert R00.contains(after).all()


def test_batched_evaluation_rollout_keeps_going_after_done():
    env = edge_env(n=16, target=R10, horizon=20, start=RegionSampler(room_box(0, 0), 2))
    out = env.rollout(60, Constant([1.0, 0.0]), break_when_any_done=False)
    assert out.batch_size == (16, 60)
    succ = out["next", "success"][..., 0]
    # moving straight down, the first episode succeeds iff it starts in the door's columns
    in_door = ((out["state"][:, 0, 1] >= 3.0) & (out["state"][:, 0, 1] <= 5.0))
    assert 0 < in_door.sum() < 16
    assert succ[in_door, :20].any(1).all()
    assert not succ[~in_door, :20].any()
    ends = out["next", "done"][..., 0].sum(1)
    assert (ends >= 3).all()                 # several episodes per row of the rollout


class _Heading(torch.nn.Module):
    """Full speed; heading ``turn`` in the path frame, or along the angle feature plus
    ``turn`` in the world's frame."""

    def __init__(self, world_frame: bool, turn: float) -> None:
        super().__init__()
        self.world_frame, self.turn = world_frame, turn

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        heading = torch.full_like(obs[..., -2], self.turn)
        if self.world_frame:
            heading = heading + obs[..., -2] * (1.0 / math.pi)
        return torch.stack((torch.ones_like(heading), heading), -1)


@pytest.mark.parametrize("shaping", ["distance", "geodesic"])
def test_the_path_frame_is_the_world_frame_turned_by_the_angle_feature(shaping):
    """A path-frame policy and its world-frame twin walk the same trajectories, and the
    collected actions stay the policy's own (what PPO's log-probabilities are taken of)."""
    from tensordict.nn import TensorDictModule

    rollouts = []
    for frame in ("path", "world"):
        env = edge_env(16, target=R10, start=RegionSampler(room_box(0, 0), 2), horizon=15,
                       reward=EdgeReward(shaping=shaping, action_frame=frame))
        env.set_seed(3)
        policy = TensorDictModule(_Heading(frame == "world", 0.0), in_keys=["observation"],
                                  out_keys=["action"])
        rollouts.append(env.rollout(15, policy, break_when_any_done=False))
    path, world = rollouts
    assert torch.equal(path["next", "state"], world["next", "state"])
    assert bool((path["action"][..., 1] == 0.0).all())
    assert not bool((world["action"][..., 1] == 0.0).all())
    assert bool(path["next", "success"].any())


def test_the_path_frame_needs_a_heading_world():
    from autospec.envs.point3d import Point3DEnv

    with pytest.raises(ValueError, match="action_frame='path' needs a world whose action is a "
                                         "heading"):
        make_edge_env(Point3DEnv(2), Box((0.0, 0.0, 0.0), (0.1, 0.1, 0.1)),
                      reward=EdgeReward(action_frame="path"))
