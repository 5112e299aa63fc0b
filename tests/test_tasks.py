"""The task generator (autospec.envs.tasks): deterministic, connected, annotated by the oracle,
and loadable as a scenario everywhere a scenario name is accepted."""

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from autospec.envs.oracle import edge_oracle, free_starts, path_oracle, rooms_dynamics
from autospec.envs.tasks import (ORACLE_STARTS, SHAPES, _draw_layout, _one_thread, annotate,
                                 generate_task, generated_seed, layout_connected, task_toml)
from autospec.scenario import load_scenario, parse_scenario
from autospec.specs import SpecError

ONE_PER_SHAPE = range(len(SHAPES))
"""seeds 0-5 draw one task of each shape"""


def test_the_same_seed_draws_the_same_task_and_another_seed_another():
    generate_task.cache_clear()
    first = task_toml(generate_task(3))
    generate_task.cache_clear()
    assert task_toml(generate_task(3)) == first
    assert task_toml(generate_task(9)) != first       # the same shape, another draw


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_every_drawn_layout_is_connected(seed):
    import numpy as np

    layout = _draw_layout(np.random.default_rng(seed))
    assert 3 <= layout.rows <= 5 and 3 <= layout.cols <= 5
    assert layout_connected(layout)


def test_a_layout_with_a_walled_in_room_is_not_connected():
    from autospec.envs.layouts import RoomsLayout

    assert not layout_connected(RoomsLayout(rows=2, cols=2, blocked=(((0, 0), (0, 1)),
                                                                     ((0, 1), (1, 1)))))


def test_every_shape_appears_over_seeds_0_to_49_and_each_generates():
    assert {generate_task(s).shape for s in ONE_PER_SHAPE} == set(SHAPES)
    assert generate_task(5).variant.count("+") == 1                # a combination
    assert {SHAPES[s % len(SHAPES)] for s in range(50)} == set(SHAPES)
    for s in ONE_PER_SHAPE:
        assert layout_connected(generate_task(s).layout)


def test_the_annotations_agree_with_a_direct_oracle_run():
    """Each edge's rate and steps, and the best path's success, recomputed from scratch with
    the same start states."""
    for seed in (1, 4):                                 # an or task, a past task
        with _one_thread():
            _check_annotations(generate_task(seed))


def _check_annotations(task) -> None:
    graph, lay = task.graph, task.layout
    free, step = lay.free_boxes(), rooms_dynamics(lay)
    gen = torch.Generator().manual_seed(task.oracle_seed)
    for e in graph.edges:
        region = task.regions["START"] if e.source == graph.source \
            else graph.vertex(e.source).region
        starts = free_starts(lay, region, ORACLE_STARTS, gen)
        direct = edge_oracle(free, step, starts, graph.target_region(e), e.safety,
                             task.edge_horizon)
        assert task.oracle.edges[str(e)].to_dict() == direct.to_dict()
    starts = free_starts(lay, task.regions["START"], ORACLE_STARTS, gen)
    best = max(path_oracle(graph, p, free, step, starts, task.edge_horizon).success
               for p in graph.paths())
    assert task.oracle.bound == best
    again = annotate(lay, graph, task.regions["START"], task.edge_horizon, task.oracle_seed)
    assert again.to_dict() == task.oracle.to_dict()


def test_the_shapes_have_the_oracle_properties_they_are_drawn_for():
    or_task, past = generate_task(1), generate_task(4)
    assert "M1->GOAL" in or_task.oracle.infeasible_edges
    assert or_task.oracle.edges["start->M1"].rate >= 0.95
    assert 0.2 <= past.oracle.edges["MID->GOAL"].rate <= 0.8
    assert past.oracle.only_refinement
    assert or_task.oracle.only_refinement == (or_task.variant == "or(crossed)")


def test_generated_n_loads_as_a_scenario_and_its_graph_compiles():
    sc = load_scenario("generated:4")
    task = generate_task(4)
    assert sc.name == "generated_4" and sc.formula == task.formula
    graph = sc.graph
    assert [str(e) for e in graph.edges] == [str(e) for e in task.graph.edges]
    for v in graph.vertices[1:]:
        assert v.region == task.graph.vertex(v.name).region
    assert sc.world().edge_horizon == task.edge_horizon
    again = parse_scenario(task_toml(task), "again.toml")       # the plain loader
    assert again.formula == sc.formula


def test_the_sweep_accepts_a_generated_name():
    from autospec.sweep import resolve_scenario

    ref = resolve_scenario("generated:2")
    assert ref.name == "generated_2" and ref.load().formula == generate_task(2).formula


@pytest.mark.parametrize("name", ["generated:", "generated:x", "generated:-1"])
def test_a_bad_generated_name_is_a_clear_error(name):
    with pytest.raises(SpecError, match="generated:<seed>"):
        load_scenario(name)
    assert generated_seed("or_refine") is None


def test_the_oracle_goes_round_the_lava_on_the_straight_way():
    task = generate_task(2)                             # an avoid task
    assert task.shape == "avoid"
    lay, graph = task.layout, task.graph
    (edge,) = graph.edges
    lava = task.regions["LAVA"]
    with _one_thread():
        starts = free_starts(lay, task.regions["START"], 32, torch.Generator().manual_seed(0))
        run = edge_oracle(lay.free_boxes(), rooms_dynamics(lay), starts,
                          graph.target_region(edge), edge.safety, task.edge_horizon,
                          record=True)
    assert run.rate >= 0.95
    assert not lava.contains(run.trajectory.reshape(-1, 2)).any()
    # the lava lies on the straight line from the start room's centre to the goal's
    a = torch.tensor(task.regions["START"].lo) + 1.0
    b = torch.tensor(task.regions["GOAL"].lo) + 1.0
    line = a + torch.linspace(0, 1, 200)[:, None] * (b - a)
    assert lava.contains(line).any()


def test_show_draws_a_generated_task_with_the_oracle(tmp_path, capsys):
    from autospec.cli import main

    assert main(["show", "generated:2", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "best path start -> GOAL" in out and "start->GOAL:" in out
    assert (tmp_path / "oracle.png").stat().st_size > 0
    assert (tmp_path / "layout.png").exists()


@pytest.mark.parametrize("run_seed", [0, 1, 2])
def test_a_one_room_edge_is_learned_with_the_shipped_defaults_in_a_small_budget(run_seed):
    """generated:0's start -> A goes through one door (about 9 units); the shipped learner
    learns it from the oracle's start distribution on every run seed in 60k frames."""
    from autospec.edges import EdgeTask, learn_task
    from autospec.one_edge import start_sampler

    task = generate_task(0)
    oracle = task.oracle.edges["start->A"]
    assert oracle.rate >= 0.95 and oracle.geodesic_median <= 12
    scenario = load_scenario("generated:0", seed=run_seed)
    world, learner, graph = scenario.world(), scenario.make_learner(), scenario.graph
    edge = graph.edge("start", "A")
    sampler = start_sampler(None, scenario, graph, edge, world.initial, world.state_dim,
                            world.free_boxes)
    edge_task = EdgeTask(sampler, graph.target_region(edge), edge.safety, world.edge_horizon,
                         world.edge_reward)
    out = learn_task(world, learner, edge_task, edge_task.key(learner, run_seed), 60_000, 200)
    assert out.p >= 0.9 and out.train_steps <= 2 * 60_000 + 10_000
