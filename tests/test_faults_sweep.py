"""Faults of a sweep: a killed driver, a trial folder another attempt is writing, a resume
with a changed scenario. Real ``autospec sweep`` processes, killed with real signals."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from autospec.sweep import trial as sweep_trial
from autospec.cli import main
from autospec.io import read_json
from autospec.sweep import run_sweep

TINY = (Path(__file__).parent / "data" / "tiny.toml").read_text()


def session_processes(sid: int) -> list[int]:
    """Pids of the live (not zombie) processes of session ``sid``."""
    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) == sid and fields[0] != "Z":
            pids.append(int(stat.parent.name))
    return pids


def wait_for(what, timeout_s: float, every_s: float = 0.2) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if what():
            return True
        time.sleep(every_s)
    return bool(what())


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
def test_a_sigkilled_sweep_takes_its_workers_with_it_and_resumes(tmp_path: Path) -> None:
    """The driver of a local-backend sweep gets SIGKILL while its worker trains: within a few
    seconds no process of the sweep's session is left, and ``--resume`` finishes the trial."""
    toml = tmp_path / "slow.toml"
    toml.write_text(TINY.replace("edge_budget = 4096", "edge_budget = 16384"))
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "autospec.cli", "sweep", str(toml), "--seeds", "0",
         "--variants", "dirl", "--workers", "1", "--no-plots", "--out", str(out)],
        start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    log = out / "tiny" / "dirl-seed0" / "log.txt"
    try:
        assert wait_for(lambda: log.exists() and "search pass" in log.read_text(), 120), \
            "the trial never started"
        assert len(session_processes(proc.pid)) >= 2  # the driver and its worker
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        assert wait_for(lambda: not session_processes(proc.pid), 3), \
            f"orphaned workers: {session_processes(proc.pid)}"
    finally:
        for pid in session_processes(proc.pid):
            os.kill(pid, signal.SIGKILL)
    outcome = run_sweep([str(toml)], seeds="0", variants="dirl", backend="serial",
                        out_dir=out, resume=True, plots=False, log=lambda m: None)
    (trial,) = outcome.trials
    assert trial.status == "done"
    assert [h["outcome"] for h in trial.history] == ["interrupted", "done"]
    attempts = [line for line in log.read_text().splitlines() if line.startswith("== attempt")]
    assert len(attempts) == 2 and "(resuming this folder)" in attempts[1]


def test_a_trial_folder_another_process_writes_is_refused_and_retried(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A process holds the trial folder's lock: each attempt waits, is refused with a message
    naming the holder, and is retried; once the holder is gone the resume runs the trial."""
    toml = tmp_path / "tiny.toml"
    toml.write_text(TINY)
    out = tmp_path / "out"
    lock = out / "tiny" / "dirl-seed0" / ".lock"
    lock.parent.mkdir(parents=True)
    holder = subprocess.Popen(
        [sys.executable, "-c", "import fcntl, os, sys, time; f = open(sys.argv[1], 'a+'); "
         "fcntl.flock(f, fcntl.LOCK_EX); f.write(f'pid {os.getpid()} on test\\n'); f.flush(); "
         "print('held', flush=True); time.sleep(120)", str(lock)],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        monkeypatch.setattr(sweep_trial, "TRIAL_LOCK_WAIT_S", 0.5)
        outcome = run_sweep([str(toml)], seeds="0", variants="dirl", backend="serial",
                            out_dir=out, resume=True, plots=False, log=lambda m: None)
        (trial,) = outcome.trials
        assert (trial.status, trial.attempts) == ("failed", 2)
        assert "is locked by another process" in trial.error
        assert f"pid {holder.pid} on test" in trial.error
        assert not (out / "tiny" / "dirl-seed0" / "run.json").exists()
    finally:
        holder.kill()
        holder.wait()
    outcome = run_sweep([str(toml)], seeds="0", variants="dirl", backend="serial",
                        out_dir=out, resume=True, plots=False, log=lambda m: None)
    assert outcome.ok


def test_a_sweep_resume_with_a_changed_scenario_is_refused_naming_the_key(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    toml = tmp_path / "tiny.toml"
    toml.write_text(TINY)
    out = tmp_path / "out"
    args = ["sweep", str(toml), "--seeds", "0", "--variants", "dirl", "--backend", "serial",
            "--no-plots", "--out", str(out)]
    assert main(args) == 0
    state = (out / "sweep.json").read_bytes()
    toml.write_text(TINY.replace("edge_budget = 4096", "edge_budget = 8192"))
    capsys.readouterr()
    assert main([*args, "--resume"]) == 2
    err = capsys.readouterr().err
    assert "scenario tiny" in err and "search.edge_budget: 4096 -> 8192" in err
    assert (out / "sweep.json").read_bytes() == state
    assert read_json(out / "sweep.json")["fingerprints"]["tiny"]["search.edge_budget"] == 4096
