"""The console: TorchRL quiet unless ``-v``, the search and sweep progress (bars on a terminal,
plain lines elsewhere), and the per-edge bar's label."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from autospec.progress import SearchProgress, SweepProgress, edge_label
from autospec.scenario import DEFAULT_SCENARIO
from autospec.trainers.ppo import _progress

TORCHRL_INFO = "Initialized LazyTensorStorage"


def _cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """The command line in a fresh process (TorchRL imported after ``main`` starts, as in
    the installed ``autospec`` script), its output not a terminal."""
    env = {k: v for k, v in os.environ.items() if k != "RL_LOGGING_LEVEL"}
    code = f"from autospec.cli import main; raise SystemExit(main({args!r}))"
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=120)


@pytest.mark.slow
def test_the_console_is_quiet_by_default_and_verbose_with_v(tmp_path):
    tiny = DEFAULT_SCENARIO.replace("edge_budget = 60000", "edge_budget = 256") \
        .replace("eval_episodes = 500", "eval_episodes = 16") \
        .replace("final_episodes = 500", "final_episodes = 16")
    (tmp_path / "tiny.toml").write_text(tiny)
    run = ["run", "tiny.toml", "--logger", "none", "--out"]
    quiet = _cli(run + ["quiet"], tmp_path)
    assert quiet.returncode == 0, quiet.stderr
    assert TORCHRL_INFO not in quiet.stdout + quiet.stderr
    assert "search: 1 edge learned, 0 refinement rounds (0 accepted), no path yet" \
        in quiet.stdout                           # plain progress lines: no terminal here
    verbose = _cli(["-v"] + run + ["verbose"], tmp_path)
    assert verbose.returncode == 0, verbose.stderr
    assert TORCHRL_INFO in verbose.stdout + verbose.stderr


def test_search_progress_follows_the_most_probable_path_into_a_final_vertex():
    lines: list[str] = []
    bar = SearchProgress(["GOAL"], "start", tty=False, log=lines.append)
    assert bar.best_path() is None
    bar.edge_done("start", "A", 0.5)
    bar.edge_done("start", "B", 0.9)
    bar.edge_done("A", "GOAL", 0.8)               # 0.40 through A
    assert bar.best_path() == (0.4, ("start", "A", "GOAL"))
    bar.edge_done("B", "GOAL", 0.5)               # 0.45 through B beats it
    bar.edge_done("GOAL", "A", 1.0)               # back edges make no cycles
    best = bar.best_path()
    assert best is not None and abs(best[0] - 0.45) < 1e-12
    assert best[1] == ("start", "B", "GOAL") and bar.best["A"][1] == ("start", "A")
    bar.refined([{"accepted": False}, {"accepted": True}])
    bar.refined([])                               # a spent refinement budget is no round
    assert lines[-1] == ("search: 5 edges learned, 1 refinement round (1 accepted), best path "
                         "p=0.450 (start->B->GOAL)")
    assert len(lines) == 6


def test_the_edge_bar_is_labelled_by_the_edge_in_training():
    bar = SearchProgress(["GOAL"], "start", tty=False, log=lambda m: None)
    bar.edge_started("MID1", "GOAL")
    assert edge_label() == "edge MID1->GOAL"
    edge_bar = _progress(True, 100)
    try:
        assert edge_bar.desc == "edge MID1->GOAL"
    finally:
        edge_bar.close()
    bar.close()
    assert edge_label() == "edge"


def test_bars_on_a_terminal_show_the_status(capsys):
    bar = SearchProgress(["GOAL"], "start", tty=True)
    bar.edge_started("start", "GOAL")
    bar.edge_done("start", "GOAL", 0.5)
    bar.write("a message")
    bar.close()
    sweep = SweepProgress(2, tty=True)
    sweep.update(running=1, trial="demo/dirl-seed0")
    sweep.update(running=0, trial="demo/dirl-seed0", failed=True)
    sweep.close()
    captured = capsys.readouterr()
    assert "a message" in captured.out
    assert "search (edge start->GOAL): 1 edge learned, 0 refinement rounds (0 accepted), best " \
           "path p=0.500 (start->GOAL)" in captured.err
    assert "sweep (demo/dirl-seed0): 1/2 done, 0 running, 1 failed" not in captured.err
    assert "sweep (demo/dirl-seed0): 0/2 done, 0 running, 1 failed" in captured.err


def test_sweep_progress_off_a_terminal_is_one_line_per_finished_trial():
    lines: list[str] = []
    sweep = SweepProgress(3, tty=False, log=lines.append)
    sweep.update(running=2, trial="a")
    sweep.update(running=2, trial="b")
    sweep.update(running=1, trial="a", done=True)
    sweep.update(running=0, trial="b", failed=True)
    sweep.write("message")
    assert lines == ["sweep: 1/3 done, 1 running, 0 failed",
                     "sweep: 1/3 done, 0 running, 1 failed", "message"]


def test_v_is_accepted_before_and_after_the_command():
    from autospec.cli import build_parser

    parser = build_parser()
    assert not parser.parse_args(["run", "x"]).verbose
    assert parser.parse_args(["-v", "run", "x"]).verbose
    assert parser.parse_args(["sweep", "x", "--verbose"]).verbose
