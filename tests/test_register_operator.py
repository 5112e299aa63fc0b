"""Operators of one's own: ``register_operator`` and ``[search] operators``; the example
operator of docs/operators.md runs in a real (short) search."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch

import autospec
from autospec.refine import OPERATORS, RefinedGraph, RefinementRecord, Rollouts, candidates
from autospec.run import run_scenario
from autospec.scenario import parse_scenario

from test_search import FollowLearner

DOCS = Path(__file__).resolve().parent.parent / "docs" / "operators.md"

OPEN_ROOMS = """
name = "open_rooms"
[env]
kind = "rooms"
rows = 2
cols = 2
start = "S"
edge_horizon = 30
task_horizon = 60
[regions]
S = { centre = [0, 0] }
B = { centre = [1, 0] }
C = { centre = [1, 1] }
[spec]
formula = "achieve C"
[reward]
shaping = "distance"     # the straight line runs into the corner between the four rooms
[search]
eval_episodes = 100
final_episodes = 100
OPERATORS
"""


def _docs_namespace() -> dict:
    """The first python block of docs/operators.md, executed."""
    block = re.search(r"```python\n(.*?)```", DOCS.read_text(), re.S).group(1)
    namespace: dict = {}
    exec(compile(block, str(DOCS), "exec"), namespace)
    return namespace


@pytest.fixture
def registered():
    """Names registered by a test, removed after it (the registry is global)."""
    names: list[str] = []
    yield names
    for name in names:
        OPERATORS.pop(name, None)


def _scenario(operators: str):
    return parse_scenario(OPEN_ROOMS.replace("OPERATORS", operators), "open_rooms.toml")


def test_the_docs_operator_is_called_and_its_refinement_used_by_the_search(tmp_path, registered):
    """Heading straight for C from S runs into the corner between the four rooms (p = 0); the
    docs' `via` operator routes S -> C through B, whose legs go straight through doors."""
    scenario = _scenario('operators = ["via_B"]')
    calls: list[tuple] = []
    via = _docs_namespace()["via"](scenario.regions["B"].region, name="via_B")

    def counted(graph, edge, rollouts, options):
        calls.append((edge, type(rollouts).__name__, rollouts.n))
        return via(graph, edge, rollouts, options)
    autospec.register_operator("via_B", counted)
    registered.append("via_B")
    res = run_scenario(scenario, seed=0, out_dir=tmp_path, learner=FollowLearner(),
                       log=lambda s: None).result
    assert calls == [(("start", "C"), "Rollouts", 100)]       # converted from the buffer
    assert [(r["operator"], r["accepted"]) for r in res["refinements"]] == [("via_B", True)]
    assert res["search"]["operators"] == ["via_B"]
    assert res["path"] == ["start", "start_via_B", "C"]
    edges = {(e["source"], e["target"]): e["success_probability"] for e in res["edges"]}
    assert edges[("start", "C")] < 0.5 <= edges[("start", "start_via_B")]
    assert res["success_probability"] >= 0.9
    assert res["soundness"]["violations"] == 0 and res["soundness"]["containments_ok"]


def test_unknown_operator_names_stop_the_search_before_any_edge_is_learned(tmp_path):
    for operators, match in (('operators = ["seq", "nope"]', r"unknown refinement operator\(s\) "
                                                             r"\['nope'\]; registered: "),
                             ('operators = "seq"', "operators: expected a list of string"),
                             ('operators = ["seq", "seq"]', "listed twice")):
        with pytest.raises(ValueError, match=match):
            run_scenario(_scenario(operators), seed=0, out_dir=tmp_path / str(len(match)),
                         learner=FollowLearner(), log=lambda s: None)
        assert not list(tmp_path.glob("*/edges/*/meta.json"))


PLUGIN = """
from autospec.refine import RefinedGraph, RefinementRecord, register_operator

calls = []


def decline(graph, edge, rollouts, options):
    calls.append(edge)
    return RefinedGraph(None, RefinementRecord("plugin_decline", edge, declined=True,
                                               reason="a plugin that only looks"))


register_operator("plugin_decline", decline)
"""


def test_a_scenario_names_an_operator_of_a_module_it_imports(tmp_path, monkeypatch, registered):
    """``"module:op"``: what a scenario run from the command line uses (the module registers
    ``op`` when imported)."""
    (tmp_path / "my_refiners.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    registered.append("plugin_decline")
    scenario = _scenario('operators = ["my_refiners:plugin_decline"]')
    res = run_scenario(scenario, seed=0, out_dir=tmp_path / "run", learner=FollowLearner(),
                       log=lambda s: None).result
    import my_refiners

    assert my_refiners.calls == [("start", "C")]
    assert [(r["operator"], r["accepted"], r["reason"]) for r in res["refinements"]] == \
        [("plugin_decline", False, "a plugin that only looks")]
    assert res["path"] is None
    for bad, match in (("no_such_module:op", "cannot import 'no_such_module'"),
                       ("my_refiners:other", "registered no operator 'other'")):
        with pytest.raises(ValueError, match=match):
            list(candidates(scenario.graph, ("start", "C"), _rollouts(), operators=[bad]))


def test_register_operator_refuses_clashes_and_non_functions(registered):
    def decline(graph, edge, rollouts, options):
        return RefinedGraph(None, RefinementRecord("mine", edge, declined=True, reason="no"))
    assert autospec.register_operator("mine", decline) is decline
    registered.append("mine")
    with pytest.raises(ValueError, match="exists already"):
        autospec.register_operator("mine", decline)
    with pytest.raises(ValueError, match="exists already"):
        autospec.register_operator("seq", decline)
    autospec.register_operator("mine", decline, replace=True)
    with pytest.raises(TypeError, match="must be callable"):
        autospec.register_operator("other", "not a function")
    for name in ("two words", "a:b", ""):
        with pytest.raises(ValueError, match="non-empty string"):
            autospec.register_operator(name, decline)


def _rollouts() -> Rollouts:
    line = torch.linspace(0, 1, 5)[:, None].expand(5, 2)
    return Rollouts.synthetic(torch.stack([line * 4, line * 14]), [False, True])


def test_candidates_hold_a_registered_operator_to_the_contract(registered):
    scenario = _scenario("")
    graph, edge = scenario.graph, ("start", "C")
    via = _docs_namespace()["via"](scenario.regions["B"].region, name="via_B")
    autospec.register_operator("via_B", via)
    registered.append("via_B")
    (got,) = candidates(graph, edge, _rollouts(), operators=["via_B"])
    assert got.local_path == (("start", "start_via_B"), ("start_via_B", "C"))
    assert len(got.record.containments) == 3
    bad = {
        "wrong_type": (lambda g, e, r, o: g, "returned AbstractGraph, not a RefinedGraph"),
        "wrong_name": (via, "its record says operator 'via_B'"),
        "no_containments": (lambda g, e, r, o: RefinedGraph(
            via(g, e, r, o).graph, RefinementRecord("no_containments", e), local_path=(e,)),
            "lists no containments"),
    }
    for name, (fn, match) in bad.items():
        autospec.register_operator(name, fn)
        registered.append(name)
        with pytest.raises((TypeError, ValueError), match=match):
            list(candidates(graph, edge, _rollouts(), operators=[name]))
