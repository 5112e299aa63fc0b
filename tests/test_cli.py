"""The `autospec` command line: help, scenario errors, `show`."""

import pytest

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
    assert (tmp_path / "graph.png").stat().st_size > 5_000
    assert (tmp_path / "layout.png").stat().st_size > 5_000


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
