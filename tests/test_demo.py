"""`autospec demo`: the embedded default scenario, run by AutoSpec, drawn and summarised.

The default scenario runs here with tiny budgets (a second or two of PPO), which is enough to
check the wiring: which scenario, which variant, which files and which printed summary.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io

import pytest

from autospec.demo import run_demo
from autospec.io import read_json
from autospec.scenario import load_scenario


def _quick(scenario):
    """The scenario with budgets small enough for a test (its task and world unchanged)."""
    search = dataclasses.replace(scenario.search, edge_budget=4096, eval_episodes=64,
                                 final_episodes=64, max_refinements=1)
    train = dataclasses.replace(scenario.train, num_envs=64, frames_per_batch=2048,
                                minibatch_size=512, num_epochs=2)
    return dataclasses.replace(scenario, search=search, train=train)


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """One quick demo run: (folder, printed text, scenario)."""
    out = tmp_path_factory.mktemp("demo")
    scenario = _quick(load_scenario("default"))
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = run_demo(out, scenario)
    assert rc == 0
    return out, buf.getvalue(), scenario


def test_the_demo_runs_autospec_on_the_default_scenario(demo):
    out, _, scenario = demo
    default = load_scenario("default")
    result = read_json(out / "result.json")
    assert result["scenario"] == default.name
    assert result["seed"] == 0 and result["refine"] is True
    run = read_json(out / "run.json")
    assert run["formula"] == default.formula
    learned = {(e["source"], e["target"]) for e in result["edges"]}
    graph = scenario.graph
    assert {e.key for e in graph.out_edges(graph.source)} <= learned


def test_the_demo_prints_the_task_then_the_summary_and_its_figures(demo):
    out, text, scenario = demo
    lines = text.splitlines()
    assert lines[0] == f"AutoSpec demo: {scenario.description}"
    assert lines[1] == f"specification: {scenario.formula}"
    assert f"== {scenario.name} | AutoSpec | seed 0 ==" in lines
    assert f"results: {out / 'result.json'}" in lines
    for name in ("progress", "graphs", "layout"):
        assert f"figure {name}: {out / (name + '.png')}" in lines
        assert (out / f"{name}.png").exists()


def test_a_second_demo_in_the_same_folder_reloads_the_learned_edges(demo, capsys):
    out, _, scenario = demo
    before = read_json(out / "result.json")
    assert run_demo(out, scenario) == 0
    text = capsys.readouterr().out
    trained = [e for e in before["edges"] if e["train_steps"] > 0]
    assert trained and text.count("(reloaded)") >= len(trained)
    after = read_json(out / "result.json")
    assert [e["success_probability"] for e in after["edges"]] == \
        [e["success_probability"] for e in before["edges"]]
