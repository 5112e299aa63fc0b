"""The monolithic DRL baseline: the graph monitor (specs.monitor), the task env
(envs.spec_monitor), PPO on it, and its run folder."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torchrl.envs.utils import check_env_specs

from autospec.envs.layouts import NINE_ROOMS
from autospec.envs.rooms import RoomsEnv
from autospec.specs import Box, Named, compile_graph, parse
from autospec.specs.graph import AbstractGraph, Edge, Vertex
from autospec.specs.semantics import graph_satisfies, spec_satisfies
from autospec.trainers.config import PPOConfig
from autospec.envs.spec_monitor import MONITOR_KEY, MonitorReward, SpecMonitor, make_task_env
from autospec.specs.monitor import GraphMonitor, _RegionBank
from autospec.trainers.monolithic import evaluate_monolithic, train_monolithic
from autospec.trainers.ppo import make_actor

from spec_strategies import named_pool, predicates, spec_and_trajectories

L = NINE_ROOMS
ROOMS = {n: Named(n, L.room_centre(*rc)) for n, rc in
         {"R00": (0, 0), "R01": (0, 1), "R10": (1, 0), "R20": (2, 0), "R02": (0, 2),
          "R22": (2, 2)}.items()}
ROOMS["ROOM10"] = Named("ROOM10", L.room_box(1, 0))
ROOMS["ROOM01"] = Named("ROOM01", L.room_box(0, 1))


def prefix_masks(B: int, T: int) -> torch.Tensor:
    """``[T * B, T]``: row ``k * B + b`` keeps the first ``k + 1`` states of trajectory ``b``."""
    k = torch.arange(T).repeat_interleave(B)
    return torch.arange(T)[None, :] <= k[:, None]


def with_probe(graph: AbstractGraph, edge: Edge, dim: int) -> AbstractGraph:
    """``graph`` plus a probe vertex X reached by a copy of ``edge``'s source and safety.

    X's region is "the marker coordinate ``dim`` is 1", so a trajectory whose marker is set
    only at time ``t`` satisfies the probe graph iff ``alive_edge(t)``.
    """
    x = graph.fresh_name("probe")
    return AbstractGraph(graph.vertices + (Vertex(x, Box([0.5], [1.5], (dim,))),),
                         graph.edges + (Edge(edge.source, x, edge.safety),), graph.source, (x,))


# --------------------------------------------------------------------------- the monitor
@given(spec_and_trajectories(max_t=7, batch=6))
def test_monitor_memory_agrees_with_graph_semantics(case):
    """Per step: success, reached_v and alive_e equal the one-pass DP's verdict on the prefix."""
    spec, states, _, _ = case
    graph = compile_graph(spec)
    mon = GraphMonitor(graph)
    B, T, D = states.shape
    mem = mon.run(states)                                              # [B, T, V + E]
    reps = states.repeat(T, 1, 1)                                      # [T * B, T, D]
    masks = prefix_masks(B, T)
    by_prefix = mem.transpose(0, 1).reshape(T * B, -1)                 # memory after k + 1 states
    # success == graph semantics of the prefix
    assert torch.equal(mon.success(by_prefix), graph_satisfies(graph, reps, masks))
    # reached_v == "the graph with v as its only final is satisfied by the prefix"
    for i, v in enumerate(graph.vertices):
        sub = AbstractGraph(graph.vertices, graph.edges, graph.source, (v.name,))
        assert torch.equal(mon.reached(by_prefix)[:, i], graph_satisfies(sub, reps, masks)), v.name
    # alive_e(t) == the probe vertex behind a copy of e is reached exactly at t
    marker = (torch.arange(T)[None, :] == torch.arange(T).repeat_interleave(B)[:, None]).float()
    marked = torch.cat([reps, marker[..., None]], dim=-1)
    for j, e in enumerate(graph.edges):
        probe = with_probe(graph, e, D)
        alive = graph_satisfies(probe, marked, masks)
        assert torch.equal(mon.alive(by_prefix)[:, j], alive), str(e)
    # violated is sticky and sound: no later prefix satisfies the graph
    violated = mon.violated(mem)
    assert not bool((violated[:, :-1] & ~violated[:, 1:]).any())
    assert not bool((violated & mon.success(mem)[:, -1:]).any())
    assert torch.equal(mon.success(mem)[:, -1], spec_satisfies(spec, states))


@given(st.data())
@settings(max_examples=30)
def test_region_bank_equals_region_robustness(data):
    pool = named_pool(data.draw)
    regions = tuple(data.draw(st.lists(predicates(pool), min_size=1, max_size=5)))
    seed = data.draw(st.integers(0, 2**31 - 1))
    x = torch.rand(64, 2, generator=torch.Generator().manual_seed(seed)) * 5.0 - 0.5
    x[:8] = torch.tensor([[0.0, 0.0], [1.0, 1.0], [2.0, 0.5], [0.5, 2.0]] * 2)   # exact values
    ref = torch.stack([r.robustness(x) for r in regions], dim=-1)
    assert torch.equal(_RegionBank(regions)(x), ref)


def test_monitor_chains_arrivals_within_one_state():
    a, b = Box([0, 0], [2, 2]).named("A"), Box([1, 1], [3, 3]).named("B")
    g = compile_graph(parse("achieve A; achieve B", {"A": a, "B": b}))
    mon = GraphMonitor(g)
    mem = mon.init(torch.tensor([[1.5, 1.5], [0.5, 0.5]]))    # in A and B / in A only
    assert mon.success(mem).tolist() == [True, False]
    assert mon.progress(mem).tolist() == [1.0, 0.5]
    assert mon.stage_fraction.tolist() == [0.0, 0.5, 1.0]


def test_reward_pays_stage_bonuses_dense_progress_and_violation_penalty():
    goal, safe = Box([4, 4], [5, 5]).named("G"), Box([0, 0], [10, 6]).named("S")
    graph = compile_graph(parse("achieve G ensuring S", {"G": goal, "S": safe}))
    transform = SpecMonitor(graph, MonitorReward(progress_bonus=1.0, dense_weight=0.1,
                                                 dense_clip=10.0, violation_penalty=2.0))
    mon = transform.monitor
    old = mon.init(torch.tensor([[1.0, 1.0]] * 3))
    new_states = torch.tensor([[2.0, 1.0], [2.0, 6.5], [4.5, 4.5]])   # moves / leaves S / in G
    rob = mon.robustness(new_states)
    new = mon.advance(old, rob)
    assert mon.violated(new).tolist() == [False, True, False]
    assert mon.success(new).tolist() == [False, False, True]
    r = transform.shaped_reward(old, new, rob)
    dist = math.hypot(2.0, 3.0)                                        # to G's corner (4, 4)
    assert r[0].item() == pytest.approx(-0.1 * dist / 10.0)            # dense only
    assert r[1].item() == pytest.approx(-2.0)                          # penalty, nothing pending
    assert r[2].item() == pytest.approx(1.0)                           # whole-task bonus


# --------------------------------------------------------------------------- the task env
def spec5():
    spec = parse("((achieve R20 ensuring !R10) or achieve R02); achieve R22", ROOMS)
    return spec, compile_graph(spec)


def test_task_env_passes_check_env_specs_and_extends_the_observation():
    _, graph = spec5()
    env = make_task_env(RoomsEnv(L, 8), graph, 20)
    check_env_specs(env)
    td = env.reset()
    V, E = len(graph.vertices), len(graph.edges)
    assert td["observation"].shape == (8, 2 + V + E)
    assert td[MONITOR_KEY].shape == (8, V + E) and td[MONITOR_KEY].dtype == torch.bool
    assert bool((td["observation"][:, :2].abs() <= 1.0).all())        # rescaled position
    assert torch.equal(td["observation"][:, 2:], td[MONITOR_KEY].float())


def test_rollout_memory_restarts_after_each_reset_and_matches_the_monitor():
    spec = parse("achieve ROOM10 or achieve ROOM01", ROOMS)
    graph = compile_graph(spec)
    env = make_task_env(RoomsEnv(L, 64, seed=3), graph, 12)
    mon = env.transform[0].monitor
    with torch.no_grad():
        ro = env.rollout(40, break_when_any_done=False)               # ~3 episodes per copy
    done = ro["next", "done"].squeeze(-1)
    assert int(done.sum()) > 64                                        # partial resets happened
    restarted = torch.cat([torch.ones(64, 1, dtype=torch.bool), done[:, :-1]], dim=1)
    assert torch.equal(ro[MONITOR_KEY][restarted], mon.init(ro["state"][restarted]))
    carried = ~restarted
    stepped = mon.step(ro[MONITOR_KEY][carried], ro["next", "state"][carried])
    assert torch.equal(ro["next", MONITOR_KEY][carried], stepped)
    assert torch.equal(ro["next", "success"].squeeze(-1), mon.success(ro["next", MONITOR_KEY]))


def test_evaluation_judges_by_the_original_spec_and_agrees_with_the_monitor():
    spec = parse("achieve ROOM10 or achieve ROOM01", ROOMS)
    graph = compile_graph(spec)
    policy = make_actor(2 + len(graph.vertices) + len(graph.edges), 2)
    ev = evaluate_monolithic(policy, lambda n: RoomsEnv(L, n), graph, spec, 15, 256,
                             torch.Generator().manual_seed(0), deterministic=False)
    assert ev.states.shape == (256, 16, 2) and ev.mask.shape == (256, 16)
    assert 0 < ev.success_probability < 1
    assert ev.monitor_disagreements == 0
    assert torch.equal(ev.success, spec_satisfies(spec, ev.states, ev.mask))
    assert ev.env_steps == 256 * 15 and ev.valid_steps == int(ev.lengths.sum())
    lo, hi = ev.success_ci95
    assert lo <= ev.success_probability <= hi


# --------------------------------------------------------------------------- training
@pytest.mark.slow
def test_ppo_on_the_whole_task_improves_success():
    """A real (small) run, ~6 s: reach the room beside the start room, through its door.

    The untrained deterministic policy (the zero action: +x at half speed) runs into the wall
    of room (0, 0) and never succeeds; after 60k frames seeds 0-3 reach 0.52-1.0 (seed 0: 0.96).
    """
    spec = parse("achieve ROOM01", ROOMS)
    graph = compile_graph(spec)

    def make(n: int) -> RoomsEnv:
        return RoomsEnv(L, n)

    horizon = 30
    # plain PPO (no exploring starts or restarts), the setting the numbers above were taken in
    cfg = PPOConfig.preset("fast", num_envs=128, frames_per_batch=4096, minibatch_size=1024,
                           explore_starts=0.0, restart_after=0)
    obs_dim = 2 + len(graph.vertices) + len(graph.edges)
    before = evaluate_monolithic(make_actor(obs_dim, 2), make, graph, spec, horizon, 200,
                                 torch.Generator().manual_seed(1))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)           # small nets: one thread is faster on a busy machine
    try:
        t0 = time.perf_counter()
        result = train_monolithic(make, graph, horizon, cfg, 60_000,
                                  torch.Generator().manual_seed(0))
    finally:
        torch.set_num_threads(threads)
    after = evaluate_monolithic(result.policy, make, graph, spec, horizon, 200,
                                torch.Generator().manual_seed(1))
    assert result.env_steps >= 60_000 and result.info["monolithic"]["edges"] == 1
    assert after.success_probability >= before.success_probability + 0.4, (
        before.summary(), after.summary(), time.perf_counter() - t0)
    assert after.monitor_disagreements == 0


def test_edge_heuristics_restart_and_give_up_are_off_for_the_whole_task():
    # a whole task that never succeeds: an edge learner would restart at 2048 frames and give
    # up at 4096; the monolithic agent keeps its (progress-rewarded) networks and its budget
    spec = parse("achieve ROOM01", ROOMS)
    graph = compile_graph(spec)
    cfg = PPOConfig.preset("fast", num_envs=64, frames_per_batch=1024, minibatch_size=512,
                           num_epochs=1, restart_after=2048, give_up_after=4096)
    result = train_monolithic(lambda n: RoomsEnv(L, n), graph, 2, cfg, 8 * 1024,
                              torch.Generator().manual_seed(0))
    assert result.env_steps == 8 * 1024
    assert result.info["restarts"] == 0 and not result.info["gave_up"]


# --------------------------------------------------------------------------- the run folder
TINY = Path(__file__).parent / "data" / "tiny.toml"

CONTRACT = {"scenario", "seed", "refine", "variant", "success_probability", "success_ci95",
            "env_steps", "wall_time_s", "edges", "refinements", "soundness"}


def test_run_monolithic_writes_the_result_contract_and_resumes(tmp_path, monkeypatch):
    from autospec import baseline
    from autospec.run import RunExistsError
    from autospec.scenario import parse_scenario

    scenario = parse_scenario(TINY.read_text(), str(TINY))
    logs: list[str] = []
    seen: list[tuple[str, float, int]] = []
    result = baseline.run_monolithic(scenario, seed=1, out_dir=tmp_path, log=logs.append,
                                     metrics=lambda k, v, s: seen.append((k, v, s)))
    assert CONTRACT <= set(result)
    assert result["variant"] == "monolithic" and result["refine"] is False
    assert result["edges"] == [] and result["refinements"] == []
    assert result["soundness"]["checked_trajectories"] == scenario.search.final_episodes
    assert result["soundness"]["violations"] == 0 and result["soundness"]["note"]
    assert result["soundness"]["monitor_disagreements"] == 0
    assert result["training"]["budget"] == scenario.search.edge_budget * len(scenario.graph.edges)
    assert result["env_steps"] >= (result["training"]["budget"]
                                   + scenario.search.final_episodes * scenario.world().task_horizon)
    on_disk = baseline.read_json(tmp_path / "result.json")
    assert on_disk == result
    curves = baseline.read_json(tmp_path / "curves.json")
    assert curves["curve"] and curves["edges"][0]["curve"] == curves["curve"]
    state = torch.load(tmp_path / "policy.pt", weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in state.values())
    assert any(k == "final/success_probability" for k, _, _ in seen)

    with pytest.raises(RunExistsError):
        baseline.run_monolithic(scenario, seed=1, out_dir=tmp_path, log=logs.append)

    def no_training(*a, **k):
        raise AssertionError("resume retrained a finished run")

    monkeypatch.setattr(baseline, "train_monolithic", no_training)
    again = baseline.run_monolithic(scenario, seed=1, out_dir=tmp_path, resume=True,
                                    log=logs.append)
    assert again == result
    # killed after training, before the result: resume only evaluates the saved policy
    (tmp_path / "result.json").unlink()
    third = baseline.run_monolithic(scenario, seed=1, out_dir=tmp_path, resume=True,
                                    log=logs.append)
    assert third["success_probability"] == result["success_probability"]
    with pytest.raises(RunExistsError):
        baseline.run_monolithic(scenario, seed=2, out_dir=tmp_path, resume=True, log=logs.append)


def test_the_monolithic_budget_is_the_edge_budget_once_per_edge_of_the_original_graph():
    from autospec.baseline import monolithic_budget
    from autospec.scenario import parse_scenario

    text = TINY.read_text().replace('formula = "achieve R10"',
                                    'formula = "achieve R10; achieve R00 or achieve R10"')
    scenario = parse_scenario(text, str(TINY))
    assert len(scenario.graph.edges) > 1
    assert monolithic_budget(scenario) == 4096 * len(scenario.graph.edges)
