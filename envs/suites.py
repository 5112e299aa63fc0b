"""DiRL's rooms benchmark specifications (Jothimurugan et al., NeurIPS 2021) as data.

Rooms are indexed ``(row, column)`` from the start room ``(0, 0)``; rooms are 8x8 units with
walls 2 thick, so room ``(r, c)`` repeats every 10 units. ``Rrc`` is the 2x2 centre square of
room ``(r, c)``::

    Rrc = Box([10r + 3, 10c + 3], [10r + 5, 10c + 5]) over state dims (0, 1)

(x, dim 0, is the row coordinate; y, dim 1, the column coordinate). The start region is
``R00``. ``!Rrc`` means "stay out of the centre of room (r, c)" — what DiRL meant; its own
avoid predicate was mis-parenthesised and vacuous.

The specifications are kept as text (the language of :mod:`autospec.specs.text`) and parsed
over :func:`room_centre_regions`. The 16-rooms specifications each extend the previous one
(``spec_{i+1} = spec_i; extra_i``) and are written out in full. Which doors are open belongs
to the layouts, not here.

>>> spec, regions = load_suite("9rooms", 4)
>>> str(spec)
'achieve R20 ensuring !R10'
"""

from __future__ import annotations

from dataclasses import dataclass

from autospec.specs import Box, Named, SpecError
from autospec.specs.spec import Spec
from autospec.specs.text import parse

__all__ = ["room_centre_regions", "NINE_ROOMS_SPECS", "SIXTEEN_ROOMS_SPECS", "Suite",
           "SUITES", "get_suite", "load_suite"]

ROOM_PERIOD = 10.0
"""Distance between the origins of neighbouring rooms (an 8-unit room plus a 2-unit wall)."""


def _room_centre_box(row: int, col: int) -> Box:
    """The 2x2 centre square of room ``(row, col)`` over state dims ``(0, 1)``."""
    x0, y0 = ROOM_PERIOD * row, ROOM_PERIOD * col
    return Box((x0 + 3.0, y0 + 3.0), (x0 + 5.0, y0 + 5.0), (0, 1))


def room_centre_regions(rows: int, cols: int) -> dict[str, Named]:
    """The centre regions ``R{r}{c}`` of a ``rows x cols`` grid of rooms, in row-major order.

    :param rows: number of room rows, 1..10 (names use one digit per index).
    :param cols: number of room columns, 1..10.
    :returns: ``{"R00": Named("R00", Box(...)), ...}``.
    :raises SpecError: for a grid size outside 1..10.
    """
    for what, n in (("rows", rows), ("cols", cols)):
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 10:
            raise SpecError(f"room_centre_regions: {what} must be an int in 1..10 (region names "
                            f"'Rrc' use one digit per index), got {n!r}")
    return {f"R{r}{c}": Named(f"R{r}{c}", _room_centre_box(r, c))
            for r in range(rows) for c in range(cols)}


NINE_ROOMS_SPECS: tuple[str, ...] = (
    "achieve R20; achieve R00",
    "achieve R02 or achieve R20",
    "(achieve R02 or achieve R20); achieve R22",
    "achieve R20 ensuring !R10",
    "((achieve R20 ensuring !R10) or achieve R02); achieve R22",
)
"""DiRL's five 9-rooms (3x3) specifications, 1-based in the papers (index 0 here is spec 1)."""

SIXTEEN_ROOMS_SPECS: tuple[str, ...] = (
    "(achieve R20 ensuring !R10) or achieve R02",
    "((achieve R20 ensuring !R10) or achieve R02); achieve R22",
    ("((achieve R20 ensuring !R10) or achieve R02); achieve R22"
     "; ((achieve R21 or achieve R32); achieve R31)"),
    ("((achieve R20 ensuring !R10) or achieve R02); achieve R22"
     "; ((achieve R21 or achieve R32); achieve R31)"
     "; ((achieve R11 or achieve R33); (achieve R13 ensuring !R23))"),
    ("((achieve R20 ensuring !R10) or achieve R02); achieve R22"
     "; ((achieve R21 or achieve R32); achieve R31)"
     "; ((achieve R11 or achieve R33); (achieve R13 ensuring !R23))"
     "; ((achieve R11 or achieve R03); achieve R01)"),
)
"""DiRL's five 16-rooms (4x4) specifications; each is the previous one followed by '; ...'.

They compile to 2, 4, 8, 12, 16 edges and 3, 4, 7, 10, 13 vertices (checked by the graph
compiler's tests).
"""


@dataclass(frozen=True)
class Suite:
    """One benchmark suite: a grid of rooms and its specification texts."""

    name: str
    """Canonical name, e.g. ``"9rooms"``."""
    rows: int
    """Room rows of the grid."""
    cols: int
    """Room columns of the grid."""
    specs: tuple[str, ...]
    """The specification texts; ``specs[i - 1]`` is specification ``i``."""
    edge_horizon: int
    """DiRL's step budget per abstract-graph edge."""
    task_horizon: int
    """DiRL's step budget for the whole task."""

    def regions(self) -> dict[str, Named]:
        """The centre regions of this suite's grid."""
        return room_centre_regions(self.rows, self.cols)

    def load(self, index: int) -> tuple[Spec, dict[str, Named]]:
        """Specification ``index`` (1-based) parsed over :meth:`regions`, and those regions."""
        if isinstance(index, bool) or not isinstance(index, int):
            raise SpecError(f"suite {self.name!r}: the specification index must be an int, got "
                            f"{index!r}")
        if not 1 <= index <= len(self.specs):
            raise SpecError(f"suite {self.name!r} has specifications 1..{len(self.specs)} "
                            f"(1-based), got {index}")
        regions = self.regions()
        spec = parse(self.specs[index - 1], regions, source=f"{self.name}[{index}]")
        return spec, regions


SUITES: dict[str, Suite] = {
    "9rooms": Suite("9rooms", 3, 3, NINE_ROOMS_SPECS, edge_horizon=20, task_horizon=150),
    "16rooms": Suite("16rooms", 4, 4, SIXTEEN_ROOMS_SPECS, edge_horizon=20, task_horizon=180),
}
"""The suites by canonical name."""


def get_suite(name: str) -> Suite:
    """The suite called ``name`` (``"9rooms"`` or ``"16rooms"``; case, ``-`` and ``_`` ignored).

    :raises SpecError: for an unknown name, listing the known ones.
    """
    key = name.lower().replace("-", "").replace("_", "") if isinstance(name, str) else None
    if key not in SUITES:
        raise SpecError(f"unknown suite {name!r}; known suites: {', '.join(SUITES)}")
    return SUITES[key]


def load_suite(name: str, index: int) -> tuple[Spec, dict[str, Named]]:
    """DiRL's specification ``index`` (1-based) of suite ``name``, and the regions it uses.

    :param name: ``"9rooms"`` or ``"16rooms"``.
    :param index: 1..5.
    :returns: ``(spec, regions)`` where ``regions`` are all centre regions of the suite's grid.
    :raises SpecError: for an unknown suite or an index out of range.
    """
    return get_suite(name).load(index)
