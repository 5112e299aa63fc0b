"""The typed run result (autospec.result): its JSON round trip, its checks, and the readers
(sweep, plots, summary) that go through it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from autospec.plots import compare_runs
from autospec.report import format_summary
from autospec.result import SCHEMA, ResultError, RunResult
from autospec.sweep import finished_result

names = st.text(st.characters(categories=["L", "N"]), min_size=1, max_size=8)
probabilities = st.floats(0.0, 1.0)


@st.composite
def results(draw: st.DrawFn) -> RunResult:
    lo, hi = sorted((draw(probabilities), draw(probabilities)))
    return RunResult(
        scenario=draw(names), seed=draw(st.integers(0, 2**31)),
        success_probability=draw(probabilities), success_ci95=(lo, hi),
        env_steps=draw(st.integers(0, 10**9)), wall_time_s=draw(st.floats(0, 1e6)),
        refine=draw(st.booleans()), variant=draw(st.none() | st.just("monolithic")),
        reload_eval_steps=draw(st.integers(0, 10**6)), sessions=draw(st.integers(1, 9)),
        path=draw(st.none() | st.lists(names, min_size=1, max_size=4)),
        edges=draw(st.lists(st.fixed_dictionaries({"source": names, "target": names}),
                            max_size=3)),
        extra=draw(st.dictionaries(st.sampled_from(["training", "policy"]),
                                   st.integers(), max_size=2)))


@given(results())
def test_a_result_survives_its_json_form(result: RunResult) -> None:
    text = json.dumps(result.to_json())
    back = RunResult.from_json(json.loads(text))
    assert back == result
    assert json.loads(text)["schema"] == SCHEMA
    assert back["env_steps"] == result.env_steps and back.get("training") == \
        result.extra.get("training")


BASE = {"scenario": "tiny", "seed": 0, "success_probability": 0.5,
        "success_ci95": [0.4, 0.6], "env_steps": 10, "wall_time_s": 1.0}


@pytest.mark.parametrize("change,message", [
    ({"schema": 2}, "result schema 2"),
    ({"success_probability": 1.5}, "success_probability must lie in [0, 1]"),
    ({"success_probability": "high"}, "success_probability must be a number"),
    ({"seed": 1.5}, "seed must be an integer"),
    ({"env_steps": float("nan")}, "env_steps must be an integer"),
    ({"success_ci95": [0.1]}, "success_ci95 must be [lo, hi]"),
    ({"scenario": 3}, "scenario must be a string"),
])
def test_a_bad_result_is_an_error_naming_the_file_and_key(change: dict, message: str) -> None:
    with pytest.raises(ResultError, match=r"^x\.json: ") as e:
        RunResult.from_json({**BASE, **change}, "x.json")
    assert message in str(e.value)


def test_a_result_without_a_schema_stamp_reads_as_schema_one() -> None:
    assert RunResult.from_json(BASE).success_ci95 == (0.4, 0.6)


def test_readers_go_through_the_type(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    result = RunResult(**{**BASE, "success_ci95": (0.4, 0.6)}, refine=False,
                       path=["start", "R10"])
    result.save(run / "result.json")
    assert finished_result(run, "tiny", "dirl", 0) == result
    assert finished_result(run, "tiny", "autospec", 0) is None
    assert "== tiny | DiRL | seed 0 ==" in format_summary(result, run)
    assert format_summary(result.to_json(), run) == format_summary(result, run)
    assert [p.name for p in compare_runs([run], tmp_path / "plots")] == [
        "success_vs_steps.png", "success_bars.png"]
    (run / "result.json").write_text('{"scenario": "tiny", "seed": 0}')
    assert finished_result(run, "tiny", "dirl", 0) is None
    with pytest.raises(ResultError, match="result.json: missing key"):
        compare_runs([run], tmp_path / "plots")
