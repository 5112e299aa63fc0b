"""Rooms layouts: the geometry of DiRL's rooms worlds as frozen dataclasses.

Geometry (DiRL, Jothimurugan et al. 2021). A layout is a ``rows x cols`` grid of square rooms of
side ``room_size`` (8) separated by walls ``wall`` (2) thick, so rooms repeat every
``period = room_size + wall`` (10) units. State dim 0 (``x``) is the *row* coordinate and dim 1
(``y``) the *column* coordinate:

* room ``(r, c)`` has interior ``x in [10r, 10r + 8]``, ``y in [10c, 10c + 8]``;
* the wall between ``(r, c)`` and ``(r + 1, c)`` is ``x in [10r + 8, 10r + 10]``; the wall between
  ``(r, c)`` and ``(r, c + 1)`` is ``y in [10c + 8, 10c + 10]``; outer walls surround the grid;
* a door is a gap in a wall: the door between ``(r, c)`` and ``(r + 1, c)`` is the rectangle
  ``x in [10r + 8, 10r + 10]``, ``y in [10c + 4 + offset - width/2, 10c + 4 + offset + width/2]``
  (and symmetrically for doors between columns). By default every adjacent pair of rooms has a
  centred door of width 2; :class:`Door` overrides width/offset of one door, ``blocked`` removes
  doors.

Free space is the *closed* union of room interiors and door rectangles; walls are the rest.

DiRL's centre region ``Rrc`` of room ``(r, c)`` is :func:`room_centre` (the 2x2 square
``[10r + 3, 10r + 5] x [10c + 3, 10c + 5]``); :func:`room_box` is the whole interior.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from autospec.specs import Box, SpecError

__all__ = [
    "LAYOUTS",
    "MAX_STEP",
    "NINE_ROOMS",
    "SIXTEEN_ROOMS",
    "SIXTEEN_ROOMS_BLOCKED",
    "Door",
    "DoorKey",
    "Room",
    "RoomsLayout",
    "door_key",
    "get_layout",
    "room_box",
    "room_centre",
]

Room = tuple[int, int]
"""A room index ``(row, column)``."""

DoorKey = tuple[Room, Room]
"""An unordered pair of adjacent rooms, stored sorted (see :func:`door_key`)."""

MAX_STEP = 1.0
"""The longest displacement of one step of the rooms dynamics (``autospec.envs.rooms``).

Layouts require ``room_size >= 2 * MAX_STEP`` so that one step can reach at most the nearest wall
in each axis: that is what makes the segment check of the dynamics local and exact.
"""


def door_key(a: Sequence[int], b: Sequence[int]) -> DoorKey:
    """The canonical (sorted) key of the door between adjacent rooms ``a`` and ``b``.

    :raises SpecError: if the rooms are not 4-neighbours.
    """
    ra = (int(a[0]), int(a[1]))
    rb = (int(b[0]), int(b[1]))
    if abs(ra[0] - rb[0]) + abs(ra[1] - rb[1]) != 1:
        raise SpecError(f"rooms {ra} and {rb} are not adjacent: a door joins two rooms that share "
                        f"a wall (they differ by one in exactly one index)")
    return (ra, rb) if ra < rb else (rb, ra)


@dataclass(frozen=True)
class Door:
    """Geometry of one door that differs from the layout default."""

    rooms: DoorKey
    """The two adjacent rooms the door joins (any order; stored sorted)."""
    width: float = 2.0
    """Width of the gap along the wall, ``0 < width <= room_size``."""
    offset: float = 0.0
    """Shift of the gap's centre from the wall's midpoint, along the wall (towards higher
    coordinates when positive); the gap must stay within the wall of the two rooms."""

    def __post_init__(self) -> None:
        try:
            a, b = self.rooms
        except (TypeError, ValueError):
            raise SpecError(f"Door.rooms must be a pair of rooms ((r, c), (r', c')), got "
                            f"{self.rooms!r}") from None
        object.__setattr__(self, "rooms", door_key(a, b))
        object.__setattr__(self, "width", float(self.width))
        object.__setattr__(self, "offset", float(self.offset))


@dataclass(frozen=True)
class RoomsLayout:
    """A grid of rooms with doors (immutable; equal layouts compare and hash equal).

    Defaults reproduce DiRL's geometry. ``doors`` and ``blocked`` are normalised to sorted tuples
    of canonical keys, so the same layout written in another order is equal.
    """

    rows: int = 3
    """Number of room rows (along state dim 0, ``x``)."""
    cols: int = 3
    """Number of room columns (along state dim 1, ``y``)."""
    room_size: float = 8.0
    """Side of each square room's interior."""
    wall: float = 2.0
    """Thickness of every wall (inner and outer)."""
    door_width: float = 2.0
    """Width of every door not listed in ``doors``; doors are centred unless overridden."""
    doors: tuple[Door, ...] = ()
    """Doors with a non-default width or offset (narrow and wide doors for experiments)."""
    blocked: tuple[DoorKey, ...] = ()
    """Adjacent room pairs that have no door (the wall between them is solid)."""
    name: str = "rooms"
    """A label for pictures, logs and results."""

    def __post_init__(self) -> None:
        for what in ("rows", "cols"):
            v = getattr(self, what)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise SpecError(f"RoomsLayout.{what} must be a positive int, got {v!r}")
        for what in ("room_size", "wall", "door_width"):
            v = float(getattr(self, what))
            if not math.isfinite(v):
                raise SpecError(f"RoomsLayout.{what} must be finite, got {v}")
            object.__setattr__(self, what, v)
        if not self.room_size >= 2 * MAX_STEP:
            raise SpecError(f"RoomsLayout.room_size must be >= {2 * MAX_STEP} (twice the longest "
                            f"step), got {self.room_size}")
        if not self.wall > 0:
            raise SpecError(f"RoomsLayout.wall must be > 0, got {self.wall}")
        if not 0 < self.door_width <= self.room_size:
            raise SpecError(f"RoomsLayout.door_width must be in (0, room_size={self.room_size}], "
                            f"got {self.door_width}")
        doors = []
        for d in self.doors:
            if isinstance(d, Mapping):
                d = Door(**d)
            if not isinstance(d, Door):
                raise SpecError(f"RoomsLayout.doors entries must be Door(...) or dicts with "
                                f"rooms/width/offset, got {d!r}")
            doors.append(d)
        seen: set[DoorKey] = set()
        for d in doors:
            self._check_pair(d.rooms, "doors")
            if d.rooms in seen:
                raise SpecError(f"RoomsLayout.doors lists the door {d.rooms} twice")
            seen.add(d.rooms)
            if not (math.isfinite(d.width) and math.isfinite(d.offset)):
                raise SpecError(f"door {d.rooms}: width and offset must be finite")
            if not 0 < d.width <= self.room_size:
                raise SpecError(f"door {d.rooms}: width must be in (0, room_size={self.room_size}]"
                                f", got {d.width}")
            if abs(d.offset) + d.width / 2 > self.room_size / 2 + 1e-12:
                raise SpecError(f"door {d.rooms}: offset {d.offset} with width {d.width} puts the "
                                f"gap outside the wall (need |offset| + width/2 <= "
                                f"{self.room_size / 2})")
        blocked: set[DoorKey] = set()
        for pair in self.blocked:
            try:
                a, b = pair
            except (TypeError, ValueError):
                raise SpecError(f"RoomsLayout.blocked entries must be pairs of rooms, got "
                                f"{pair!r}") from None
            key = door_key(a, b)
            self._check_pair(key, "blocked")
            blocked.add(key)
        both = blocked & seen
        if both:
            raise SpecError(f"doors {sorted(both)} are both blocked and given a geometry in "
                            f"RoomsLayout.doors")
        object.__setattr__(self, "doors", tuple(sorted(doors, key=lambda d: d.rooms)))
        object.__setattr__(self, "blocked", tuple(sorted(blocked)))

    def _check_room(self, r: int, c: int, where: str) -> None:
        if not (0 <= r < self.rows and 0 <= c < self.cols):
            raise SpecError(f"RoomsLayout.{where}: room {(r, c)} is outside the "
                            f"{self.rows}x{self.cols} grid")

    def _check_pair(self, key: DoorKey, where: str) -> None:
        for r, c in key:
            if not (0 <= r < self.rows and 0 <= c < self.cols):
                raise SpecError(f"RoomsLayout.{where}: room {(r, c)} of door {key} is outside the "
                                f"{self.rows}x{self.cols} grid")

    # ------------------------------------------------------------------ geometry
    @property
    def period(self) -> float:
        """Distance between the origins of neighbouring rooms, ``room_size + wall``."""
        return self.room_size + self.wall

    @property
    def extent(self) -> tuple[float, float]:
        """``(x_max, y_max)``: free space lies in ``[0, x_max] x [0, y_max]``."""
        return (self.rows * self.period - self.wall, self.cols * self.period - self.wall)

    def adjacent_pairs(self) -> Iterator[DoorKey]:
        """Every pair of adjacent rooms, row-major, the vertical neighbour before the horizontal."""
        for r in range(self.rows):
            for c in range(self.cols):
                if r + 1 < self.rows:
                    yield ((r, c), (r + 1, c))
                if c + 1 < self.cols:
                    yield ((r, c), (r, c + 1))

    def is_open(self, a: Room, b: Room) -> bool:
        """Whether adjacent rooms ``a`` and ``b`` are joined by a door."""
        key = door_key(a, b)
        self._check_pair(key, "is_open")
        return key not in set(self.blocked)

    def door(self, a: Room, b: Room) -> Door | None:
        """The geometry of the door between ``a`` and ``b`` (``None`` if blocked)."""
        key = door_key(a, b)
        self._check_pair(key, "door")
        if key in set(self.blocked):
            return None
        for d in self.doors:
            if d.rooms == key:
                return d
        return Door(key, self.door_width, 0.0)

    def open_doors(self) -> tuple[Door, ...]:
        """All doors of the layout with their resolved geometry, in :meth:`adjacent_pairs` order."""
        blocked = set(self.blocked)
        custom = {d.rooms: d for d in self.doors}
        return tuple(custom.get(k, Door(k, self.door_width, 0.0))
                     for k in self.adjacent_pairs() if k not in blocked)

    def door_gap(self, a: Room, b: Room) -> tuple[float, float] | None:
        """The closed interval the door occupies along its wall (absolute coordinate), or None.

        For a door between rows (``(r, c)``-``(r + 1, c)``) the interval is in ``y``; for a door
        between columns it is in ``x``.
        """
        d = self.door(a, b)
        if d is None:
            return None
        (r, c), (r2, _) = d.rooms
        base = self.period * (c if r2 != r else r)
        mid = base + self.room_size / 2 + d.offset
        return (mid - d.width / 2, mid + d.width / 2)

    def door_box(self, a: Room, b: Room) -> Box | None:
        """The door's rectangle (the gap across the wall's thickness) as a :class:`Box`."""
        gap = self.door_gap(a, b)
        if gap is None:
            return None
        (r, c), (r2, _) = door_key(a, b)
        p = self.period
        if r2 != r:  # between rows: the wall is x in [p r + room, p (r + 1)]
            return Box((p * r + self.room_size, gap[0]), (p * (r + 1), gap[1]))
        return Box((gap[0], p * c + self.room_size), (gap[1], p * (c + 1)))

    def room_box(self, r: int, c: int) -> Box:
        """The whole interior of room ``(r, c)``."""
        self._check_room(r, c, "room_box")
        return room_box(r, c, room_size=self.room_size, wall=self.wall)

    def room_centre(self, r: int, c: int) -> Box:
        """The 2x2 centre square of room ``(r, c)`` (DiRL's ``Rrc``)."""
        self._check_room(r, c, "room_centre")
        return room_centre(r, c, room_size=self.room_size, wall=self.wall)

    def free_boxes(self) -> tuple[Box, ...]:
        """The rectangles whose closed union is free space: every room, then every door."""
        rooms = tuple(self.room_box(r, c) for r in range(self.rows) for c in range(self.cols))
        doors = tuple(self.door_box(*d.rooms) for d in self.open_doors())
        return rooms + tuple(d for d in doors if d is not None)

    # ------------------------------------------------------------------ edits
    def with_blocked(self, *pairs: tuple[Room, Room]) -> RoomsLayout:
        """A copy with the doors between the given room pairs removed."""
        keys = {door_key(a, b) for a, b in pairs}
        doors = tuple(d for d in self.doors if d.rooms not in keys)
        return dataclasses.replace(self, doors=doors, blocked=tuple(set(self.blocked) | keys))

    def with_door(self, a: Room, b: Room, *, width: float | None = None,
                  offset: float = 0.0) -> RoomsLayout:
        """A copy with the door between ``a`` and ``b`` opened and given this geometry."""
        key = door_key(a, b)
        door = Door(key, self.door_width if width is None else width, offset)
        doors = tuple(d for d in self.doors if d.rooms != key) + (door,)
        blocked = tuple(k for k in self.blocked if k != key)
        return dataclasses.replace(self, doors=doors, blocked=blocked)

    def renamed(self, name: str) -> RoomsLayout:
        """A copy with another name."""
        return dataclasses.replace(self, name=name)

    def to_dict(self) -> dict[str, Any]:
        """A JSON/TOML-ready dict; ``RoomsLayout.from_dict`` inverts it."""
        return {"rows": self.rows, "cols": self.cols, "room_size": self.room_size,
                "wall": self.wall, "door_width": self.door_width, "name": self.name,
                "doors": [{"rooms": [list(a), list(b)], "width": d.width, "offset": d.offset}
                          for d in self.doors for a, b in [d.rooms]],
                "blocked": [[list(a), list(b)] for a, b in self.blocked]}

    @staticmethod
    def from_dict(d: dict[str, Any]) -> RoomsLayout:
        """Inverse of :meth:`to_dict` (unknown keys raise :class:`SpecError`)."""
        known = {f.name for f in dataclasses.fields(RoomsLayout)}
        extra = set(d) - known
        if extra:
            raise SpecError(f"RoomsLayout: unknown key(s) {sorted(extra)} (known: {sorted(known)})")
        kw = dict(d)
        kw["doors"] = tuple(Door(tuple(tuple(r) for r in x["rooms"]), x.get("width", 2.0),
                                 x.get("offset", 0.0)) for x in d.get("doors", ()))
        kw["blocked"] = tuple(tuple(tuple(r) for r in p) for p in d.get("blocked", ()))
        return RoomsLayout(**kw)


# ---------------------------------------------------------------------- region helpers
def room_box(r: int, c: int, *, room_size: float = 8.0, wall: float = 2.0) -> Box:
    """Room ``(r, c)``'s interior ``[p r, p r + room] x [p c, p c + room]``, ``p = room + wall``.

    With the default geometry: ``Box([10r, 10c], [10r + 8, 10c + 8])``.
    """
    p = room_size + wall
    return Box((p * r, p * c), (p * r + room_size, p * c + room_size))


def room_centre(r: int, c: int, *, room_size: float = 8.0, wall: float = 2.0,
                half_width: float = 1.0) -> Box:
    """DiRL's region ``Rrc``: the square of half-width ``half_width`` centred in room ``(r, c)``.

    With the default geometry: ``Box([10r + 3, 10c + 3], [10r + 5, 10c + 5])``.
    """
    p = room_size + wall
    cx, cy = p * r + room_size / 2, p * c + room_size / 2
    return Box((cx - half_width, cy - half_width), (cx + half_width, cy + half_width))


def _pairs(items: Iterable[tuple[Room, Room]]) -> tuple[DoorKey, ...]:
    return tuple(door_key(a, b) for a, b in items)


# ---------------------------------------------------------------------- built-in layouts
NINE_ROOMS = RoomsLayout(
    rows=3, cols=3, name="nine_rooms",
    blocked=_pairs([((0, 1), (1, 1)), ((0, 2), (1, 2)), ((1, 1), (2, 1))]))
"""DiRL's 9-rooms: 3x3, doors blocked between (0,1)-(1,1), (0,2)-(1,2), (1,1)-(2,1)."""

SIXTEEN_ROOMS = RoomsLayout(rows=4, cols=4, name="sixteen_rooms")
"""DiRL's 16-rooms with every door open."""

SIXTEEN_ROOMS_BLOCKED = RoomsLayout(
    rows=4, cols=4, name="sixteen_rooms_blocked",
    blocked=_pairs([((0, 1), (1, 1)), ((0, 2), (1, 2)), ((1, 3), (2, 3)), ((2, 2), (3, 2))]))
"""DiRL's 16-rooms with four doors blocked: (0,1)-(1,1), (0,2)-(1,2), (1,3)-(2,3), (2,2)-(3,2)."""

LAYOUTS: dict[str, RoomsLayout] = {
    NINE_ROOMS.name: NINE_ROOMS,
    SIXTEEN_ROOMS.name: SIXTEEN_ROOMS,
    SIXTEEN_ROOMS_BLOCKED.name: SIXTEEN_ROOMS_BLOCKED,
}
"""The built-in layouts by name (what a scenario file names)."""


def get_layout(name: str) -> RoomsLayout:
    """A built-in layout by name; :class:`SpecError` lists the known names otherwise."""
    try:
        return LAYOUTS[name]
    except KeyError:
        raise SpecError(f"unknown rooms layout {name!r}; known: {sorted(LAYOUTS)}") from None
