"""Sweeps (autospec.sweep): parsing, the local process pool, Ray, faults and resume.

Every trial is a tiny one-edge 9-rooms scenario (a few seconds of PPO); the expensive part of
these tests is starting worker processes (each imports torch). Nothing here depends on timing:
faults are injected through the documented ``AUTOSPEC_SWEEP_FAULT`` hook.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from autospec import sweep
from autospec.sweep import driver
from autospec.sweep.backends import Completion
from autospec.io import read_json
from autospec.specs import SpecError
from autospec.sweep import (FAULT_ENV, FAULT_EXIT_CODE, SweepError, SweepExistsError,
                            parse_faults, parse_seeds, parse_variants, run_sweep)

TINY = (Path(__file__).parent / "data" / "tiny.toml").read_text()
"""The one-edge scenario shared by the tests and the sweep benchmark."""


@pytest.fixture
def tiny(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return path


def rows(out: Path, name: str = "trials.csv") -> list[dict[str, str]]:
    with open(out / name, newline="") as f:
        return list(csv.DictReader(f))


def by_id(outcome: sweep.SweepOutcome) -> dict[str, sweep.TrialRecord]:
    return {t.id: t for t in outcome.trials}


def assert_finished(out: Path, trial: str) -> dict[str, Any]:
    result = read_json(out / trial / "result.json")
    for key in ("scenario", "seed", "success_probability", "success_ci95", "env_steps",
                "wall_time_s"):
        assert key in result
    return result


# ------------------------------------------------------------------------------- parsing
@pytest.mark.parametrize("text,seeds", [
    ("0-4", [0, 1, 2, 3, 4]), ("0,2,5", [0, 2, 5]), ("0-2,7,10-11", [0, 1, 2, 7, 10, 11]),
    ("3", [3]), (" 1 , 1-2 ", [1, 2]),
])
def test_parse_seeds(text: str, seeds: list[int]) -> None:
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize("text,message", [
    ("", "no seeds"), ("4-2", "backwards"), ("a", "bad seed item 'a'"), ("1,,2", "bad seed"),
    ("-1", "bad seed item"), ("1-2-3", "bad seed item"),
])
def test_parse_seeds_rejects(text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_seeds(text)


def test_parse_variants_and_faults() -> None:
    assert parse_variants("autospec,dirl,monolithic,dirl") == ["autospec", "dirl", "monolithic"]
    with pytest.raises(ValueError, match=r"unknown variant\(s\) \['drl'\]"):
        parse_variants("autospec,drl")
    faults = parse_faults("exit:s/autospec-seed0@1+3, raise:s/dirl-seed2")
    assert faults["s/autospec-seed0"].mode == "exit"
    assert faults["s/autospec-seed0"].attempts == {1, 3}
    assert faults["s/dirl-seed2"].attempts is None
    for bad in ("boom:s/x", "raise", "raise:s/x@one"):
        with pytest.raises(SweepError, match=FAULT_ENV):
            parse_faults(bad)


def test_bad_arguments_are_clear(tiny: Path, tmp_path: Path) -> None:
    with pytest.raises(SweepError, match="unknown backend 'slurm'"):
        run_sweep([str(tiny)], backend="slurm", out_dir=tmp_path / "o")
    with pytest.raises(SweepError, match="--address is for the ray backend"):
        run_sweep([str(tiny)], address="1.2.3.4:6379", out_dir=tmp_path / "o")
    with pytest.raises(SweepError, match="several scenarios are named"):
        run_sweep([str(tiny), str(tiny)], out_dir=tmp_path / "o")
    with pytest.raises(SpecError, match="no scenario file"):
        run_sweep([str(tmp_path / "missing.toml")], out_dir=tmp_path / "o")
    with pytest.raises(SweepError, match="search_workers must be >= 1"):
        run_sweep([str(tiny)], search_workers=0, out_dir=tmp_path / "o")


# -------------------------------------------------------------------- faults (in process)
def test_a_trial_that_raises_is_recorded_and_retried_once(tiny: Path, tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch):
    """Serial backend (in process): one trial fails once and then succeeds, one always fails;
    the sweep completes and writes every aggregate."""
    monkeypatch.setenv(FAULT_ENV, "raise:tiny/autospec-seed0@1,raise:tiny/dirl-seed0")
    out = tmp_path / "out"
    outcome = run_sweep([str(tiny)], seeds="0", variants="autospec,dirl", backend="serial",
                        out_dir=out, search_workers=2, log=lambda m: None)
    trials = by_id(outcome)
    flaky, broken = trials["tiny/autospec-seed0"], trials["tiny/dirl-seed0"]
    result = json.loads((out / "tiny/autospec-seed0/result.json").read_text())
    assert result["search"]["workers"] == 2          # --search-workers reached the run
    assert (flaky.status, flaky.attempts, flaky.error) == ("done", 2, "")
    assert [h["outcome"] for h in flaky.history] == ["error", "done"]
    assert "InjectedFault" in flaky.history[0]["error"]
    assert "Traceback" in flaky.history[0]["traceback"]
    assert_finished(out, "tiny/autospec-seed0")
    assert (broken.status, broken.attempts) == ("failed", 2)
    assert broken.error.startswith("InjectedFault: injected fault")
    assert not outcome.ok and outcome.failed == [broken]

    table = {r["variant"]: r for r in rows(out)}
    assert table["autospec"]["status"] == "done" and table["autospec"]["attempts"] == "2"
    assert float(table["autospec"]["env_steps"]) > 0
    assert table["dirl"]["status"] == "failed" and "InjectedFault" in table["dirl"]["error"]
    summary = {r["variant"]: r for r in rows(out, "summary.csv")}
    assert summary["autospec"]["done"] == "1" and summary["dirl"]["failed"] == "1"
    assert summary["dirl"]["success_mean"] == ""
    assert "| tiny | dirl | 0/1, 1 failed |" in (out / "summary.md").read_text()
    state = read_json(out / "sweep.json")
    assert [t["status"] for t in state["trials"]] == ["done", "failed"]
    assert [p.name for p in outcome.plots["tiny"]] == ["success_vs_steps.png",
                                                       "success_bars.png"]
    assert all(p.exists() for p in outcome.plots["tiny"])


class FakeBackend:
    """Stands in for a process pool: a trial named in ``killers`` takes every trial in
    flight down with it (as a dying pool worker does); the others succeed."""

    isolate_retries = True

    def __init__(self, killers: set[str], capacity: int = 2) -> None:
        self.capacity = capacity
        self.killers = killers
        self.flight: list[tuple[str, sweep.TrialTask]] = []
        self.batches: list[list[str]] = []

    def submit(self, key: str, task: sweep.TrialTask) -> None:
        self.flight.append((key, task))

    def in_flight(self) -> int:
        return len(self.flight)

    def wait(self) -> list[Any]:
        flight, self.flight = self.flight, []
        self.batches.append([k for k, _ in flight])
        if any(k in self.killers and t.attempt == 1 for k, t in flight):
            return [Completion(k, None, "worker process died (test)", len(flight) > 1)
                    for k, _ in flight]
        summary = {"success_probability": 0.5, "success_ci95": [0.4, 0.6], "env_steps": 10,
                   "wall_time_s": 0.1}
        return [Completion(k, {"ok": True, "reused": False, "summary": summary,
                                      "trial_wall_s": 0.1, "worker": "fake"})
                for k, _ in flight]

    def close(self, abort: bool = False) -> None:
        pass


def test_a_pool_death_is_pinned_on_its_trial_by_running_suspects_alone(
        tiny: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fake = FakeBackend({"tiny/autospec-seed1"})
    monkeypatch.setattr(driver, "make_backend", lambda *a, **k: fake)
    outcome = run_sweep([str(tiny)], seeds="0-2", backend="local", out_dir=tmp_path / "o",
                        plots=False, log=lambda m: None)
    trials = by_id(outcome)
    # seeds 0 and 1 die together (nobody charged); each then runs alone: seed 1 dies again
    # and is charged, its retry runs alone and succeeds; seed 0 was never at fault.
    assert fake.batches[0] == ["tiny/autospec-seed0", "tiny/autospec-seed1"]
    assert all(len(b) == 1 for b in fake.batches[1:4])
    assert trials["tiny/autospec-seed0"].attempts == 1
    assert [h["outcome"] for h in trials["tiny/autospec-seed0"].history] == \
        ["worker_died_unattributed", "done"]
    assert trials["tiny/autospec-seed1"].attempts == 2
    assert [h["outcome"] for h in trials["tiny/autospec-seed1"].history] == \
        ["worker_died_unattributed", "worker_died", "done"]
    assert trials["tiny/autospec-seed2"].attempts == 1
    assert outcome.ok


# ------------------------------------------------------------------------ the local pool
def test_local_pool_runs_two_trials(tiny: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    outcome = run_sweep([str(tiny)], seeds="0", variants="autospec,dirl", backend="local",
                        workers=2, out_dir=out, log=lambda m: None)
    assert outcome.ok and len(outcome.trials) == 2
    assert assert_finished(out, "tiny/autospec-seed0")["refine"] is True
    assert assert_finished(out, "tiny/dirl-seed0")["refine"] is False
    workers = {t.history[-1]["worker"] for t in outcome.trials}
    assert all(w.rsplit(":", 1)[1] != str(os.getpid()) for w in workers)  # other processes
    assert [r["status"] for r in rows(out)] == ["done", "done"]
    assert "| tiny | dirl | 1/1 |" in (out / "summary.md").read_text()
    assert all(p.exists() for p in outcome.plots["tiny"])

    from benchmarks.sweep_runs import main as collect_runs    # the results tables' records
    collect_runs([str(out), "--out", str(tmp_path / "runs.json"), "--commit", "abc1234"])
    records = read_json(tmp_path / "runs.json")
    assert records["commit"] == "abc1234"
    assert [(r["variant"], r["seed"]) for r in records["rows"]] == [("autospec", 0), ("dirl", 0)]
    for r in records["rows"]:
        result = read_json(out / f"tiny/{r['variant']}-seed0/result.json")
        assert r["success_probability"] == result["success_probability"]
        assert r["edges"] == [[e["source"], e["target"], e["success_probability"]]
                              for e in result["edges"]] and len(r["edges"]) >= 1
    with pytest.raises(SystemExit, match="trials.csv: no such file"):
        collect_runs([str(tmp_path / "nowhere"), "--out", str(tmp_path / "x.json")])
    assert not (tmp_path / "x.json").exists()


def test_a_killed_worker_is_recorded_and_retried(tiny: Path, tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """The worker process dies (os._exit) in the first attempt: the pool breaks, the death is
    charged to the one trial in flight, and the retry (in a fresh pool) finishes it."""
    monkeypatch.setenv(FAULT_ENV, "exit:tiny/dirl-seed3@1")
    out = tmp_path / "out"
    outcome = run_sweep([str(tiny)], seeds="3", variants="dirl", backend="local", workers=1,
                        out_dir=out, plots=False, log=lambda m: None)
    (trial,) = outcome.trials
    assert (trial.status, trial.attempts) == ("done", 2)
    assert [h["outcome"] for h in trial.history] == ["worker_died", "done"]
    assert "BrokenProcessPool" in trial.history[0]["error"]
    assert assert_finished(out, "tiny/dirl-seed3")["refine"] is False


# ----------------------------------------------------------------------------------- Ray
def test_ray_backend_on_a_local_cluster(tiny: Path, tmp_path: Path,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    ray = pytest.importorskip("ray")
    monkeypatch.setenv(FAULT_ENV, "raise:tiny/dirl-seed1@1")
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        out = tmp_path / "out"
        outcome = run_sweep([str(tiny)], seeds="1", variants="autospec,dirl", backend="ray",
                            out_dir=out, plots=False, log=lambda m: None)
        assert ray.is_initialized()  # a cluster the sweep did not start is left running
    finally:
        ray.shutdown()
    trials = by_id(outcome)
    assert outcome.ok
    assert trials["tiny/autospec-seed1"].attempts == 1
    assert trials["tiny/dirl-seed1"].attempts == 2  # the injected error, then the retry
    assert "InjectedFault" in trials["tiny/dirl-seed1"].history[0]["error"]
    for t in trials:
        assert_finished(out, t)
    assert [r["status"] for r in rows(out)] == ["done", "done"]


# -------------------------------------------------------------------------------- resume
def test_resume_continues_a_killed_sweep_and_skips_finished_trials(tiny: Path,
                                                                   tmp_path: Path) -> None:
    """The CLI's sweep (serial backend) is killed during its second trial (an ``exit`` fault
    ends the driver process itself); ``--resume`` runs only that trial (the monolithic
    baseline), leaves the finished one untouched and lists both in the summary."""
    out = tmp_path / "out"
    env = {**os.environ, FAULT_ENV: "exit:tiny/monolithic-seed0@1"}
    proc = subprocess.run([sys.executable, "-m", "autospec.cli", "sweep", str(tiny),
                           "--seeds", "0", "--variants", "autospec,monolithic",
                           "--backend", "serial", "--out", str(out)],
                          env=env, capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == FAULT_EXIT_CODE, proc.stderr[-2000:]
    state = read_json(out / "sweep.json")
    assert [t["status"] for t in state["trials"]] == ["done", "running"]
    first = out / "tiny/autospec-seed0/result.json"
    stamp = first.stat().st_mtime_ns

    plan: dict[str, Any] = {"seeds": "0", "variants": "autospec,monolithic",
                            "backend": "serial", "out_dir": out, "plots": False,
                            "log": lambda m: None}
    with pytest.raises(SweepExistsError, match="--resume"):
        run_sweep([str(tiny)], **plan)

    outcome = run_sweep([str(tiny)], resume=True, **plan)
    trials = by_id(outcome)
    assert first.stat().st_mtime_ns == stamp
    assert trials["tiny/autospec-seed0"].reused and trials["tiny/autospec-seed0"].attempts == 1
    second = trials["tiny/monolithic-seed0"]
    assert (second.status, second.attempts) == ("done", 2)
    assert [h["outcome"] for h in second.history] == ["interrupted", "done"]
    stamp2 = (out / "tiny/monolithic-seed0/result.json").stat().st_mtime_ns

    again = run_sweep([str(tiny)], resume=True, **plan)
    assert again.ok
    assert first.stat().st_mtime_ns == stamp
    assert (out / "tiny/monolithic-seed0/result.json").stat().st_mtime_ns == stamp2
    assert [(r["variant"], r["status"]) for r in rows(out)] == [("autospec", "done"),
                                                                ("monolithic", "done")]
    summary = rows(out, "summary.csv")
    assert [(r["variant"], r["done"], r["trials"]) for r in summary] == [
        ("autospec", "1", "1"), ("monolithic", "1", "1")]
    assert read_json(out / "tiny/monolithic-seed0/result.json")["variant"] == "monolithic"
    assert len(read_json(out / "sweep.json")["sessions"]) == 3
