"""The `autospec` command line: help, scenario errors, `show`."""

import numpy as np
import pytest
from matplotlib.image import imread

from autospec.cli import main


def test_help_lists_the_subcommands(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for cmd in ("run", "show", "sweep", "plot", "bench", "demo"):
        assert cmd in out


@pytest.mark.parametrize("command", ["run", "show"])
def test_unknown_scenario_is_a_clear_error(command, capsys):
    assert main([command, "no_such_scenario"]) == 2
    assert f"autospec {command}: no scenario file 'no_such_scenario'" in capsys.readouterr().err


def test_show_draws_graph_and_layout(tmp_path, capsys):
    assert main(["show", "or_refine", "--out", str(tmp_path)]) == 0
    assert "flowchart LR" in capsys.readouterr().out
    for name in ("graph.png", "layout.png"):       # what they show: tests/test_plots.py
        img = imread(tmp_path / name)
        assert img.ndim == 3 and min(img.shape[:2]) > 200, name
        assert len(np.unique(img.reshape(-1, img.shape[-1]), axis=0)) > 20, name  # not blank


def test_show_prints_what_the_oracle_can_do_and_names_an_edge_it_cannot(tmp_path, capsys):
    """R00 -> R10 is one door, about 10 units: 20 steps do it, 5 cannot."""
    assert main(["show", str(TINY), "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert "oracle (greedy geodesic descent, 128 starts, 20 steps per edge):" in out
    assert "  start->R10: 1.00 in " in out and "only a refinement can succeed: no" in out
    assert "note:" not in out
    short = tmp_path / "short.toml"
    short.write_text(TINY.read_text().replace("edge_horizon = 20", "edge_horizon = 5"))
    assert main(["show", str(short), "--out", str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out
    assert "  start->R10: 0.00" in out and "only a refinement can succeed: yes" in out
    assert "note: the oracle completes start->R10 from at most 5% of the start states" in out
    assert main(["show", "panda_wall", "--out", str(tmp_path / "arm")]) == 0
    assert "oracle" not in capsys.readouterr().out      # no map of the arm's free space


def test_a_reader_that_stops_early_gets_no_traceback():
    """`autospec show --format | true`: the reader is gone before the first line is printed."""
    proc = subprocess.run(f"{sys.executable} -m autospec.cli show --format | true",
                          shell=True, capture_output=True, text=True, timeout=120)
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr


def test_bad_worker_counts_are_refused_before_any_work(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "or_refine", "--workers", "0", "--out", str(out), "--logger",
                 "none"]) == 2
    assert "--workers must be >= 1, got 0" in capsys.readouterr().err
    assert not out.exists()
    from autospec.scenario import load_scenario
    from autospec.search import Search, SearchConfig
    from autospec.trainers import PPOLearner

    scen = load_scenario("or_refine")
    with pytest.raises(ValueError, match="workers must be >= 1"):
        Search(scen.graph, scen.world(), PPOLearner(), SearchConfig(workers=0))


# -------------------------------------------------------------- bad input: exit 2, no trace
import json  # noqa: E402
import os  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

DATA = Path(__file__).parent / "data"
TINY = DATA / "tiny.toml"


def _files(root: Path) -> set[Path]:
    return {p for p in root.rglob("*")} if root.exists() else set()


@pytest.mark.parametrize("bad", sorted(p.name for p in (DATA / "bad").glob("*.toml")))
def test_a_bad_scenario_file_exits_2_and_writes_nothing(bad, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)                         # the default out folder is runs/...
    path = DATA / "bad" / bad
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"autospec run: {path}: ") and "Traceback" not in err
    assert _files(tmp_path) == set()


@pytest.mark.parametrize("make, words", [
    (lambda d: d, "is a folder, not a scenario file"),
    (lambda d: (d / "x.toml").write_bytes(b"\x00\x01\xff" * 50) and d / "x.toml",
     "not a text file"),
])
def test_a_folder_or_binary_file_given_as_the_scenario_exits_2(make, words, tmp_path, capsys):
    target = make(tmp_path)
    assert main(["run", str(target), "--out", str(tmp_path / "out")]) == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("seed", ["-1", "99999999999999999999", "two"])
def test_a_seed_outside_32_bits_is_refused_by_run(seed, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["run", str(TINY), "--seed", seed, "--out", str(tmp_path / "out")])
    assert e.value.code == 2
    assert "argument --seed" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_an_out_that_is_a_file_or_cannot_be_created_exits_2(tmp_path, capsys):
    afile = tmp_path / "taken"
    afile.write_text("mine\n")
    for out, words in ((afile, "is a file, not a folder"), (afile / "run", "is a file"),
                       (Path("/proc/autospec-test/run"), "--out /proc/autospec-test/run")):
        assert main(["run", str(TINY), "--out", str(out), "--logger", "none"]) == 2
        err = capsys.readouterr().err
        assert words in err and "Traceback" not in err
    assert afile.read_text() == "mine\n"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_out_exits_2(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert main(["run", str(TINY), "--out", str(ro / "run"), "--logger", "none"]) == 2
        assert "is not writable" in capsys.readouterr().err
    finally:
        ro.chmod(0o755)


def test_a_corrupt_run_json_on_resume_exits_2_and_is_left_alone(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "run.json").write_text('{"scenario": "tiny", "se')
    assert main(["run", str(TINY), "--out", str(out), "--resume", "--logger", "none"]) == 2
    err = capsys.readouterr().err
    assert f"{out / 'run.json'} is corrupt" in err and "Traceback" not in err
    assert (out / "run.json").read_text() == '{"scenario": "tiny", "se'
    assert _files(out) == {out / "run.json"}


def test_too_many_workers_are_capped_at_the_cpu_count_with_a_warning(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "run.json").write_text("{}")                   # refused afterwards: no training
    assert main(["run", str(TINY), "--out", str(out), "--workers", "1000"]) == 2
    err = capsys.readouterr().err
    assert f"warning: 1000 workers on {len(os.sched_getaffinity(0))} CPUs" in err
    assert "already holds a run" in err and _files(out) == {out / "run.json"}


@pytest.mark.parametrize("content", ["{not json", "[1, 2]", '{"scenario": "x"}', None])
def test_plot_of_a_missing_or_corrupt_result_exits_2(content, tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    if content is not None:
        (run / "result.json").write_text(content)
    assert main(["plot", str(run), "--out", str(tmp_path / "plots")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("autospec plot: ") and str(run) in err and "Traceback" not in err
    assert not (tmp_path / "plots").exists()


def test_show_format_prints_the_reference_that_docs_holds(capsys):
    assert main(["show", "--format"]) == 0
    out = capsys.readouterr().out
    assert out == (Path(__file__).parent.parent / "docs" / "scenario.md").read_text()
    for table in ("[env]", "[regions]", "[spec]", "[search]", "[search.refinement]", "[train]",
                  "[reward]"):
        assert f"## {table}\n" in out


@pytest.mark.slow
def test_ctrl_c_during_run_exits_130_and_resume_finishes_with_files_only_under_out(
        tmp_path, monkeypatch):
    """A real run in a subprocess, interrupted by SIGINT once it has started; ``--resume``
    (in this process) finishes it and writes nothing outside ``--out``."""
    work = tmp_path / "cwd"
    work.mkdir()
    out = tmp_path / "out"
    # a budget of some seconds, so that the run is still training when the signal comes
    scenario = tmp_path / "tiny.toml"
    scenario.write_text(TINY.read_text().replace("edge_budget = 4096", "edge_budget = 49152"))
    cmd = [sys.executable, "-m", "autospec.cli", "run", str(scenario), "--out", str(out)]
    # as a foreground run on a terminal: a test worker may ignore SIGINT, and a child that
    # starts with SIGINT ignored keeps ignoring it (Python installs no handler then)
    proc = subprocess.Popen(cmd, cwd=work, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while not (out / "run.json").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "state is saved" in err and "--resume" in err and "Traceback" not in err
    monkeypatch.chdir(work)
    assert main(["run", str(scenario), "--out", str(out), "--resume"]) == 0
    assert json.loads((out / "result.json").read_text())["scenario"] == "tiny"
    assert _files(work) == set()                        # nothing beside --out
    assert any(p.suffix == ".csv" for p in _files(out / "logs"))


def test_sweep_refuses_a_folder_scenario_and_a_file_out_with_exit_2(tmp_path, capsys):
    assert main(["sweep", str(tmp_path), "--out", str(tmp_path / "sw")]) == 2
    assert "is a folder, not a scenario file" in capsys.readouterr().err
    afile = tmp_path / "f"
    afile.write_text("x")
    assert main(["sweep", str(TINY), "--out", str(afile)]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    assert not (tmp_path / "sw").exists() and afile.read_text() == "x"
