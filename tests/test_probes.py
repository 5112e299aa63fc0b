"""The probe scenarios (benchmarks/probes/) and their results script."""

import tomllib

import pytest

from autospec.scenario import load_scenario
from benchmarks.probes import markdown, oracle_bound, probe_files


def test_every_probe_loads_and_sets_nothing_but_its_task():
    files = probe_files()
    assert len(files) >= 15
    for f in files:
        tables = tomllib.loads(f.read_text())
        assert set(tables) <= {"name", "description", "env", "regions", "spec"}, \
            f"{f.name} sets {sorted(set(tables) - {'name', 'description', 'env', 'regions', 'spec'})}"
        sc = load_scenario(str(f))
        assert sc.name == f.stem and sc.description


@pytest.mark.parametrize("name, bound", [("p08_ring_goal", 1.0), ("p09_point3d", None)])
def test_the_oracle_bound_of_a_probe(name, bound):
    f = next(p for p in probe_files() if p.stem == name)
    assert oracle_bound(load_scenario(str(f))) == bound


def test_the_probe_table_shows_each_variant_and_the_accepted_operators():
    rows = [{"probe": "p", "description": "d", "oracle_bound": 0.5,
             "dirl_success": [0.0, 0.5], "dirl_env_steps": [10, 20], "dirl_wall_s": [1.0, 2.0],
             "autospec_success": [1.0, 1.0], "autospec_env_steps": [30, 30],
             "autospec_wall_s": [3.0, 3.0], "autospec_accepted": ["or"]}]
    text = markdown(rows, ["dirl", "autospec"], "note")
    assert "| p | d | 0.50 | 0.250 ± 0.250 | 1.000 ± 0.000 | 15 ± 5 | 30 ± 0 | 2 ± 0 | 3 ± 0 | or |" \
        in text
    assert "autospec: mean success over the 1 probes 1.000; lowest 1.000" in text
