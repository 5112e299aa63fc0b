"""Geodesic distance fields and the "geodesic" edge reward shaping."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from autospec.envs.edge_task import EdgeReward, EdgeTaskTransform, make_edge_env
from autospec.envs.geodesic import GeodesicField, geodesic_field
from autospec.envs.layouts import NINE_ROOMS, room_centre
from autospec.envs.rooms import RoomsEnv
from autospec.envs.samplers import FixedSampler
from autospec.specs import EVERYTHING, Box

OPEN = (Box((0.0, 0.0), (10.0, 10.0)),)
CORNER = Box((0.0, 0.0), (1.0, 1.0))
R00, R10, R20 = room_centre(0, 0), room_centre(1, 0), room_centre(2, 0)


@settings(max_examples=40, deadline=None)
@given(st.floats(1.0, 9.9), st.floats(1.0, 9.9))
def test_in_open_space_the_field_is_the_straight_distance_within_the_grid_error(x, y) -> None:
    field = geodesic_field(OPEN, CORNER, EVERYTHING, 0.1)
    d = float(field(torch.tensor([[x, y]]))[0])
    straight = float(CORNER.robustness(torch.tensor([[x, y]]))[0]) * -1.0
    # the 8-connected grid over-estimates by at most 1 / cos(22.5 deg) - 1 (~8%), plus cells
    assert straight - 0.15 <= d <= straight * 1.0824 + 0.3


def test_walls_make_the_way_round_through_the_door() -> None:
    field = GeodesicField(NINE_ROOMS.free_boxes(), R20, EVERYTHING, 0.1)
    # R00 and R20 are joined through R10 by two centred doors: the straight way is the way
    assert float(field(torch.tensor([[4.0, 4.0]]))[0]) == pytest.approx(19.0, abs=0.3)
    # from the corner of R00 the path bends at the door (4, 9) -> (9.x, 4) ...
    corner = float(field(torch.tensor([[1.0, 7.5]]))[0])
    assert corner > math.dist((1.0, 7.5), (23.0, 5.0)) + 0.3
    # ... and a state in a wall, or one that cannot reach the target, is infinitely far
    assert math.isinf(float(field(torch.tensor([[9.0, 1.0]]))[0]))


def test_the_safety_region_is_avoided_and_can_cut_the_target_off() -> None:
    around = GeodesicField(NINE_ROOMS.free_boxes(), R20, EVERYTHING - R10, 0.1)
    straight = GeodesicField(NINE_ROOMS.free_boxes(), R20, EVERYTHING, 0.1)
    s = torch.tensor([[4.0, 4.0]])
    assert float(around(s)[0]) > float(straight(s)[0]) + 0.3       # round R10's centre
    assert math.isinf(float(around(torch.tensor([[14.0, 4.0]]))[0]))  # inside R10: unsafe
    # a safety region that closes the door between R10 and R20 cuts R20 off from R00
    door = Box((18.0, 0.0), (20.0, 28.0))
    cut = GeodesicField(NINE_ROOMS.free_boxes(), R20, EVERYTHING - door, 0.1)
    assert math.isinf(float(cut(s)[0]))
    assert cut.max_distance > 0.0 and cut.open_cells < straight.open_cells


def test_bad_fields_are_refused_and_fields_are_shared() -> None:
    with pytest.raises(ValueError, match="cell must be a positive"):
        GeodesicField(OPEN, CORNER, EVERYTHING, 0.0)
    with pytest.raises(ValueError, match="2-D only"):
        GeodesicField((Box((0.0, 0.0, 0.0), (1.0, 1.0, 1.0)),), CORNER, EVERYTHING, 0.1)
    a = geodesic_field(OPEN, CORNER, EVERYTHING, 0.5)
    assert geodesic_field(OPEN, CORNER, EVERYTHING, 0.5) is a
    assert geodesic_field(OPEN, CORNER, EVERYTHING, 0.25) is not a


def _first_step(shaping: str, start: tuple[float, float], safety=EVERYTHING):
    """The reward of standing still at ``start`` (edge to R20) and the transform."""
    env = make_edge_env(RoomsEnv(NINE_ROOMS, 1, seed=0), R20, safety,
                        FixedSampler(torch.tensor(start)), horizon=5,
                        reward=EdgeReward(shaping=shaping, geodesic_cell=0.1))
    (transform,) = [t for t in env.transform if isinstance(t, EdgeTaskTransform)]
    td = env.reset()
    td["action"] = torch.tensor([[-1.0, 0.0]])          # speed 0: stay where you are
    return float(env.step(td)["next", "reward"][0, 0]), transform


def test_geodesic_shaping_pays_minus_the_path_length_left() -> None:
    # in front of R10's centre the straight line crosses it: the geodesic is longer
    start, safety = (12.9, 4.0), EVERYTHING - R10
    straight, plain = _first_step("distance", start, safety)
    geo, transform = _first_step("geodesic", start, safety)
    assert transform.scale >= plain.scale == pytest.approx(math.hypot(28.0, 28.0))
    d = float(transform.geodesic(torch.tensor([start]))[0])
    assert geo == pytest.approx(-d / transform.scale, abs=1e-5)
    assert -geo * transform.scale > -straight * plain.scale + 0.5
    # where the straight line is free, both agree up to the grid
    straight, plain = _first_step("distance", (4.0, 4.0))
    geo, transform = _first_step("geodesic", (4.0, 4.0))
    assert geo * transform.scale == pytest.approx(straight * plain.scale, abs=0.3)


def test_geodesic_shaping_needs_a_rooms_world() -> None:
    from autospec.envs.point3d import Point3DEnv
    with pytest.raises(ValueError, match="shaping='geodesic' needs a rooms world"):
        make_edge_env(Point3DEnv(1), Box((0.0, 0.0, 0.0), (0.1, 0.1, 0.1)),
                      reward=EdgeReward(shaping="geodesic"))
    with pytest.raises(ValueError, match="geodesic_cell"):
        EdgeReward(shaping="geodesic", geodesic_cell=-1.0)
    with pytest.raises(ValueError, match="geodesic field goes with"):
        EdgeTaskTransform(R20, EVERYTHING, 2, scale=1.0, success_bonus=1.0,
                          violation_penalty=1.0, shaping="distance",
                          geodesic=geodesic_field(OPEN, CORNER, EVERYTHING, 0.5))


def test_reaches_over_approximates_and_tolerates_states_on_cell_boundaries() -> None:
    sealed = EVERYTHING - Box((18.0, 0.0), (20.0, 8.0)) - Box((20.0, 8.0), (28.0, 10.0))
    field = GeodesicField(NINE_ROOMS.free_boxes(), R20, sealed, 0.25)
    assert not bool(field.reaches(torch.tensor([[4.0, 4.0], [14.0, 4.0]])).any())   # R20 cut off
    assert bool(field.reaches(torch.tensor([[24.0, 4.0]])).all())                  # inside it
    open_ = GeodesicField(NINE_ROOMS.free_boxes(), R20, EVERYTHING, 0.25)
    # (8.0, 4.0): on the boundary between a room cell and a door cell; (0.0, 0.0): a corner
    edge_states = torch.tensor([[8.0, 4.0], [0.0, 0.0], [4.0, 8.0]])
    assert bool(open_.reaches(edge_states).all())


def test_unreachable_edges_are_named_only_in_worlds_with_a_map() -> None:
    import dataclasses
    from autospec.edges import EdgeTask, unreachable_reason
    from autospec.envs.samplers import RegionSampler
    from autospec.world import World
    start = RegionSampler(R00, 2)
    sealed = EVERYTHING - Box((18.0, 0.0), (20.0, 8.0)) - Box((20.0, 8.0), (28.0, 10.0))
    blind = World("no map", lambda n: RoomsEnv(NINE_ROOMS, n), start, 2)
    mapped = dataclasses.replace(blind, free_boxes=NINE_ROOMS.free_boxes())
    cut, open_ = EdgeTask(start, R20, sealed, 20), EdgeTask(start, R20, EVERYTHING, 20)
    assert unreachable_reason(blind, cut, "0" * 20) is None
    assert "no path through free and safe space" in unreachable_reason(mapped, cut, "0" * 20)
    assert unreachable_reason(mapped, open_, "0" * 20) is None


def test_edges_beyond_the_horizon_are_skipped_and_those_within_it_are_not() -> None:
    import dataclasses
    from autospec.edges import EdgeTask, unreachable_reason
    from autospec.envs.geodesic import greedy_descent
    from autospec.envs.layouts import MAX_STEP
    from autospec.envs.rooms import layout_tensors, rooms_step
    from autospec.envs.samplers import RegionSampler
    from autospec.world import World
    r02, r22 = room_centre(0, 2), room_centre(2, 2)
    start = RegionSampler(r02, 2)
    blind = World("9 rooms", lambda n: RoomsEnv(NINE_ROOMS, n), start, 2,
                  free_boxes=NINE_ROOMS.free_boxes())
    mapped = dataclasses.replace(blind, max_step=MAX_STEP)
    # R02 -> R22: the door between them is blocked, the way round is ~6 rooms long
    far = EdgeTask(start, r22, EVERYTHING, 20)
    assert unreachable_reason(blind, far, "0" * 20) is None          # no step bound: trained
    reason = unreachable_reason(mapped, far, "0" * 20)
    assert "20 steps of at most 1 cannot get there" in reason
    # the bound never skips an edge the field's greedy descent completes in its horizon
    tables = layout_tensors(NINE_ROOMS)
    s0 = start(64, torch.Generator().manual_seed(0))
    field = geodesic_field(NINE_ROOMS.free_boxes(), r22, EVERYTHING, 0.25)
    d = greedy_descent(field, r22, EVERYTHING, lambda s, a: rooms_step(s, a, tables), s0, 120)
    assert bool(d.reached.any())
    fastest = int(d.steps[d.reached].min())
    assert unreachable_reason(mapped, EdgeTask(start, r22, EVERYTHING, fastest), "0" * 20) is None


def test_directions_follow_the_shortest_path_and_stop_where_it_ends() -> None:
    field = GeodesicField(NINE_ROOMS.free_boxes(), R20, EVERYTHING, 0.25)
    d = field.direction(torch.tensor([[4.0, 4.0], [14.0, 4.0], [24.0, 4.0], [9.0, 1.0]]))
    assert torch.allclose(d[:2], torch.tensor([[1.0, 0.0], [1.0, 0.0]]))   # down the doors
    assert torch.isnan(d[2:]).all()               # inside the target; in a wall (cut off)
    # from R01 the way to R20 first heads for the door into R00 (y decreasing)
    assert float(field.direction(torch.tensor([[4.0, 14.0]]))[0, 1]) < -0.5


def test_clearance_prices_slivers_but_not_open_space() -> None:
    # a 0.5-wide gap in a wall, and a 4-wide one further along: the narrow way is shorter
    free = (Box((0.0, 0.0), (4.0, 20.0)), Box((4.0, 2.0), (6.0, 2.5)),
            Box((4.0, 5.0), (6.0, 9.0)), Box((6.0, 0.0), (10.0, 20.0)))
    target, s = Box((8.0, 0.0), (10.0, 3.0)), torch.tensor([[1.0, 2.25]])
    plain = GeodesicField(free, target, EVERYTHING, 0.1)
    careful = GeodesicField(free, target, EVERYTHING, 0.1, clearance=0.5)
    assert float(plain(s)[0]) == pytest.approx(7.0, abs=0.3)              # through the sliver
    assert float(careful(s)[0]) > float(plain(s)[0]) + 2.0                # priced out ...
    assert float(careful.direction(s)[0, 1]) > 0.3                        # ... round it
    assert torch.isfinite(careful(s)).all()                               # never cut off
    # far from walls and gaps, clearance changes nothing
    mid_plain = GeodesicField(OPEN, CORNER, EVERYTHING, 0.1)
    mid = GeodesicField(OPEN, CORNER, EVERYTHING, 0.1, clearance=0.5)
    p = torch.tensor([[5.0, 5.0]])
    assert float(mid(p)[0]) == pytest.approx(float(mid_plain(p)[0]), abs=0.2)
    with pytest.raises(ValueError, match="clearance"):
        GeodesicField(OPEN, CORNER, EVERYTHING, 0.1, clearance=-1.0)


def test_greedy_descent_reaches_through_doors_and_not_into_sealed_rooms() -> None:
    from autospec.envs.geodesic import greedy_descent
    from autospec.envs.rooms import layout_tensors, rooms_step
    tables = layout_tensors(NINE_ROOMS)
    step = lambda s, a: rooms_step(s, a, tables)                          # noqa: E731
    starts = R00.sample(64, torch.Generator().manual_seed(0))
    field = geodesic_field(NINE_ROOMS.free_boxes(), R20, EVERYTHING, 0.25, 0.5)
    ok = greedy_descent(field, R20, EVERYTHING, step, starts, 30)
    assert ok.rate == 1.0 and int(ok.steps.max()) <= 25 and not ok.violated.any()
    short = greedy_descent(field, R20, EVERYTHING, step, starts, 5)       # 19 units away
    assert short.rate == 0.0 and (short.steps == -1).all()
    sealed = EVERYTHING - Box((18.0, 0.0), (20.0, 8.0)) - Box((20.0, 8.0), (28.0, 10.0))
    cut = geodesic_field(NINE_ROOMS.free_boxes(), R20, sealed, 0.25, 0.5)
    assert greedy_descent(cut, R20, sealed, step, starts, 60).rate == 0.0


def test_geodesic_features_are_the_edge_envs_and_the_composed_policys() -> None:
    from autospec.composed import Stage
    from autospec.envs.edge_task import TargetFeatures, target_features
    env = make_edge_env(RoomsEnv(NINE_ROOMS, 1, seed=0), R20, EVERYTHING,
                        FixedSampler(torch.tensor([4.0, 14.0])), horizon=5,
                        reward=EdgeReward(shaping="geodesic"))
    (transform,) = [t for t in env.transform if isinstance(t, EdgeTaskTransform)]
    obs = env.reset()["observation"][0]
    s = torch.tensor([[4.0, 14.0]])
    stage = Stage.of(None, R20, 2, transform.geodesic)
    assert torch.allclose(obs[2:], stage.features(s)[0])
    assert torch.allclose(obs[2:], transform.features(s)[0])
    # the angle is the path's (towards the door into R00), not the straight line's
    straight = target_features(s, transform.features.anchor)[0]
    assert float(obs[2]) < float(straight[0]) - 0.3
    assert float(obs[3]) == pytest.approx(float(transform.geodesic(s)[0]), abs=1e-5)
    # inside the target there is no path to follow: the straight features
    inside = torch.tensor([[24.0, 4.5]])
    assert torch.allclose(TargetFeatures(transform.features.anchor, transform.geodesic)(inside),
                          target_features(inside, transform.features.anchor))


def test_the_feasibility_bench_reports_the_oracle_per_edge(tmp_path) -> None:
    from benchmarks.bench_edge_feasibility import main
    rows = main(["reach_refine", "--starts", "40", "--out", str(tmp_path / "f.json")])
    import json
    saved = json.loads((tmp_path / "f.json").read_text())
    assert saved["rows"] == rows and saved["train"] is False
    assert [r["edge"] for r in rows] == ["start->GOAL"]
    (row,) = rows
    # every start can reach the open room within the 30-step horizon; the oracle does
    assert 0 < row["starts"] <= 40 and row["oracle_rate"] == 1.0
    assert row["oracle_steps_median"] <= 30 and row["geodesic_median"] > 0
    assert "ppo_p" not in row


def test_a_policy_that_follows_the_geodesic_features_reaches_the_target() -> None:
    """The features are followable: full speed at the feature angle, nothing learned, takes
    R01 (which must first go back through R00) to R20."""
    from tensordict.nn import TensorDictModule
    from autospec.envs.samplers import RegionSampler
    from autospec.trainers import evaluate

    def make_env(n: int):
        return make_edge_env(RoomsEnv(NINE_ROOMS, n, seed=0), R20, EVERYTHING,
                             RegionSampler(room_centre(0, 1), 2), horizon=40,
                             reward=EdgeReward(shaping="geodesic"))

    class Follow(torch.nn.Module):
        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            return torch.stack((torch.ones_like(obs[..., 2]), obs[..., 2] / math.pi), -1)

    follow = TensorDictModule(Follow(), in_keys=["observation"], out_keys=["action"])
    assert evaluate(follow, make_env, 64).p == 1.0
    # the straight features of DiRL's reward point into the wall between R01 and R11
    straight = lambda n: make_edge_env(RoomsEnv(NINE_ROOMS, n, seed=0), R20, EVERYTHING,  # noqa: E731
                                       RegionSampler(room_centre(0, 1), 2), horizon=40)
    assert evaluate(follow, straight, 64).p == 0.0


def test_the_warm_start_bench_trains_the_second_edge_both_ways(tmp_path) -> None:
    from benchmarks.bench_warm_start import compare
    out = compare("past_refine", "start->MID", "MID->GOAL", tries=1, budget=30_000)
    assert out["first"]["edge"] == "start->MID" and out["budget"] == 30_000
    assert [(r["start"], r["try"]) for r in out["rows"]] == [("fresh", 1), ("warm", 1)]
    assert all(0.0 <= r["p"] <= 1.0 and r["frames"] > 0 for r in out["rows"])
    with pytest.raises(ValueError, match="no edge start->GOAL in past_refine"):
        compare("past_refine", "start->GOAL", "MID->GOAL", budget=2048)


def test_past_refine_fails_from_one_half_of_mid_and_its_split_is_feasible() -> None:
    """past_refine's failure mode is geometric, not a learning accident: within the 25-step
    edge horizon the geodesic oracle brings every state of MID's (1,0) half to GOAL and none of
    its (1,1) half, and it brings every start state into the (1,0) half — the edge PastRefine
    re-learns (from room (0,1) the way leads through (0,0))."""
    from autospec.envs.geodesic import greedy_descent
    from autospec.envs.rooms import in_free_space, layout_tensors, rooms_step
    from autospec.envs.samplers import RegionSampler
    from autospec.scenario import load_scenario
    sc = load_scenario("past_refine")
    world, graph = sc.world(), sc.graph
    base = world.make_base_env(1)
    tables = layout_tensors(base.layout)
    base.close()
    step = lambda s, a: rooms_step(s, a, tables)                          # noqa: E731
    gen = torch.Generator().manual_seed(0)
    good, dead = Box((10.0, 0.0), (18.0, 8.0)), Box((10.0, 10.0), (18.0, 18.0))
    goal = graph.vertex("GOAL").region
    to_goal = geodesic_field(world.free_boxes, goal, EVERYTHING, 0.25, 0.5)
    h = world.edge_horizon
    for half, rate in ((good, 1.0), (dead, 0.0)):
        s0 = RegionSampler(half, 2)(200, gen)
        s0 = s0[in_free_space(s0, tables)]
        assert greedy_descent(to_goal, goal, EVERYTHING, step, s0, h).rate == rate
    starts = world.initial(200, gen)
    to_good = geodesic_field(world.free_boxes, good, EVERYTHING, 0.25, 0.5)
    assert greedy_descent(to_good, good, EVERYTHING, step, starts, h).rate == 1.0
