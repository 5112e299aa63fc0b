"""Scenario files: one TOML file describes one experiment.

.. code-block:: toml

    name = "past_refine"                  # default: the file name
    description = "achieve MID; achieve GOAL where only part of MID reaches GOAL"

    [env]
    kind = "rooms"                        # rooms | gridworld100 | point3d | panda
    layout = "nine_rooms"                 # rooms: a built-in layout ...
    # ... or a custom one: rows, cols, door_width, blocked = [[[r, c], [r, c]], ...],
    #     doors = [{ rooms = [[r, c], [r, c]], width = 1.0, offset = 0.0 }, ...]
    start = "START"                       # the region where episodes begin
    edge_horizon = 20                     # steps per edge
    task_horizon = 150                    # steps for the whole task
    # rooms: action_noise = 0.1           #   std of Gaussian actuation noise (default 0)
    # point3d / panda: wall = [[x, y, z], [x, y, z]] (the invisible wall; default built in);
    #   [regions] may redefine START, RED, GREEN (else panda_wall's built-in boxes)

    [regions]                             # NAME = one of:
    START = { centre = [0, 0] }           #   DiRL's 2x2 centre square of room (r, c)
    MID   = { rooms = [[2, 0], [2, 1]] }  #   the box covering a block of rooms
    GOAL  = { box = [[23, 23], [25, 25]] }#   a box [lo, hi]
    LAVA  = { ball = [[13, 4], 1.5] }     #   a ball [centre, radius]
    SAFE  = { expr = "!LAVA" }            #   a predicate over regions defined above
                                          #   (also: room = [r, c], polytope = {A, b}; dims = [..])
    [spec]
    formula = "achieve MID; achieve GOAL ensuring !LAVA"

    [search]                              # autospec.search.SearchConfig fields
    [train]                               # autospec.trainers.config.PPOConfig (preset = "fast")
    [reward]                              # autospec.envs.edge_task.EdgeReward of every edge:
                                          #   scale, success_bonus, violation_penalty,
                                          #   shaping = "distance" | "progress" | "geodesic",
                                          #   geodesic_cell, geodesic_clearance

Every error names the file, the key and the problem (``SpecError``).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

from autospec.envs.edge_task import SHAPINGS, EdgeReward
from autospec.search import SearchConfig
from autospec.specs import Ball, Box, Named, Polytope, Region, SpecError, parse, parse_predicate
from autospec.specs.graph import AbstractGraph, compile_graph
from autospec.specs.spec import Spec
from autospec.trainers.config import ConfigError, PPOConfig
from autospec.world import World

__all__ = ["Scenario", "load_scenario", "parse_scenario", "DEFAULT_SCENARIO", "scenario_dir",
           "find_scenario"]

ENV_KINDS = ("rooms", "gridworld100", "point3d", "panda")

DEFAULT_SCENARIO = """\
# The embedded default scenario (``autospec demo``): two branches, MID1 then GOAL or MID2
# then GOAL, and one room of reach per edge. Every original path has a zero-probability edge,
# so plain DiRL fails; OrRefine adds MID1 -> MID2' -> GOAL and AutoSpec succeeds (about a
# minute on two cores). The same task as benchmarks/scenarios/or_refine.toml.
name = "demo"
description = "(achieve MID1; achieve GOAL) or (achieve MID2; achieve GOAL), 9 rooms"

[env]
kind = "rooms"
rows = 3
cols = 3
blocked = [[[1, 0], [1, 1]], [[0, 1], [0, 2]], [[0, 2], [1, 2]], [[1, 1], [2, 1]]]
start = "START"
edge_horizon = 15
task_horizon = 60

[regions]
START = { centre = [0, 0] }
MID1 = { centre = [0, 1] }
MID2 = { centre = [1, 1] }
GOAL = { centre = [1, 2] }

[spec]
formula = "(achieve MID1; achieve GOAL) or (achieve MID2; achieve GOAL)"

[search]
edge_budget = 60000
eval_episodes = 500
final_episodes = 500

[train]
preset = "fast"
early_stop_success = 0.95
"""


@dataclass(frozen=True)
class Scenario:
    """A parsed scenario: everything needed to build a world and run the search."""

    name: str
    description: str
    source: str
    env: dict[str, Any]
    regions: dict[str, Named]
    spec: Spec
    formula: str
    search: SearchConfig
    train: PPOConfig
    seed: int = 0
    """the instance seed of generated worlds"""
    raw: dict[str, Any] = field(repr=False, default_factory=dict)
    reward: EdgeReward = EdgeReward()
    """the shaped reward of every edge task (``[reward]``)"""

    @property
    def graph(self) -> AbstractGraph:
        return compile_graph(self.spec)

    def world(self) -> World:
        """Build the world (generated worlds use :attr:`seed`)."""
        from autospec.worlds import build_world

        return build_world(self, self.seed)


def _err(source: str, key: str, msg: str) -> SpecError:
    return SpecError(f"{key}: {msg}", source=source)


def _table(d: Mapping[str, Any], key: str, source: str, required: bool = True) -> dict[str, Any]:
    if key not in d:
        if required:
            raise _err(source, f"[{key}]", "missing table")
        return {}
    v = d[key]
    if not isinstance(v, dict):
        raise _err(source, f"[{key}]", f"expected a table, got {type(v).__name__}")
    return v


def _floats(v: Any, source: str, key: str, n: int | None = None) -> list[float]:
    if not isinstance(v, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                          for x in v):
        raise _err(source, key, f"expected a list of numbers, got {v!r}")
    if n is not None and len(v) != n:
        raise _err(source, key, f"expected {n} numbers, got {len(v)}")
    return [float(x) for x in v]


def _room(v: Any, source: str, key: str) -> tuple[int, int]:
    if not (isinstance(v, list) and len(v) == 2 and all(isinstance(x, int) for x in v)):
        raise _err(source, key, f"expected a room index [row, col], got {v!r}")
    return int(v[0]), int(v[1])


def _region(name: str, d: Any, known: dict[str, Named], layout: Any, source: str) -> Region:
    key = f"[regions].{name}"
    if not isinstance(d, dict):
        raise _err(source, key, "expected an inline table such as { box = [[0, 0], [1, 1]] }")
    kinds = [k for k in ("box", "ball", "room", "centre", "rooms", "expr", "polytope") if k in d]
    extra = sorted(set(d) - {"box", "ball", "room", "centre", "rooms", "expr", "polytope", "dims"})
    if extra:
        raise _err(source, key, f"unknown key(s) {extra}")
    if len(kinds) != 1:
        raise _err(source, key, "give exactly one of box, ball, room, centre, rooms, expr, "
                                f"polytope (got {kinds or 'none'})")
    kind = kinds[0]
    dims = d.get("dims")
    if dims is not None and not (isinstance(dims, list) and all(isinstance(x, int) for x in dims)):
        raise _err(source, f"{key}.dims", f"expected a list of ints, got {dims!r}")
    try:
        if kind == "box":
            v = d["box"]
            if not (isinstance(v, list) and len(v) == 2):
                raise _err(source, f"{key}.box", "expected [[lo...], [hi...]]")
            lo = _floats(v[0], source, f"{key}.box[0]")
            return Box(lo, _floats(v[1], source, f"{key}.box[1]", len(lo)),
                       None if dims is None else tuple(dims))
        if kind == "ball":
            v = d["ball"]
            if not (isinstance(v, list) and len(v) == 2):
                raise _err(source, f"{key}.ball", "expected [[centre...], radius]")
            return Ball(_floats(v[0], source, f"{key}.ball[0]"), float(v[1]),
                        None if dims is None else tuple(dims))
        if kind == "polytope":
            v = d["polytope"]
            if not isinstance(v, dict) or set(v) != {"A", "b"}:
                raise _err(source, f"{key}.polytope", "expected { A = [[...], ...], b = [...] }")
            return Polytope(tuple(tuple(_floats(r, source, f"{key}.polytope.A")) for r in v["A"]),
                            tuple(_floats(v["b"], source, f"{key}.polytope.b")),
                            None if dims is None else tuple(dims))
        if kind == "expr":
            if not isinstance(d["expr"], str):
                raise _err(source, f"{key}.expr", "expected a string such as \"A & !B\"")
            return parse_predicate(d["expr"], known, source=f"{source}: {key}.expr")
        if layout is None:
            raise _err(source, f"{key}.{kind}", "room-based regions need a rooms layout")
        if kind == "room":
            return layout.room_box(*_room(d["room"], source, f"{key}.room"))
        if kind == "centre":
            return layout.room_centre(*_room(d["centre"], source, f"{key}.centre"))
        v = d["rooms"]
        if not (isinstance(v, list) and len(v) == 2):
            raise _err(source, f"{key}.rooms", "expected [[r0, c0], [r1, c1]]")
        (r0, c0), (r1, c1) = (_room(x, source, f"{key}.rooms") for x in v)
        a, b = layout.room_box(min(r0, r1), min(c0, c1)), layout.room_box(max(r0, r1),
                                                                           max(c0, c1))
        return Box(a.lo, b.hi)
    except SpecError as e:
        if e.source is not None:
            raise
        raise _err(source, key, e.message) from None


def parse_scenario(text: str, source: str = "<scenario>", *,
                   default_name: str = "scenario", seed: int = 0) -> Scenario:
    """Parse scenario TOML text (errors name ``source``, the key and the problem).

    ``seed`` picks the instance of generated worlds (gridworld100) unless ``[env].seed`` does.
    """
    from autospec.worlds import arm_default_regions, base_regions, layout_for

    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SpecError(f"invalid TOML: {e}", source=source) from None
    allowed = {"name", "description", "env", "regions", "spec", "search", "train", "reward"}
    extra = sorted(set(raw) - allowed)
    if extra:
        raise _err(source, "(top level)", f"unknown key(s) {extra}; known: {sorted(allowed)}")
    env = _table(raw, "env", source)
    kind = env.get("kind")
    if kind not in ENV_KINDS:
        raise _err(source, "[env].kind", f"expected one of {list(ENV_KINDS)}, got {kind!r}")
    layout = layout_for(env, source, seed)
    regions: dict[str, Named] = dict(base_regions(env, source, seed))
    for name, d in _table(raw, "regions", source, required=kind == "rooms").items():
        if name in regions:
            raise _err(source, f"[regions].{name}", "defined twice (or clashes with a region "
                                                    "the environment provides)")
        try:
            regions[name] = Named(name, _region(name, d, regions, layout, source))
        except SpecError as e:
            if e.source is not None:
                raise
            raise _err(source, f"[regions].{name}", e.message) from None
    for name, default in arm_default_regions(env).items():
        regions.setdefault(name, default)
    start = env.get("start")
    if start is not None and start not in regions:
        raise _err(source, "[env].start", f"unknown region {start!r}; defined: {sorted(regions)}")
    spec_t = _table(raw, "spec", source, required=kind != "gridworld100")
    formula = spec_t.get("formula")
    if formula is None and kind == "gridworld100":
        from autospec.envs.gridworld100 import GRIDWORLD100_FORMULA

        formula = GRIDWORLD100_FORMULA
    if not isinstance(formula, str):
        raise _err(source, "[spec].formula", "missing or not a string")
    spec = parse(formula, regions, source=f"{source}: [spec].formula")
    try:
        search = SearchConfig.from_dict(_table(raw, "search", source, required=False),
                                        path=f"{source}: [search]")
    except (TypeError, ValueError) as e:
        raise SpecError(str(e)) from None
    try:
        train = PPOConfig.from_dict(_table(raw, "train", source, required=False),
                                    path=f"{source}: [train]")
    except ConfigError as e:
        raise SpecError(str(e)) from None
    reward = _reward(_table(raw, "reward", source, required=False), source)
    name = raw.get("name", default_name)
    if not isinstance(name, str):
        raise _err(source, "name", "expected a string")
    return Scenario(name, str(raw.get("description", "")), source, env, regions, spec, formula,
                    search, train, seed, raw, reward)


def _reward(table: dict[str, Any], source: str) -> EdgeReward:
    """The ``[reward]`` table as an :class:`EdgeReward` (numbers only, known keys only)."""
    known = [f.name for f in fields(EdgeReward)]
    for key, v in table.items():
        if key not in known:
            raise _err(source, f"[reward].{key}", f"unknown key; known: {known}")
        if key == "shaping":
            if v not in SHAPINGS:
                raise _err(source, "[reward].shaping", f"expected one of {list(SHAPINGS)}, "
                                                       f"got {v!r}")
        elif isinstance(v, bool) or not isinstance(v, (int, float)):
            raise _err(source, f"[reward].{key}", f"expected a number, got {v!r}")
    try:
        return EdgeReward(**{k: v if k == "shaping" else float(v) for k, v in table.items()})
    except ValueError as e:
        raise _err(source, "[reward]", str(e)) from None


def scenario_dir() -> Path:
    """The folder of the shipped scenario files (``benchmarks/scenarios`` of a checkout)."""
    return Path(__file__).resolve().parent.parent / "benchmarks" / "scenarios"


def find_scenario(name_or_path: str) -> Path | None:
    """A scenario file by path, or by name in :func:`scenario_dir` (None for ``default``)."""
    if name_or_path in ("default", "demo"):
        return None
    p = Path(name_or_path)
    if p.exists():
        return p
    candidate = scenario_dir() / f"{name_or_path}.toml"
    if candidate.exists():
        return candidate
    known = sorted(x.stem for x in scenario_dir().glob("*.toml"))
    raise SpecError(f"no scenario file {name_or_path!r} (and no shipped scenario of that name; "
                    f"shipped: {known + ['default']})")


def generated_scenario_text(name: str) -> str | None:
    """The TOML text of the generated task ``generated:<seed>`` (:mod:`autospec.envs.tasks`);
    None for any other name."""
    from autospec.envs.tasks import generate_task, generated_seed, task_toml

    task_seed = generated_seed(name)
    return None if task_seed is None else task_toml(generate_task(task_seed))


def load_scenario(name_or_path: str, seed: int = 0) -> Scenario:
    """Load a scenario by file path, shipped name, ``generated:<seed>`` or ``default`` (the
    embedded one)."""
    text = generated_scenario_text(name_or_path)
    if text is not None:
        return parse_scenario(text, name_or_path, seed=seed)
    path = find_scenario(name_or_path)
    if path is None:
        return parse_scenario(DEFAULT_SCENARIO, "<default scenario>",
                              default_name="demo", seed=seed)
    return parse_scenario(path.read_text(), str(path), default_name=path.stem, seed=seed)
