"""Figures of runs: progress curves, graphs before/after, the world with regions and
trajectories, and comparisons of finished runs (``autospec plot``)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable

import matplotlib

matplotlib.use("Agg", force=False)
import matplotlib.pyplot as plt  # noqa: E402

from autospec.io import read_json  # noqa: E402
from autospec.result import RunResult  # noqa: E402
from autospec.specs.graph import AbstractGraph  # noqa: E402

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from autospec.outcome import RunOutcome
    from autospec.scenario import Scenario

__all__ = ["run_figures", "run_figure_set", "show_scenario", "scenario_figure_set",
           "compare_runs", "comparison_figure_set", "edge_probabilities"]


def edge_probabilities(result: dict[str, Any]) -> dict[tuple[str, str], float]:
    """``{(source, target): p}`` from result.json's edges (the last record of each key wins)."""
    return {(e["source"], e["target"]): e["success_probability"] for e in result["edges"]}


def _progress_axes(ax: Any, result: dict[str, Any], curves: dict[str, Any], label: str,
                   colour: str | None = None) -> None:
    prog = curves.get("progress", [])
    if prog:
        xs = [p["env_steps"] for p in prog]
        ys = [p["p"] for p in prog]
        ax.plot(xs, ys, "o", ms=4, alpha=0.5, color=colour)
    ax.plot([result["env_steps"]], [result["success_probability"]], "*", ms=14, color=colour,
            label=f"{label}: {result['success_probability']:.2f}")
    offset = 0
    for e in curves.get("edges", []):
        pts = [c for c in e["curve"] if c.get("success_rate") is not None]
        if pts:
            ax.plot([offset + c["env_steps"] for c in pts], [c["success_rate"] for c in pts],
                    "-", lw=0.8, alpha=0.6, color=colour)
            offset += pts[-1]["env_steps"]


def _world_panel(world: Any, scenario: "Scenario", graph: AbstractGraph | None,
                 states: Any = None, success: Any = None, title: str = "",
                 mask: Any = None) -> Any:
    original = {n: r for n, r in scenario.regions.items()}
    refined = {}
    if graph is not None:
        base = scenario.graph
        names = {v.name for v in base.vertices}
        for v in graph.vertices:
            if v.name == graph.source:
                continue
            if v.name not in names or v.region != base.vertex(v.name).region:
                refined[v.name] = v.region
        for e in graph.edges:
            try:
                old = base.edge(e.source, e.target).safety
            except Exception:
                old = None
            if old is not None and e.safety != old:
                refined[f"safe {e.source}->{e.target}"] = e.safety
    extra = {} if mask is None else {"mask": mask}
    return world.draw(regions=original, refined=refined, trajectories=states, success=success,
                      title=title, **extra)


def _save(figures: dict[str, "Figure"], out: Path) -> dict[str, Path]:
    """Write each figure to ``out/<name>.png``, close it, and return ``{name: path}``."""
    paths: dict[str, Path] = {}
    for name, fig in figures.items():
        paths[name] = out / f"{name}.png"
        fig.savefig(paths[name], dpi=110, bbox_inches="tight")
        plt.close(fig)
    return paths


def run_figures(outcome: "RunOutcome", scenario: "Scenario") -> dict[str, Path]:
    """Write the per-run figures (:func:`run_figure_set`) into the run folder; return
    ``{name: path}``."""
    return _save(run_figure_set(outcome, scenario), outcome.out_dir)


def run_figure_set(outcome: "RunOutcome", scenario: "Scenario") -> dict[str, "Figure"]:
    """The per-run figures, open: ``progress`` (edge estimates, training curves and the
    end-to-end star over env steps), ``graphs`` (original and refined graph side by side) and,
    for worlds that draw, ``layout`` (regions and up to 80 end-to-end rollouts)."""
    out = outcome.out_dir
    result = outcome.result
    curves = read_json(out / "curves.json") if (out / "curves.json").exists() else {}
    figures: dict[str, Figure] = {}

    fig, ax = plt.subplots(figsize=(6.5, 4))
    _progress_axes(ax, result, curves, "AutoSpec" if result["refine"] else "DiRL")
    ax.set_xlabel("env steps")
    ax.set_ylabel("success probability")
    ax.set_ylim(-0.03, 1.03)
    ax.set_title(f"{scenario.name}: edge estimates (dots), training curves, end-to-end (star)")
    ax.legend(loc="lower right")
    figures["progress"] = fig

    probs = edge_probabilities(result)
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.6))
    scenario.graph.draw(ax=axes[0], probabilities=probs, title="original graph")
    outcome.graph.draw(ax=axes[1], probabilities=probs, highlight=outcome.path,
                       title="refined graph (chosen path thick)")
    figures["graphs"] = fig

    world = scenario.world()
    if world.draw is not None:
        states = outcome.composed.states[:80] if outcome.composed is not None else None
        success = outcome.composed.success[:80] if outcome.composed is not None else None
        mask = outcome.composed.mask[:80] if outcome.composed is not None else None
        figures["layout"] = _world_panel(
            world, scenario, outcome.graph, states, success,
            f"{scenario.name}: success {result['success_probability']:.2f}", mask)
    return figures


def show_scenario(scenario: "Scenario", out: Path) -> Iterable[str]:
    """Draw the scenario's graph and world (no training); yield lines to print."""
    out.mkdir(parents=True, exist_ok=True)
    graph = scenario.graph
    yield f"scenario {scenario.name}: {scenario.description}"
    yield f"formula: {scenario.formula}"
    yield (f"abstract graph: {len(graph.vertices)} vertices, {len(graph.edges)} edges, "
           f"finals {list(graph.finals)}")
    yield graph.to_mermaid()
    for path in _save(scenario_figure_set(scenario), out).values():
        yield f"wrote {path}"
    if generated_seed_of(scenario) is None:
        yield from _show_oracle(scenario)
    yield from _show_generated(scenario, out)


def generated_seed_of(scenario: "Scenario") -> int | None:
    """The task seed of a generated scenario (``generated:<seed>``), else None."""
    from autospec.envs.tasks import generated_seed

    return generated_seed(scenario.source)


def _show_oracle(scenario: "Scenario") -> Iterable[str]:
    """What the oracle says of a rooms-like scenario, and which edges it cannot complete."""
    from autospec.envs.tasks import INFEASIBLE, annotation_lines

    oracle = scenario.oracle()
    if oracle is None:
        return
    yield from annotation_lines(oracle, scenario.env.edge_horizon)
    if oracle.infeasible_edges:
        yield (f"note: the oracle completes {', '.join(oracle.infeasible_edges)} from at "
               f"most {INFEASIBLE:.0%} of the start states within [env].edge_horizon = "
               f"{scenario.env.edge_horizon}; a learner is unlikely to do better unless a "
               f"refinement goes round it (a longer horizon or other regions make it feasible)")


def scenario_figure_set(scenario: "Scenario") -> dict[str, "Figure"]:
    """``graph`` (the abstract graph) and, for worlds that draw, ``layout`` (the regions)."""
    figures = {"graph": scenario.graph.draw(title=scenario.name)}
    world = scenario.world()
    if world.draw is not None:
        figures["layout"] = _world_panel(world, scenario, None, title=scenario.name)
    return figures


def _show_generated(scenario: "Scenario", out: Path) -> Iterable[str]:
    """For a generated task (``generated:<seed>``): the oracle's annotations and paths."""
    from autospec.envs.tasks import generate_task, oracle_lines

    task_seed = generated_seed_of(scenario)
    if task_seed is None:
        return
    from autospec.envs.plotting import plot_task_oracle, save_figure

    task = generate_task(task_seed)
    yield from oracle_lines(task)
    save_figure(plot_task_oracle(task), out / "oracle.png")
    yield f"wrote {out / 'oracle.png'}"


def compare_runs(dirs: list[Path], out: Path) -> list[Path]:
    """Write :func:`comparison_figure_set` of the finished runs in ``dirs`` into ``out``."""
    figures = comparison_figure_set(dirs)
    out.mkdir(parents=True, exist_ok=True)
    return list(_save(figures, out).values())


def comparison_figure_set(dirs: list[Path]) -> dict[str, "Figure"]:
    """Overlay finished runs: ``success_vs_steps`` (one colour per run) and ``success_bars``
    (end-to-end success with its 95% interval, one bar per run)."""
    runs = []
    for d in dirs:
        if not (d / "result.json").exists():
            raise FileNotFoundError(f"{d} has no result.json (is the run finished?)")
        res = RunResult.load(d / "result.json")
        cur = read_json(d / "curves.json") if (d / "curves.json").exists() else {}
        runs.append((d, res, cur))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for i, (d, res, cur) in enumerate(runs):
        variant = res.get("variant") or ("AutoSpec" if res.get("refine") else "DiRL")
        _progress_axes(ax, res, cur, f"{res['scenario']} {variant} s{res['seed']}",
                       colours[i % len(colours)])
    ax.set_xlabel("env steps")
    ax.set_ylabel("success probability")
    ax.set_ylim(-0.03, 1.03)
    ax.legend(fontsize=7, loc="lower right")
    figures = {"success_vs_steps": fig}
    fig, ax = plt.subplots(figsize=(max(4, 0.9 * len(runs) + 2), 3.5))
    labels = [f"{r['scenario']}\n{r.get('variant') or ('AutoSpec' if r.get('refine') else 'DiRL')}"
              f" s{r['seed']}" for _, r, _ in runs]
    vals = [r["success_probability"] for _, r, _ in runs]
    errs = [[v - r["success_ci95"][0] for v, (_, r, _) in zip(vals, runs)],
            [r["success_ci95"][1] - v for v, (_, r, _) in zip(vals, runs)]]
    ax.bar(range(len(runs)), vals, yerr=errs, color=[colours[i % len(colours)]
                                                    for i in range(len(runs))])
    ax.set_xticks(range(len(runs)), labels, fontsize=7)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("end-to-end success (95% CI)")
    figures["success_bars"] = fig
    return figures
