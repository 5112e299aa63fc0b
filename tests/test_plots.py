"""The figures of `autospec.plots`: what each picture must hold, read off the open Figure."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.collections import LineCollection
from matplotlib.colors import to_rgba
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.image import imread
from matplotlib.patches import FancyArrowPatch
from test_search import tiny

from autospec.envs.plotting import draw_arm_world
from autospec.plots import (comparison_figure_set, compare_runs,
                            edge_probabilities, run_figure_set, run_figures,
                            scenario_figure_set)
from autospec.run import run_scenario
from autospec.scenario import load_scenario
from autospec.specs import Box


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two real DiRL runs of the tiny 2x2-rooms world: one learned edge (``achieve B``), and
    one whose only target is walled in (``achieve A``: evaluated once, never trained)."""
    root = tmp_path_factory.mktemp("runs")
    done = {}
    for name, formula in (("learned", "achieve B"), ("walled", "achieve A")):
        scenario = tiny(formula)
        outcome = run_scenario(scenario, seed=0, out_dir=root / name, log=lambda s: None)
        done[name] = (outcome, scenario)
    yield done
    plt.close("all")


def _arrows(ax) -> list[FancyArrowPatch]:
    return [p for p in ax.patches if isinstance(p, FancyArrowPatch)]


def test_the_progress_figure_puts_the_end_to_end_star_at_the_runs_env_steps(runs):
    outcome, scenario = runs["learned"]
    fig = run_figure_set(outcome, scenario)["progress"]
    (ax,) = fig.axes
    assert ax.get_xlabel() == "env steps" and ax.get_ylabel() == "success probability"
    assert ax.get_title().startswith("tiny: ")
    result = outcome.result
    stars = [line for line in ax.get_lines() if line.get_marker() == "*"]
    assert len(stars) == 1
    assert list(stars[0].get_xdata()) == [result["env_steps"]]
    assert list(stars[0].get_ydata()) == [result["success_probability"]]
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend == [f"DiRL: {result['success_probability']:.2f}"]
    # one dot per learned edge, and the edge's training curve
    dots = [line for line in ax.get_lines() if line.get_marker() == "o"]
    assert len(dots) == 1 and len(dots[0].get_xdata()) == len(result["edges"])
    curves = [line for line in ax.get_lines() if line.get_linestyle() == "-"]
    assert len(curves) == 1 and len(curves[0].get_xdata()) >= 1


def test_the_graphs_figure_shows_both_graphs_and_thickens_the_chosen_path(runs):
    outcome, scenario = runs["learned"]
    fig = run_figure_set(outcome, scenario)["graphs"]
    original, refined = fig.axes
    assert original.get_title() == "original graph"
    assert refined.get_title() == "refined graph (chosen path thick)"
    assert len(_arrows(original)) == len(scenario.graph.edges)
    arrows = _arrows(refined)
    assert len(arrows) == len(outcome.graph.edges)
    thick = [a for a in arrows if a.get_linewidth() == 3.0]
    assert len(thick) == len(outcome.path) - 1
    p = edge_probabilities(outcome.result)[("start", "B")]
    assert f"{p:.2f}" in [t.get_text() for t in refined.texts]
    assert {"start", "B"} <= {t.get_text() for t in refined.texts}


def test_the_layout_figure_draws_up_to_80_rollouts_coloured_by_success(runs):
    outcome, scenario = runs["learned"]
    fig = run_figure_set(outcome, scenario)["layout"]
    (ax,) = fig.axes
    assert ax.get_title() == f"tiny: success {outcome.result['success_probability']:.2f}"
    rollouts = [c for c in ax.collections if isinstance(c, LineCollection) and c.get_zorder() == 3]
    assert len(rollouts) == 1
    segments = rollouts[0].get_segments()
    shown = min(80, len(outcome.composed.states))
    assert len(segments) == shown
    green = np.isclose(rollouts[0].get_colors()[:, :3], to_rgba("tab:green")[:3]).all(axis=1)
    assert green.sum() == int(outcome.composed.success[:shown].sum())
    assert {"S", "B"} <= {t.get_text() for t in ax.texts}


def test_run_figures_writes_one_picture_per_figure_into_the_run_folder(runs):
    outcome, scenario = runs["learned"]
    paths = run_figures(outcome, scenario)
    assert set(paths) == {"progress", "graphs", "layout"}
    for name, path in paths.items():
        assert path == outcome.out_dir / f"{name}.png"
        height, width, _ = imread(path).shape
        assert height > 100 and width > 100


def test_a_run_without_a_path_still_gets_a_progress_star_at_zero(runs):
    outcome, scenario = runs["walled"]
    assert outcome.path is None
    figs = run_figure_set(outcome, scenario)
    (star,) = [line for line in figs["progress"].axes[0].get_lines() if line.get_marker() == "*"]
    assert list(star.get_ydata()) == [0.0]
    # no rollouts to draw, and no path to thicken
    layout_ax = figs["layout"].axes[0]
    assert not [c for c in layout_ax.collections
                if isinstance(c, LineCollection) and c.get_zorder() == 3]
    assert all(a.get_linewidth() != 3.0 for a in _arrows(figs["graphs"].axes[1]))


def test_the_comparison_draws_one_curve_set_and_one_bar_per_run(runs):
    dirs = [runs["learned"][0].out_dir, runs["walled"][0].out_dir]
    figs = comparison_figure_set(dirs)
    assert set(figs) == {"success_vs_steps", "success_bars"}
    (ax,) = figs["success_vs_steps"].axes
    stars = [line for line in ax.get_lines() if line.get_marker() == "*"]
    assert [line.get_ydata()[0] for line in stars] == \
        [runs[k][0].result["success_probability"] for k in ("learned", "walled")]
    assert stars[0].get_color() != stars[1].get_color()
    (bars_ax,) = figs["success_bars"].axes
    heights = [b.get_height() for b in bars_ax.patches]
    assert heights == [runs[k][0].result["success_probability"] for k in ("learned", "walled")]
    assert [t.get_text() for t in bars_ax.get_xticklabels()] == ["tiny\nDiRL s0"] * 2
    assert bars_ax.get_ylabel() == "end-to-end success (95% CI)"


def test_compare_runs_writes_both_pictures(runs, tmp_path):
    dirs = [runs["learned"][0].out_dir, runs["walled"][0].out_dir]
    paths = compare_runs(dirs, tmp_path / "plots")
    assert [p.name for p in paths] == ["success_vs_steps.png", "success_bars.png"]
    assert all(imread(p).shape[0] > 100 for p in paths)


def test_compare_runs_names_the_folder_without_a_result(tmp_path):
    (tmp_path / "unfinished").mkdir()
    with pytest.raises(FileNotFoundError, match="unfinished has no result.json"):
        compare_runs([tmp_path / "unfinished"], tmp_path / "plots")
    assert not (tmp_path / "plots").exists()


def test_show_draws_every_edge_of_the_graph_and_names_every_region():
    scenario = load_scenario("or_refine")
    figs = scenario_figure_set(scenario)
    assert set(figs) == {"graph", "layout"}
    (graph_ax,) = figs["graph"].axes
    assert graph_ax.get_title() == scenario.name
    assert len(_arrows(graph_ax)) == len(scenario.graph.edges)
    assert {v.name for v in scenario.graph.vertices} <= {t.get_text() for t in graph_ax.texts}
    (layout_ax,) = figs["layout"].axes
    assert set(scenario.regions) <= {t.get_text() for t in layout_ax.texts}
    plt.close("all")


def test_the_arm_world_picture_draws_boxes_solid_or_dashed_and_paths_by_success():
    regions = {"RED": Box([0.0, 0.0, 0.0], [0.1, 0.2, 0.05]),
               "GREEN": Box([0.2, 0.0, 0.0], [0.3, 0.1, 0.1])}
    refined = {"RED'": Box([0.0, 0.1, 0.0], [0.1, 0.2, 0.05])}
    paths = np.cumsum(np.full((3, 5, 3), 0.01), axis=1)
    fig = draw_arm_world(regions=regions, refined=refined, trajectories=paths,
                         success=[True, False, True], title="arm")
    (ax,) = fig.axes
    assert ax.name == "3d" and ax.get_title() == "arm"
    FigureCanvasAgg(fig).draw()   # 3-D collections hold their projected segments once drawn
    boxes = [c for c in ax.collections if isinstance(c, LineCollection)]
    assert [len(c.get_segments()) for c in boxes] == [12, 12, 12]   # a box has 12 edges
    styles = [c.get_linestyle()[0][1] is None for c in boxes]        # solid: no dash pattern
    assert styles == [True, True, False]
    assert {"RED", "GREEN", "RED'"} == {t.get_text() for t in ax.texts}
    lines = ax.get_lines()
    assert [line.get_color() for line in lines] == ["tab:green", "tab:red", "tab:green"]
    plt.close(fig)


def test_the_arm_world_picture_skips_regions_that_are_not_finite_3d_boxes():
    fig = draw_arm_world(regions={"FLAT": Box([0.0, 0.0], [1.0, 1.0]),
                                  "OUTSIDE": ~Box([0.0, 0.0, 0.0], [1.0, 1.0, 1.0])})
    (ax,) = fig.axes
    assert not [c for c in ax.collections if isinstance(c, LineCollection)]
    assert not ax.texts and not ax.get_lines()
    plt.close(fig)


def test_the_plots_module_leaves_no_figure_open_after_writing(runs, tmp_path):
    plt.close("all")
    outcome, scenario = runs["learned"]
    run_figures(outcome, scenario)
    compare_runs([outcome.out_dir], tmp_path / "plots")
    assert plt.get_fignums() == []
