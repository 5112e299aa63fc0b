"""Small end-to-end searches that really train (seconds each)."""

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from autospec.io import read_json
from autospec.run import RunExistsError, run_scenario
from autospec.scenario import parse_scenario

TINY = """
name = "tiny"
[env]
kind = "rooms"
rows = 2
cols = 2
blocked = [[[0, 0], [0, 1]], [[0, 1], [1, 1]]]   # room (0, 1) is walled in
start = "S"
edge_horizon = 30
task_horizon = 60
[regions]
S = { centre = [0, 0] }
A = { centre = [0, 1] }
B = { centre = [1, 0] }
C = { centre = [1, 1] }
[spec]
formula = "FORMULA"
[search]
edge_budget = 60000
eval_episodes = 200
final_episodes = 200
refine = false
[train]
preset = "fast"
num_envs = 128
frames_per_batch = 4096
minibatch_size = 1024
num_epochs = 4
early_stop_success = 0.9
early_stop_window = 200
"""


def tiny(formula: str):
    return parse_scenario(TINY.replace("FORMULA", formula), "tiny.toml")


def test_dijkstra_avoids_the_unlearnable_branch(tmp_path):
    out = run_scenario(tiny("achieve A or achieve B"), seed=0, out_dir=tmp_path, log=lambda s: None)
    res = out.result
    edges = {(e["source"], e["target"]): e for e in res["edges"]}
    assert edges[("start", "A")]["status"] == "bad"
    assert edges[("start", "A")]["success_probability"] == 0.0
    assert res["path"] == ["start", "B"]
    # room (0, 1) is walled in: the geodesic check says so and nothing is spent on training
    assert "no path through free and safe space" in edges[("start", "A")]["reason"]
    assert edges[("start", "A")]["train_steps"] == 0
    assert 0 < edges[("start", "A")]["env_steps"] <= 200 * 30      # one evaluation
    assert edges[("start", "B")]["train_steps"] > 0
    assert res["success_probability"] >= 0.8
    assert res["soundness"]["violations"] == 0
    assert (tmp_path / "result.json").exists() and (tmp_path / "graph_refined.json").exists()
    with pytest.raises(RunExistsError):
        run_scenario(tiny("achieve A or achieve B"), seed=0, out_dir=tmp_path)


def test_warm_start_learns_each_edge_from_the_policy_that_led_to_its_source(tmp_path):
    """(Whether it helps depends on the world: here the old edge heads the wrong way and B -> C
    needs more frames than this budget; in gridworld100 it is what learns the long edges.)"""
    sc = parse_scenario(TINY.replace("FORMULA", "achieve B; achieve C")
                        .replace("refine = false", "refine = false\nwarm_start = true"), "t.toml")
    res = run_scenario(sc, seed=0, out_dir=tmp_path, log=lambda s: None).result
    assert res["search"]["warm_start"] is True
    first, second = res["edges"]
    assert (first["source"], second["source"]) == ("start", "B")
    meta = {e["key"]: read_json(tmp_path / "edges" / e["key"] / "meta.json")
            for e in (first, second)}
    assert "warm_start" not in meta[first["key"]]["info"]             # the source: fresh
    assert meta[second["key"]]["info"]["warm_start"] == first["key"]
    # the weights a learner starts from are not part of the edge task (its key)
    cold = run_scenario(tiny("achieve B; achieve C"), seed=0, out_dir=tmp_path / "cold",
                        log=lambda s: None).result
    assert [e["key"] for e in cold["edges"]] == [first["key"], second["key"]]


class FollowLearner:
    """A learner that learns nothing: full speed along the task features' angle (with
    geodesic shaping that is the way round the walls, so rooms edges reach p = 1.000)."""

    def build_policy(self, obs_dim: int, action_dim: int):

        import torch
        from tensordict.nn import TensorDictModule

        class Follow(torch.nn.Module):
            def forward(self, obs: torch.Tensor) -> torch.Tensor:
                return torch.stack((torch.ones_like(obs[..., -2]),          # path frame:
                                    torch.zeros_like(obs[..., -2])), -1)    # along the way
        return TensorDictModule(Follow(), in_keys=["observation"], out_keys=["action"])

    trained = 0

    def train(self, make_env, budget, generator, init=None):    # init: nothing to start from
        from autospec.trainers import TrainResult
        from autospec.trainers.protocol import env_dims
        self.trained += 1
        env = make_env(1)
        policy = self.build_policy(*env_dims(env))
        env.close()
        return TrainResult(policy, [], 0)


def test_a_refined_edge_task_keeps_the_outcome_its_own_warm_start_earned():
    """A refinement candidate's tightened copy of the refined edge learns from the edge's own
    policy and earns the acceptance; the next pass looks the same edge task up with another
    warm start (here none: the source's edges start fresh). It must get that outcome, not
    retrain the edge."""
    import torch
    from autospec.edges import WarmStart
    from autospec.search import Search, SearchConfig
    sc = tiny("achieve B; achieve C")
    world, graph = sc.world(), sc.graph
    learner = FollowLearner()
    search = Search(graph, world, learner, SearchConfig(warm_start=True, refine=False),
                    log=lambda s: None)
    own = WarmStart("e" * 20, {"w": torch.zeros(1)})
    first = graph.edge("start", "B")
    start = {"start": world.initial}
    search._local_score(graph, [first], start, refined=(first.key, own))
    accepted = next(iter(search.cache._memory.values()))
    other = WarmStart("f" * 20, {"w": torch.ones(1)})
    assert search._learn(graph, first, world.initial, None) is accepted
    assert search._learn(graph, first, world.initial, other) is accepted
    assert len(search.cache._memory) == 1 and learner.trained == 1
    assert accepted.info["warm_start"] == "e" * 20


class TaggedLearner(FollowLearner):
    """A scripted learner that writes the number of its training call into the policy (a
    buffer) and decides the policy from the task: towards region ``half`` it moves only from
    states in ``part`` (``(axis, lo, hi)``: ``lo < x[axis] < hi``; default ``y < 4``, half of
    the start states); a policy warm-started from training call ``fails_after`` stands still
    (a later pass that relearns an edge badly); else it follows."""

    def __init__(self, half, fails_after: int = -1,
                 part: tuple[int, float, float] = (1, -float("inf"), 4.0)) -> None:
        self.half, self.fails_after, self.part, self.trained = half, fails_after, part, 0

    def build_policy(self, obs_dim: int, action_dim: int, mode: str = "follow", tag: int = 0):
        import torch
        from tensordict.nn import TensorDictModule

        axis, lo, hi = self.part

        class Scripted(torch.nn.Module):
            def __init__(self) -> None:
                super().__init__()
                self.register_buffer("tag", torch.tensor([float(tag)]))
                self.register_buffer("mode", torch.tensor([("follow", "half", "stay")
                                                           .index(mode)]))

            def forward(self, obs: torch.Tensor) -> torch.Tensor:
                go = torch.ones_like(obs[..., -2])
                if int(self.mode) == 1:
                    go = ((obs[..., axis] > lo) & (obs[..., axis] < hi)).float()
                elif int(self.mode) == 2:
                    go = torch.zeros_like(go)
                return torch.stack((2 * go - 1, torch.zeros_like(go)), -1)   # along the way
        return TensorDictModule(Scripted(), in_keys=["observation"], out_keys=["action"])

    def train(self, make_env, budget, generator, init=None):
        from autospec.trainers import TrainResult
        from autospec.trainers.protocol import env_dims
        self.trained += 1
        env = make_env(1)
        dims, target = env_dims(env), env.transform[0].target
        env.close()
        if init is not None and int(init["module.tag"]) == self.fails_after:
            mode = "stay"
        else:
            mode = "half" if target == self.half else "follow"
        return TrainResult(self.build_policy(*dims, mode=mode, tag=self.trained), [], 0)


def test_a_later_worse_pass_does_not_discard_the_earlier_better_path(tmp_path):
    """start -> B succeeds from half its starts; ReachRefine's tightened B' is learned and
    accepted, but the refined pass relearns B' -> C badly and, its one refinement spent, finds
    no path. DiRL's path start -> B -> C (about 0.5) is still the answer, judged end to end."""
    sc = parse_scenario(TINY.replace("FORMULA", "achieve B; achieve C")   # scripted in the
                        .replace("refine = false",                        # eager order
                                 "refine = true\nwarm_start = true\nmax_refinements = 1"
                                 "\ndirl_first = false")
                        + '\n[reward]\nshaping = "geodesic"\n', "t.toml")
    learner = TaggedLearner(sc.graph.vertex("B").region, fails_after=2)
    res = run_scenario(sc, seed=0, out_dir=tmp_path, learner=learner, log=lambda s: None).result
    accepted = [r for r in res["refinements"] if r["accepted"]]
    assert accepted and accepted[0]["edge"] == ["start", "B"]
    judged = {tuple(c["path"]): c for c in res["candidates"]}
    assert set(judged) == {("start", "B", "C")}        # the refined pass found no path
    assert judged[("start", "B", "C")]["refined"] is False
    assert res["path"] == ["start", "B", "C"]
    assert 0.3 <= res["success_probability"] <= 0.7


def past_split_scenario(dirl_first: bool = True):
    """start -> M arrives at M's near side (x about 9.5), where M -> C never succeeds; from
    M's far part (x > 11.5) the scripted learner of :func:`past_split_learner` completes it."""
    text = (TINY.replace("FORMULA", "achieve M; achieve C")
            .replace("refine = false", f'refine = true\noperators = ["past"]\n'
                                       f'dirl_first = {str(dirl_first).lower()}')
            .replace("C = { centre = [1, 1] }",
                     "C = { centre = [1, 1] }\nM = { box = [[9.5, 0.5], [15, 7.5]] }")
            + '\n[reward]\nshaping = "geodesic"\n')
    return parse_scenario(text, "t.toml")


def past_split_learner(sc) -> "TaggedLearner":
    return TaggedLearner(sc.graph.vertex("C").region, part=(0, 11.5, float("inf")))


def test_an_edge_no_arrival_completes_is_refined_from_rollouts_over_its_source_region(tmp_path):
    """PastRefine (the only operator here: the scripted policy would follow any tightened
    target) declines on the arrivals' rollouts of M -> C. Learned again from all of M, M -> C
    succeeds from the far part: PastRefine splits M there, and the refined path succeeds end
    to end."""
    sc = past_split_scenario()
    res = run_scenario(sc, seed=0, out_dir=tmp_path, learner=past_split_learner(sc),
                       log=lambda s: None).result
    status = {(e["source"], e["target"], e["status"]) for e in res["edges"]}
    assert ("M", "C", "bad") in status and ("M", "C", "evidence") in status
    evidence = [e for e in res["edges"] if e["status"] == "evidence"][0]
    assert 0.2 < evidence["success_probability"] < 0.8
    past = [r for r in res["refinements"] if r["operator"] == "past" and not r["declined"]]
    assert past and past[0]["accepted"]
    assert past[0]["evidence"]["rollouts_from"] == "uniform over M"
    assert res["success_probability"] >= 0.9 and res["soundness"]["ok"]


def test_dirl_first_changes_nothing_where_dirl_falls_short(tmp_path):
    """DiRL's path start -> M -> C has p = 0, so the refining passes follow, on DiRL's
    edges: the same edges, refinements, path and success as refining as soon as M -> C fails."""
    runs = {}
    for first in (True, False):
        sc = past_split_scenario(dirl_first=first)
        runs[first] = run_scenario(sc, seed=0, out_dir=tmp_path / str(first),
                                   learner=past_split_learner(sc), log=lambda s: None).result
    lazy, eager = runs[True], runs[False]
    assert [r["accepted"] for r in lazy["refinements"]] == \
        [r["accepted"] for r in eager["refinements"]] and any(r["accepted"] for r in
                                                             lazy["refinements"])
    assert sorted(e["key"] for e in lazy["edges"]) == sorted(e["key"] for e in eager["edges"])
    assert lazy["env_steps"] == eager["env_steps"]
    assert lazy["path"] == eager["path"] and lazy["candidates"] == eager["candidates"]
    assert lazy["success_probability"] == eager["success_probability"] >= 0.9


@pytest.mark.parametrize("dirl_first", [True, False])
def test_dirl_first_refines_no_edge_while_an_unrefined_path_does_the_task(tmp_path, dirl_first):
    """start -> A is walled in (p = 0) and start -> B succeeds: DiRL's path already does the
    task, so with ``dirl_first`` (the default) no operator is tried on start -> A."""
    text = TINY.replace("FORMULA", "achieve A or achieve B").replace(
        "refine = false", f"refine = true\ndirl_first = {str(dirl_first).lower()}")
    res = run_scenario(parse_scenario(text, "t.toml"), seed=0, out_dir=tmp_path,
                       learner=FollowLearner(), log=lambda s: None).result
    assert res["path"] == ["start", "B"] and res["success_probability"] == 1.0
    tried = {tuple(r["edge"]) for r in res["refinements"]}
    assert tried == (set() if dirl_first else {("start", "A")})


def test_an_exact_tie_pops_the_final_vertex_first(tmp_path):
    """9-rooms spec 5 ((R20 avoiding R10) or R02; then R22): every edge has p = 1.000, so
    R02 and R22 tie at cost 0; popping R22 first ends the search without R02 -> R22."""
    from benchmarks.dirl_suites import scenario_text
    text = scenario_text("9rooms", 5, 1000) + '\n[reward]\nshaping = "geodesic"\n'
    res = run_scenario(parse_scenario(text, "spec5.toml"), seed=0, out_dir=tmp_path,
                       learner=FollowLearner(), refine=False, log=lambda s: None).result
    learned = {(e["source"], e["target"]): e["success_probability"] for e in res["edges"]}
    assert set(learned) == {("start", "R20"), ("start", "R02"), ("R20", "R22")}
    assert set(learned.values()) == {1.0}
    assert res["path"] == ["start", "R20", "R22"] and res["success_probability"] == 1.0


def test_worker_processes_learn_ahead_without_changing_the_result(tmp_path):
    """``workers = 2``: both out-edges of the source are learned at once, in two processes;
    every number of the result is that of the single-process run."""
    import dataclasses

    def run(workers: int, folder: str) -> dict:
        scen = tiny("(achieve A or achieve B); achieve C")
        scen = dataclasses.replace(scen, search=dataclasses.replace(scen.search,
                                                                    workers=workers))
        return run_scenario(scen, seed=0, out_dir=tmp_path / folder, log=lambda s: None).result

    from multiprocessing import resource_sharer

    sharer = resource_sharer._resource_sharer
    listening = sharer._listener                  # made on the first fd handed to a child
    one, two = run(1, "one"), run(2, "two")
    assert two["search"]["workers"] == 2
    # tensors went by value: no file-descriptor handshake a terminated worker could break
    assert sharer._listener is listening
    fields = ("source", "target", "success_probability", "env_steps", "train_steps", "key")
    assert [{k: e[k] for k in fields} for e in two["edges"]] == \
        [{k: e[k] for k in fields} for e in one["edges"]]
    for key in ("success_probability", "env_steps", "path"):
        assert two[key] == one[key]
    assert one["path"] == ["start", "B", "C"]


def _pool_children(pid: int) -> list[int]:
    """Live child processes of ``pid`` other than multiprocessing's resource tracker (read
    from /proc): the pool workers, forked or spawned."""
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
            cmd = Path(f"/proc/{d}/cmdline").read_bytes()
        except OSError:
            continue
        if int(stat[1]) == pid and stat[0] != "Z" and b"resource_tracker" not in cmd:
            out.append(int(d))
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_pool_workers_end_when_the_search_is_killed(tmp_path):
    # start -> A cannot succeed and, with no giving up, would train for minutes
    scen = tmp_path / "long.toml"
    scen.write_text(TINY.replace("FORMULA", "achieve A or achieve B")
                    .replace("edge_budget = 60000", "edge_budget = 20000000")
                    .replace("[train]", "[train]\ngive_up_after = 0"))
    cmd = [sys.executable, "-m", "autospec.cli", "run", str(scen), "--out", str(tmp_path / "r"),
           "--logger", "none", "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.time() + 120
        while len(workers := _pool_children(proc.pid)) < 2:
            assert proc.poll() is None and time.time() < deadline
            time.sleep(0.2)
        time.sleep(3)                                   # both have their edge task
        os.kill(proc.pid, signal.SIGKILL)               # the search only, not its workers
        proc.wait()
        # a worker still importing when its parent died notices once its initializer runs;
        # without the watchdog each would train its 20M-frame edge for many minutes
        deadline = time.time() + 60
        while any(_alive(w) for w in workers):
            assert time.time() < deadline, "pool workers outlived the killed search"
            time.sleep(0.2)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork is Linux's default")
def test_the_pool_forks_unless_a_child_could_not_work(monkeypatch):
    import types

    import torch

    from autospec.pool import start_method

    assert start_method() == "fork"
    monkeypatch.setitem(sys.modules, "ray", types.SimpleNamespace(is_initialized=lambda: False))
    assert start_method() == "fork"
    monkeypatch.setitem(sys.modules, "ray", types.SimpleNamespace(is_initialized=lambda: True))
    assert start_method() == "spawn"                    # a Ray worker's threads
    monkeypatch.delitem(sys.modules, "ray")
    monkeypatch.setattr(torch.cuda, "is_initialized", lambda: True)
    assert start_method() == "spawn"                    # CUDA cannot be used after fork


def test_killed_run_resumes_from_its_last_edge(tmp_path):
    scen = tmp_path / "two.toml"
    scen.write_text(TINY.replace("FORMULA", "achieve B; achieve C"))
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "autospec.cli", "run", str(scen), "--out", str(out),
           "--logger", "none"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.time() + 240
        while not list(out.glob("edges/*/meta.json")):  # the first edge is checkpointed
            assert proc.poll() is None, "the run ended before it could be killed"
            assert time.time() < deadline
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    assert not (out / "result.json").exists()
    lines: list[str] = []
    res = run_scenario(parse_scenario(scen.read_text(), str(scen), default_name="two"), seed=0,
                       out_dir=out, resume=True, log=lines.append).result
    assert any("reloaded" in line for line in lines), lines
    # the resumed run counts the training of the edge it reloaded, not only its re-evaluation
    assert res["env_steps"] > sum(e["train_steps"] for e in res["edges"])
    assert all(e["env_steps"] > e["train_steps"] for e in res["edges"])
    assert res["path"] == ["start", "B", "C"]
    assert res["success_probability"] >= 0.7
    assert read_json(out / "result.json")["scenario"] == "tiny"


def test_refinement_turns_a_failing_task_into_a_passing_one(tmp_path):
    """or_refine's layout: every original path has a zero-probability edge; OrRefine's detour
    through a copy of MID2 makes the task learnable, and the result is sound."""
    from autospec.scenario import load_scenario, scenario_dir

    text = (scenario_dir() / "or_refine.toml").read_text()
    text = text.replace("eval_episodes = 500", "eval_episodes = 200")
    text = text.replace("final_episodes = 500", "final_episodes = 200")
    scenario = parse_scenario(text, "or_refine.toml")
    assert load_scenario("or_refine").formula == scenario.formula
    res = run_scenario(scenario, seed=0, out_dir=tmp_path, log=lambda s: None).result
    edges = {(e["source"], e["target"]): e["success_probability"] for e in res["edges"]}
    assert edges[("MID1", "GOAL")] == 0.0 and edges[("start", "MID2")] == 0.0
    accepted = [r for r in res["refinements"] if r["accepted"]]
    assert [r["operator"] for r in accepted] == ["or"]
    assert res["path"][-1] == "GOAL" and "MID2_or" in res["path"]
    assert res["success_probability"] >= 0.8
    assert res["soundness"]["violations"] == 0 and res["soundness"]["containments_ok"]
    assert res["soundness"]["checked_trajectories"] > 0
