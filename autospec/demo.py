"""``autospec demo``: a small real AutoSpec run of the default scenario (``or_refine``)."""

from __future__ import annotations

from pathlib import Path

from autospec.plots import run_figures
from autospec.report import print_summary
from autospec.run import run_scenario
from autospec.scenario import Scenario, load_scenario


def run_demo(out: Path, scenario: Scenario | None = None) -> int:
    """Run AutoSpec on ``scenario`` (default: the default scenario, seed 0) in
    ``out``, draw the run's figures and print the summary.

    A second demo in the same folder resumes the first: learned edges are reloaded, not
    relearned.
    """
    scenario = scenario if scenario is not None else load_scenario("default")
    print(f"AutoSpec demo: {scenario.description}")
    print(f"specification: {scenario.formula}\n")
    outcome = run_scenario(scenario, seed=0, out_dir=out, refine=True, resume=True)
    figures = run_figures(outcome, scenario)
    print()
    print_summary(outcome.result, out, figures)
    return 0
