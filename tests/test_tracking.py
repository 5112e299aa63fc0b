"""Experiment tracking through TorchRL's loggers, offline (no network): what a CSV folder and
an offline W&B run hold after real runs, read back from their files."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import matplotlib.pyplot as plt
import pytest

from autospec.cli import main
from autospec.scenario import DEFAULT_SCENARIO
from autospec.search import EdgeRecord
from autospec.tracking import ATTEMPT_COLUMNS, edge_metrics, make_tracker
from wandb_offline import read_offline_run


def _tiny_default(path: Path, budget: int = 4096) -> Path:
    """The default scenario with a budget that trains a few batches per edge."""
    text = DEFAULT_SCENARIO.replace("edge_budget = 60000", f"edge_budget = {budget}") \
        .replace("eval_episodes = 500", "eval_episodes = 32") \
        .replace("final_episodes = 500", "final_episodes = 32")
    assert text != DEFAULT_SCENARIO
    path.write_text(text)
    return path


@pytest.fixture
def offline_wandb(monkeypatch, tmp_path):
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_DIR", str(tmp_path))
    monkeypatch.setenv("WANDB_SILENT", "true")


def _picture(path: Path) -> Path:
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    fig.savefig(path)
    plt.close(fig)
    return path


def _record(curve: list[dict]) -> EdgeRecord:
    return EdgeRecord("start", "GOAL", 0.75, (0.6, 0.9), env_steps=1500, train_steps=1024,
                      wall_time_s=1.0, status="learned", key="k", curve=curve)


def test_edge_metrics_place_the_curve_on_the_run_env_step_axis():
    curve = [{"env_steps": 512, "success_rate": 0.25, "window_success_rate": None},
             {"env_steps": 1024, "success_rate": None, "window_success_rate": 0.5}]
    metrics = edge_metrics(_record(curve), end_step=10_000)
    # the edge cost 1500 steps and ended at 10000: its training began at 8500
    assert metrics == [("edge/start->GOAL/success_rate", 0.25, 9012),
                       ("edge/start->GOAL/window_success_rate", 0.5, 9524),
                       ("edge/start->GOAL/success_probability", 0.75, 10_000),
                       ("edge/start->GOAL/train_steps", 1024, 10_000)]


def test_csv_tracker_writes_per_edge_files_and_events(tmp_path):
    t = make_tracker("csv", tmp_path, "run", {"search": {"threshold": 0.9}})
    curve = [{"env_steps": 512, "success_rate": 0.25}, {"env_steps": 1024, "success_rate": 0.5}]
    for name, value, step in edge_metrics(_record(curve), 10_000):
        t.scalar(name, value, step)
    attempt = {"operator": "or", "edge": ["start", "GOAL"], "accepted": True, "score": 0.95}
    t.event("refine/attempt", attempt, 10_000)
    t.close()
    scalars = tmp_path / "logs" / "run" / "scalars" / "edge" / "start->GOAL"
    with (scalars / "success_rate.csv").open() as f:
        assert [(int(s), float(v)) for s, v in csv.reader(f)] == [(9012, 0.25), (9524, 0.5)]
    with (scalars / "success_probability.csv").open() as f:
        assert [(int(s), float(v)) for s, v in csv.reader(f)] == [(10_000, 0.75)]
    lines = (tmp_path / "logs" / "events.jsonl").read_text().splitlines()
    assert [json.loads(x) for x in lines] == [{"name": "refine/attempt", "step": 10_000,
                                              "payload": attempt}]


def test_wandb_tracker_logs_every_scalar_against_env_step(tmp_path, offline_wandb):
    t = make_tracker("wandb", tmp_path, "run", {"seed": 3}, group="sweepA", tags=("a", "b"),
                     job_type="dirl")
    t.scalar("final/success_probability", 1.0, 10)
    t.scalar("final/success_probability", 0.5, 5)  # an earlier step is kept, not dropped
    t.images({"layout": _picture(tmp_path / "p.png")}, 10)
    t.close()
    run = read_offline_run(tmp_path)
    assert (run.run.run_group, list(run.run.tags), run.run.job_type) == ("sweepA", ["a", "b"],
                                                                          "dirl")
    assert run.config["seed"] == 3
    rows = [(r["env_step"], r["final/success_probability"]) for r in run.history
            if "final/success_probability" in r]
    assert rows == [(10, 1.0), (5, 0.5)]
    assert run.step_metrics["final/success_probability"] == "env_step"
    image = run.column("figures/layout")[0]
    assert image["_type"] == "image-file" and (run.directory / "files" / image["path"]).exists()


def test_a_wandb_run_logs_edges_refinements_live_and_figures(tmp_path, offline_wandb):
    scenario = _tiny_default(tmp_path / "tiny.toml")
    out = tmp_path / "run"
    assert main(["run", str(scenario), "--out", str(out), "--logger", "wandb"]) == 0
    result = json.loads((out / "result.json").read_text())
    run = read_offline_run(out)
    assert list(run.run.tags) == ["or_refine", "autospec", "seed0"]
    assert run.run.job_type == "autospec" and run.run.display_name == "or_refine-autospec-seed0"

    for edge in result["edges"]:
        prefix = f"edge/{edge['source']}->{edge['target']}"
        assert run.column(f"{prefix}/success_probability") == [edge["success_probability"]]
        curve = [r["env_step"] for r in run.history if f"{prefix}/success_rate" in r]
        assert curve and curve == sorted(curve) and curve[-1] <= result["env_steps"]
        assert run.step_metrics[f"{prefix}/success_rate"] == "env_step"

    assert result["refinements"], "the tiny default scenario should need refinement"
    logged = [r for r in run.history if "refine/attempt" in r]
    assert [r["refine/attempt"]["nrows"] for r in logged] == \
        list(range(1, len(result["refinements"]) + 1))   # live: one more row each time
    final_row = next(i for i, r in enumerate(run.history) if "final/success_probability" in r)
    assert run.history.index(logged[-1]) < final_row   # logged as decided, before the end
    table = run.table("refine/attempt")
    assert table["columns"] == list(ATTEMPT_COLUMNS)
    rows = [dict(zip(table["columns"], row)) for row in table["data"]]
    assert [(r["operator"], r["edge"], r["accepted"], r["score"], r["reason"]) for r in rows] == \
        [(a["operator"], "->".join(a["edge"]), a["accepted"], a["score"], a["reason"])
         for a in result["refinements"]]
    assert all(json.loads(r["before"]) == a["before"] for r, a in zip(rows, result["refinements"]))

    for name in ("graphs", "layout", "progress"):
        image = run.column(f"figures/{name}")[0]
        assert (run.directory / "files" / image["path"]).stat().st_size > 1000


def test_a_wandb_sweep_groups_its_trials_by_the_sweep_folder(tmp_path, offline_wandb):
    from autospec.sweep import run_sweep

    scenario = _tiny_default(tmp_path / "tiny.toml", budget=256)
    out = tmp_path / "mysweep"
    outcome = run_sweep([str(scenario)], seeds=[1], variants=["dirl"], backend="serial",
                        out_dir=out, plots=False, logger="wandb", log=lambda m: None)
    assert outcome.ok
    run = read_offline_run(out / "or_refine" / "dirl-seed1")
    assert run.run.run_group == "mysweep"
    assert list(run.run.tags) == ["or_refine", "dirl", "seed1"] and run.run.job_type == "dirl"
    assert run.column("final/success_probability") == \
        [json.loads((out / "or_refine" / "dirl-seed1" / "result.json").read_text())[
            "success_probability"]]
    assert run.column("figures/graphs")


def test_unknown_loggers_are_refused(tmp_path, capsys):
    from autospec.sweep import SweepError, run_sweep

    with pytest.raises(ValueError, match="unknown logger"):
        make_tracker("tensorboard", tmp_path, "x", {})
    with pytest.raises(SweepError, match="unknown logger 'tensorboard'"):
        run_sweep(["default"], logger="tensorboard", out_dir=tmp_path / "s")
    with pytest.raises(SystemExit) as e:
        main(["sweep", "default", "--logger", "tensorboard", "--out", str(tmp_path / "s")])
    assert e.value.code == 2 and "--logger" in capsys.readouterr().err
