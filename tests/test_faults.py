"""Faults of one run: a resume of another run, corrupt checkpoints, totals across resumes,
refused and broken set-ups, file permissions. Real runs of a one-edge scenario, real files
corrupted on disk."""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import shutil
import stat
from pathlib import Path
from typing import Any

import pytest
import torch

from autospec.cli import main
from autospec.io import atomic_write_json, file_sha256, read_json
from autospec.run import RunMismatchError, run_scenario
from autospec.scenario import parse_scenario

TINY = (Path(__file__).parent / "data" / "tiny.toml").read_text()
LEARNS = TINY.replace("edge_budget = 4096", "edge_budget = 40960")
"""the tiny scenario with a budget its edge learns something in (success > 0)"""


def snapshot(folder: Path) -> dict[str, tuple[int, bytes]]:
    return {str(p.relative_to(folder)): (p.stat().st_mtime_ns, p.read_bytes())
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished DiRL run of :data:`LEARNS` (its scenario file beside it as scenario.toml)."""
    root = tmp_path_factory.mktemp("finished")
    (root / "scenario.toml").write_text(LEARNS)
    run_scenario(parse_scenario(LEARNS, "scenario.toml"), seed=0, refine=False,
                 out_dir=root / "run", log=lambda m: None)
    return root


@pytest.fixture
def run_copy(finished: Path, tmp_path: Path) -> Path:
    shutil.copytree(finished, tmp_path / "copy")
    return tmp_path / "copy"


def resume(folder: Path, text: str = LEARNS) -> tuple[dict[str, Any], list[str]]:
    lines: list[str] = []
    outcome = run_scenario(parse_scenario(text, "scenario.toml"), seed=0, refine=False,
                           out_dir=folder, resume=True, log=lines.append)
    return outcome.result, lines


def the_checkpoint(run: Path) -> tuple[Path, Path]:
    (edge,) = (run / "edges").iterdir()
    return edge / "policy.pt", edge / "meta.json"


# ---------------------------------------------------------------------------- fingerprint
def test_a_resume_with_a_changed_budget_is_refused_naming_the_key(
        run_copy: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = snapshot(run_copy / "run")
    toml = run_copy / "scenario.toml"
    toml.write_text(LEARNS.replace("edge_budget = 40960", "edge_budget = 16384"))
    code = main(["run", str(toml), "--out", str(run_copy / "run"), "--resume", "--no-refine",
                 "--logger", "csv"])
    assert code == 2
    assert "search.edge_budget: 40960 -> 16384" in capsys.readouterr().err
    assert snapshot(run_copy / "run") == before  # not even the tracker's files


def test_a_different_scenario_file_with_the_same_name_is_refused(run_copy: Path) -> None:
    other = LEARNS.replace('formula = "achieve R10"', 'formula = "achieve R01"').replace(
        "R10 = { centre = [1, 0] }", "R10 = { centre = [1, 0] }\nR01 = { centre = [0, 1] }")
    before = snapshot(run_copy / "run")
    with pytest.raises(RunMismatchError) as e:
        resume(run_copy / "run", other)
    assert 'scenario.spec.formula: "achieve R10" -> "achieve R01"' in str(e.value)
    assert "scenario.regions.R01.centre: (absent) -> [0, 1]" in str(e.value)
    assert snapshot(run_copy / "run") == before


def test_a_resume_with_more_workers_is_the_same_run(run_copy: Path) -> None:
    scenario = parse_scenario(LEARNS, "scenario.toml")
    scenario = dataclasses.replace(scenario, search=dataclasses.replace(scenario.search,
                                                                        workers=2))
    outcome = run_scenario(scenario, seed=0, refine=False, out_dir=run_copy / "run",
                           resume=True, log=lambda m: None)
    assert outcome.result["sessions"] == 2


# ------------------------------------------------------------------------ refused / set-up
def test_a_refused_run_writes_nothing(run_copy: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    before = snapshot(run_copy / "run")
    code = main(["run", str(run_copy / "scenario.toml"), "--out", str(run_copy / "run"),
                 "--no-refine", "--logger", "csv"])
    assert code == 2
    assert "already holds a run; pass --resume" in capsys.readouterr().err
    assert snapshot(run_copy / "run") == before


def test_a_run_that_fails_in_its_set_up_leaves_no_run_json(tmp_path: Path) -> None:
    scenario = parse_scenario(TINY, "tiny.toml")
    bad_search = dataclasses.replace(scenario.search)
    object.__setattr__(bad_search, "workers", 0)  # past the config's own check: Search refuses it
    broken = dataclasses.replace(scenario, search=bad_search)
    with pytest.raises(ValueError, match="workers must be >= 1"):
        run_scenario(broken, out_dir=tmp_path / "run", log=lambda m: None)
    assert not (tmp_path / "run" / "run.json").exists()
    run_scenario(scenario, out_dir=tmp_path / "run", log=lambda m: None)  # no --resume needed
    assert (tmp_path / "run" / "result.json").exists()


# ---------------------------------------------------------------------------- checkpoints
def _resign(policy: Path, meta: Path) -> None:
    """Update meta.json's checksum to the corrupt file's, so that the check after it speaks."""
    atomic_write_json(meta, {**read_json(meta), "sha256": file_sha256(policy)})


def _nan(policy: Path, meta: Path) -> None:
    state = torch.load(policy, weights_only=True)
    state = {k: torch.full_like(v, float("nan")) if v.is_floating_point() else v
             for k, v in state.items()}
    torch.save(state, policy)
    _resign(policy, meta)


def _changed(policy: Path, meta: Path) -> None:
    state = torch.load(policy, weights_only=True)
    torch.save({k: v * 0.5 if v.is_floating_point() else v for k, v in state.items()}, policy)


def _truncated(policy: Path, meta: Path) -> None:
    policy.write_bytes(policy.read_bytes()[: policy.stat().st_size // 2])
    _resign(policy, meta)


def _garbage(policy: Path, meta: Path) -> None:
    policy.write_bytes(bytes(range(256)) * 40)
    _resign(policy, meta)


class _Payload:
    pass


def _pickle(policy: Path, meta: Path) -> None:
    """A pickle of an arbitrary object (``weights_only=True`` refuses it)."""
    policy.write_bytes(pickle.dumps({"weight": _Payload()}))
    _resign(policy, meta)


def _bad_meta(policy: Path, meta: Path) -> None:
    meta.write_text(meta.read_text()[:40])


def _claims_otherwise(policy: Path, meta: Path) -> None:
    """meta.json's saved evaluation far from what the weights achieve (the other end of
    [0, 1] from the saved value)."""
    data = read_json(meta)
    high = data["evaluation"]["success_probability"] < 0.5
    data["evaluation"] = {**data["evaluation"], "success_probability": 0.97 if high else 0.03,
                          "success_ci95": [0.92, 0.99] if high else [0.01, 0.08]}
    atomic_write_json(meta, data)


@pytest.mark.slow
@pytest.mark.parametrize("corrupt,which,reason", [
    (_nan, "policy.pt", "holds non-finite weights"),
    (_changed, "policy.pt", "SHA-256 does not match"),
    (_truncated, "policy.pt", "cannot be read as weights"),
    (_garbage, "policy.pt", "cannot be read as weights"),
    (_pickle, "policy.pt", "cannot be read as weights"),
    (_bad_meta, "meta.json", "not a checkpoint record"),
    (_claims_otherwise, "policy.pt", "far outside its saved interval"),
], ids=["nan", "checksum", "truncated", "garbage", "pickle", "meta", "interval"])
def test_a_corrupt_checkpoint_is_learned_again_with_one_line_naming_it(
        run_copy: Path, corrupt, which: str, reason: str) -> None:
    run = run_copy / "run"
    original = read_json(run / "result.json")
    policy, meta = the_checkpoint(run)
    corrupt(policy, meta)
    result, lines = resume(run)
    named = [line for line in lines if str(policy.parent / which) in line]
    assert len(named) == 1 and reason in named[0] and "learning the edge again" in named[0]
    assert [r["file"] for r in result["retrained_checkpoints"]] == [str(policy.parent / which)]
    assert result["success_probability"] == original["success_probability"] > 0
    assert read_json(run / "result.json")["success_probability"] == \
        original["success_probability"]
    assert read_json(meta)["sha256"] == file_sha256(policy)  # learned again and saved


# --------------------------------------------------------------------------------- totals
def test_resumed_runs_report_cumulative_totals_and_reload_evaluations_apart(
        run_copy: Path) -> None:
    run = run_copy / "run"
    first = read_json(run / "result.json")
    assert (first["sessions"], first["reload_eval_steps"]) == (1, 0)
    result, _ = resume(run)
    meta = read_json(the_checkpoint(run)[1])
    assert result["env_steps"] == first["env_steps"]  # the same work, counted once
    assert result["reload_eval_steps"] == meta["eval_steps"] > 0
    assert result["wall_time_s"] > first["wall_time_s"]
    assert result["sessions"] == 2
    state = read_json(run / "state.json")
    assert (state["sessions"], state["env_steps"], state["reload_eval_steps"]) == (
        2, result["env_steps"], result["reload_eval_steps"])
    assert state["wall_time_s"] == pytest.approx(result["wall_time_s"])
    third, _ = resume(run)
    assert third["reload_eval_steps"] == 2 * meta["eval_steps"]
    assert third["env_steps"] == first["env_steps"] and third["sessions"] == 3


# ---------------------------------------------------------------------------- permissions
@pytest.mark.parametrize("umask,mode", [(0o022, 0o644), (0o027, 0o640), (0o002, 0o664)])
def test_output_files_honour_the_umask(tmp_path: Path, umask: int, mode: int) -> None:
    old = os.umask(umask)
    try:
        atomic_write_json(tmp_path / "x.json", {"a": 1})
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "x.json").stat().st_mode) == mode
    assert json.loads((tmp_path / "x.json").read_text()) == {"a": 1}


def test_a_finished_run_writes_no_private_files(finished: Path) -> None:
    private = [p for p in (finished / "run").rglob("*")
               if p.is_file() and not stat.S_IMODE(p.stat().st_mode) & 0o044]
    assert private == []


# ---------------------------------------------------------------------------------- locks
def test_a_run_folder_another_process_writes_is_refused(run_copy: Path) -> None:
    import subprocess
    import sys

    from autospec.run import RunLockedError

    lock = run_copy / "run" / ".lock"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import fcntl, sys, time; f = open(sys.argv[1], 'a+'); "
         "fcntl.flock(f, fcntl.LOCK_EX); print('held', flush=True); time.sleep(120)", str(lock)],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        before = snapshot(run_copy / "run")
        with pytest.raises(RunLockedError, match="is locked by another process"):
            resume(run_copy / "run")
        assert snapshot(run_copy / "run") == before
    finally:
        holder.kill()
        holder.wait()


def test_a_worse_re_evaluation_of_the_same_checkpoints_keeps_the_finished_result(
        tmp_path: Path) -> None:
    from autospec.result import RunResult
    from autospec.run import _keep_finished

    finished = RunResult("tiny", 0, 0.9, (0.8, 0.95), 100, 1.0)
    finished.save(tmp_path / "result.json")
    worse = RunResult("tiny", 0, 0.0, (0.0, 0.05), 100, 2.0)
    lines: list[str] = []
    assert _keep_finished(tmp_path, finished, worse, [], lines.append) == finished
    assert RunResult.load(tmp_path / "result.json") == finished
    assert len(lines) == 1 and "kept (success 0.900)" in lines[0]
    retrained = [{"file": "edges/k/policy.pt", "reason": "holds non-finite weights"}]
    assert _keep_finished(tmp_path, finished, worse, retrained, lines.append) == worse
    assert RunResult.load(tmp_path / "result.json") == worse  # new work: written, and said
    assert "0.900 -> 0.000 after learning 1 broken checkpoint(s) again" in lines[1]
