"""DiRL's rooms benchmark specifications: regions, texts, parsing and loading."""

from __future__ import annotations

import re
from itertools import pairwise

import pytest
import torch

from autospec.envs.suites import (NINE_ROOMS_SPECS, SIXTEEN_ROOMS_SPECS, SUITES, Suite,
                                  get_suite, load_suite, room_centre_regions)
from autospec.specs.errors import SpecError
from autospec.specs.regions import Box, Named
from autospec.specs.spec import Choose, Seq, alw, choose, ev, seq
from autospec.specs.text import parse, regions_of, to_text

ALL = [(name, i) for name, suite in SUITES.items() for i in range(1, len(suite.specs) + 1)]


def test_room_centre_regions() -> None:
    regions = room_centre_regions(3, 4)
    assert list(regions) == [f"R{r}{c}" for r in range(3) for c in range(4)]
    for name, region in regions.items():
        assert isinstance(region, Named) and region.name == name
    assert regions["R12"].region == Box((13.0, 23.0), (15.0, 25.0), (0, 1))
    assert regions["R00"].region == Box((3.0, 3.0), (5.0, 5.0), (0, 1))
    assert len(room_centre_regions(10, 10)) == 100
    # x (dim 0) is the row coordinate, y (dim 1) the column coordinate.
    pts = torch.tensor([[14.0, 24.0], [24.0, 14.0], [4.0, 4.0], [2.9, 4.0]])
    assert regions["R12"].contains(pts).tolist() == [True, False, False, False]
    assert regions["R00"].contains(pts).tolist() == [False, False, True, False]


@pytest.mark.parametrize("rows, cols", [(0, 3), (3, 11), (-1, 1), (2.0, 2), (True, 2)])
def test_room_centre_regions_rejects_bad_grids(rows: object, cols: object) -> None:
    with pytest.raises(SpecError, match="must be an int in 1..10"):
        room_centre_regions(rows, cols)  # type: ignore[arg-type]


def test_suite_data() -> None:
    assert len(NINE_ROOMS_SPECS) == 5 and len(SIXTEEN_ROOMS_SPECS) == 5
    nine, sixteen = SUITES["9rooms"], SUITES["16rooms"]
    assert (nine.rows, nine.cols, nine.task_horizon, nine.edge_horizon) == (3, 3, 150, 20)
    assert (sixteen.rows, sixteen.cols, sixteen.task_horizon) == (4, 4, 180)
    assert nine.specs is NINE_ROOMS_SPECS and sixteen.specs is SIXTEEN_ROOMS_SPECS


@pytest.mark.parametrize("name, index", ALL)
def test_every_spec_parses_and_round_trips(name: str, index: int) -> None:
    suite = SUITES[name]
    spec, regions = load_suite(name, index)
    assert spec == parse(suite.specs[index - 1], suite.regions())
    text = to_text(spec)
    assert parse(text, regions) == spec
    assert parse(text, regions_of(spec)) == spec
    assert str(spec) == text


@pytest.mark.parametrize("name, index", ALL)
def test_specs_use_only_regions_of_their_grid(name: str, index: int) -> None:
    suite = SUITES[name]
    spec, regions = load_suite(name, index)
    assert regions == room_centre_regions(suite.rows, suite.cols)
    used = regions_of(spec)
    assert used and set(used) <= set(regions)
    for key, region in used.items():
        assert region is regions[key] or region == regions[key]
    # Region names in the text are exactly R<row><col> within the grid.
    for r, c in re.findall(r"\bR(\d)(\d)\b", suite.specs[index - 1]):
        assert int(r) < suite.rows and int(c) < suite.cols


def test_nine_rooms_specs_mean_what_dirl_wrote() -> None:
    R = room_centre_regions(3, 3)
    expected = [
        seq(ev(R["R20"]), ev(R["R00"])),
        choose(ev(R["R02"]), ev(R["R20"])),
        seq(choose(ev(R["R02"]), ev(R["R20"])), ev(R["R22"])),
        alw(ev(R["R20"]), ~R["R10"]),
        seq(choose(alw(ev(R["R20"]), ~R["R10"]), ev(R["R02"])), ev(R["R22"])),
    ]
    assert [load_suite("9rooms", i)[0] for i in range(1, 6)] == expected


def test_avoid_centre_is_not_vacuous() -> None:
    spec, _ = load_suite("9rooms", 4)
    constraint = spec.constraint  # type: ignore[attr-defined]
    inside_r10, elsewhere = torch.tensor([[14.0, 4.0]]), torch.tensor([[4.0, 4.0]])
    assert not constraint.contains(inside_r10).item()
    assert constraint.contains(elsewhere).item()


def test_sixteen_rooms_specs_extend_each_other() -> None:
    R = room_centre_regions(4, 4)
    specs = [load_suite("16rooms", i)[0] for i in range(1, 6)]
    assert specs[0] == choose(alw(ev(R["R20"]), ~R["R10"]), ev(R["R02"]))
    extras = [
        ev(R["R22"]),
        seq(choose(ev(R["R21"]), ev(R["R32"])), ev(R["R31"])),
        seq(choose(ev(R["R11"]), ev(R["R33"])), alw(ev(R["R13"]), ~R["R23"])),
        seq(choose(ev(R["R11"]), ev(R["R03"])), ev(R["R01"])),
    ]
    for (before, after), extra in zip(pairwise(specs), extras, strict=True):
        assert after == Seq(before, extra)
    for before, after in pairwise(SIXTEEN_ROOMS_SPECS[1:]):
        assert after.startswith(before + "; ")
    assert isinstance(specs[0], Choose)


@pytest.mark.parametrize("alias", ["9rooms", "9-rooms", "9_Rooms", "9ROOMS"])
def test_suite_name_aliases(alias: str) -> None:
    assert get_suite(alias) is SUITES["9rooms"]


@pytest.mark.parametrize("name", ["100rooms", "", "rooms", None])
def test_unknown_suite(name: object) -> None:
    with pytest.raises(SpecError, match=r"unknown suite .*known suites: 9rooms, 16rooms"):
        load_suite(name, 1)  # type: ignore[arg-type]


@pytest.mark.parametrize("index", [0, 6, -1])
def test_index_out_of_range(index: int) -> None:
    with pytest.raises(SpecError, match=r"has specifications 1\.\.5 \(1-based\), got"):
        load_suite("16rooms", index)


@pytest.mark.parametrize("index", ["1", 1.0, True])
def test_index_must_be_an_int(index: object) -> None:
    with pytest.raises(SpecError, match="index must be an int"):
        load_suite("9rooms", index)  # type: ignore[arg-type]


def test_parse_errors_name_the_suite() -> None:
    broken = Suite("broken", 2, 2, ("achieve R22",), edge_horizon=20, task_horizon=100)
    with pytest.raises(SpecError, match=r"^broken\[1\]:1:9: unknown region 'R22'") as info:
        broken.load(1)
    assert (info.value.line, info.value.column) == (1, 9)
