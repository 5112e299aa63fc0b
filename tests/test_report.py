"""The summary printed at the end of a run (`autospec.report`), read off real result.json files."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
from test_search import tiny

from autospec.io import read_json
from autospec.report import format_summary, print_summary
from autospec.run import run_scenario


@pytest.fixture(scope="module")
def result(tmp_path_factory) -> dict:
    """A real AutoSpec result of the tiny 2x2-rooms world whose only target is walled in: the
    edge is evaluated once, found unreachable, and every operator is tried and declines."""
    out = tmp_path_factory.mktemp("walled")
    scenario = tiny("achieve A")
    run_scenario(scenario, seed=0, out_dir=out, refine=True, log=lambda s: None)
    return read_json(out / "result.json")


def test_the_summary_opens_with_scenario_variant_seed_and_the_end_to_end_success(result):
    lines = format_summary(result, Path("runs/x")).splitlines()
    assert lines[0] == "== tiny | AutoSpec | seed 0 =="
    lo, hi = result["success_ci95"]
    assert lines[1] == (f"end-to-end success (original spec): "
                        f"{result['success_probability']:.3f} [{lo:.2f}, {hi:.2f}]")
    assert lines[2].startswith(f"env steps: {result['env_steps']:,}")
    assert lines[-1] == "results: runs/x/result.json"


def test_every_edge_gets_a_row_with_its_probability_steps_and_status(result):
    text = format_summary(result, Path("out"))
    assert result["edges"]
    for e in result["edges"]:
        row = [line for line in text.splitlines()
               if line.startswith(f"{e['source']} -> {e['target']} ")]
        assert len(row) == 1
        assert row[0].split()[3:] == [f"{e['success_probability']:.3f}", f"{e['env_steps']:,}",
                                      e["status"]]


def test_declined_refinements_are_listed_with_their_reason(result):
    text = format_summary(result, Path("out"))
    assert result["refinements"] and not any(r["accepted"] for r in result["refinements"])
    for r in result["refinements"]:
        assert f"  {r['operator']:<5} on start->A: declined ({r['reason']})" in text
    assert "accepted" not in text


def test_an_accepted_refinement_shows_its_score(result):
    res = copy.deepcopy(result)
    res["refinements"][0].update(score=0.9312, accepted=True, reason="")
    line = [ln for ln in format_summary(res, Path("out")).splitlines()
            if ln.startswith(f"  {res['refinements'][0]['operator']:<5}")][0]
    assert line.endswith("0.931 accepted")


def test_the_soundness_line_counts_violations_and_says_when_containments_fail(result):
    s = result["soundness"]
    text = format_summary(result, Path("out"))
    assert (f"soundness: {s['violations']} violation(s) in {s['checked_trajectories']} "
            f"checked trajectories; containments verified") in text
    res = copy.deepcopy(result)
    res["soundness"]["containments_ok"] = False
    assert "containments FAILED" in format_summary(res, Path("out"))


def test_a_run_without_a_path_prints_no_path_line_but_a_monolithic_one_names_its_variant(result):
    assert result["path"] is None
    assert "path:" not in format_summary(result, Path("out"))
    res = dict(result, variant="monolithic", path=["start", "A"])
    lines = format_summary(res, Path("out")).splitlines()
    assert lines[0] == "== tiny | monolithic | seed 0 =="
    assert "path: start -> A" in lines


def test_figures_are_listed_after_the_results_file_and_print_matches_format(result, capsys):
    figures = {"progress": Path("out/progress.png"), "layout": Path("out/layout.png")}
    text = format_summary(result, Path("out"), figures)
    assert text.splitlines()[-3:] == ["results: out/result.json",
                                      "figure progress: out/progress.png",
                                      "figure layout: out/layout.png"]
    print_summary(result, Path("out"), figures)
    assert capsys.readouterr().out == text + "\n"
