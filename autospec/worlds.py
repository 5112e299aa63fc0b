"""Build the :class:`~autospec.world.World` a scenario's ``[env]`` table describes."""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING, Any, Mapping

from autospec.envs.samplers import RegionSampler
from autospec.specs import Named, SpecError
from autospec.world import World

if TYPE_CHECKING:
    from autospec.envs.layouts import RoomsLayout
    from autospec.scenario import Scenario

__all__ = ["layout_for", "base_regions", "build_world"]

_ROOMS_KEYS = {"kind", "layout", "start", "edge_horizon", "task_horizon", "rows", "cols",
               "door_width", "blocked", "doors", "room_size", "wall", "action_noise"}
_OTHER_KEYS = {"kind", "start", "edge_horizon", "task_horizon", "backend", "seed"}
_ARM_KEYS = _OTHER_KEYS | {"wall"}
ARM_DEFAULT_REGIONS = ("START", "RED", "GREEN")
"""panda_wall regions a point3d/panda scenario may define itself (else the built-in ones)"""


def _check_keys(env: Mapping[str, Any], allowed: set[str], source: str) -> None:
    extra = sorted(set(env) - allowed)
    if extra:
        raise SpecError(f"[env]: unknown key(s) {extra} for kind {env.get('kind')!r}; known: "
                        f"{sorted(allowed)}", source=source)


@lru_cache(maxsize=32)
def _gridworld(seed: int):
    from autospec.envs.gridworld100 import generate_gridworld100

    return generate_gridworld100(seed)


def layout_for(env: Mapping[str, Any], source: str, seed: int = 0) -> "RoomsLayout | None":
    """The rooms layout of a rooms-like ``[env]`` table (None for other kinds)."""
    from autospec.envs.layouts import Door, RoomsLayout, door_key, get_layout

    kind = env.get("kind")
    if kind == "gridworld100":
        _check_keys(env, _OTHER_KEYS, source)
        return _gridworld(int(env.get("seed", seed))).layout
    if kind != "rooms":
        _check_keys(env, _ARM_KEYS if kind in ("point3d", "panda") else _OTHER_KEYS, source)
        return None
    _check_keys(env, _ROOMS_KEYS, source)
    _action_noise(env, source)                      # checked when the file is read
    try:
        if "layout" in env:
            if not isinstance(env["layout"], str):
                raise SpecError("[env].layout: expected a built-in layout name")
            base = get_layout(env["layout"])
        else:
            base = RoomsLayout(rows=env.get("rows", 3), cols=env.get("cols", 3),
                               room_size=env.get("room_size", 8.0), wall=env.get("wall", 2.0),
                               door_width=env.get("door_width", 2.0), name="custom")
        blocked = tuple(door_key(a, b) for a, b in env.get("blocked", []))
        doors = tuple(Door(door_key(*d["rooms"]), float(d.get("width", base.door_width)),
                           float(d.get("offset", 0.0))) for d in env.get("doors", []))
        if blocked or doors:
            base = RoomsLayout(rows=base.rows, cols=base.cols, room_size=base.room_size,
                               wall=base.wall, door_width=base.door_width,
                               doors=base.doors + doors, blocked=base.blocked + blocked,
                               name=base.name)
        return base
    except SpecError as e:
        raise SpecError(e.message if e.message.startswith("[env]") else f"[env]: {e.message}",
                        source=source) from None
    except (KeyError, TypeError, ValueError) as e:
        raise SpecError(f"[env]: bad layout description ({e})", source=source) from None


def base_regions(env: Mapping[str, Any], source: str, seed: int = 0) -> dict[str, Named]:
    """Regions the environment itself provides (gridworld100's blocks, panda_wall's zones)."""
    kind = env.get("kind")
    if kind == "gridworld100":
        return dict(_gridworld(int(env.get("seed", seed))).regions)
    if kind in ("point3d", "panda"):
        return {"WALL": Named("WALL", _arm_wall(env, source))}
    return {}


def arm_default_regions(env: Mapping[str, Any]) -> dict[str, Named]:
    """The built-in ``START``, ``RED``, ``GREEN`` of panda_wall (for point3d/panda scenarios
    whose ``[regions]`` table leaves them out); ``{}`` for other kinds."""
    if env.get("kind") not in ("point3d", "panda"):
        return {}
    from autospec.envs.panda import panda_wall_task

    task = panda_wall_task()
    regions = {**task.regions, "START": task.start}
    return {n: Named(n, regions[n]) for n in ARM_DEFAULT_REGIONS}


def _action_noise(env: Mapping[str, Any], source: str) -> float:
    """``[env].action_noise`` of a rooms world (default 0)."""
    noise = env.get("action_noise", 0.0)
    if isinstance(noise, bool) or not isinstance(noise, (int, float)) or not 0 <= noise < 1:
        raise SpecError(f"[env].action_noise: expected a number in [0, 1) (the std of the "
                        f"actuation noise, in action units), got {noise!r}", source=source)
    return float(noise)


def _arm_wall(env: Mapping[str, Any], source: str) -> Any:
    """``[env].wall = [[x, y, z], [x, y, z]]`` as a Box (default: the built-in WALL)."""
    from autospec.envs.panda import panda_wall_task
    from autospec.specs import Box

    _check_keys(env, _ARM_KEYS, source)
    v = env.get("wall")
    if v is None:
        return panda_wall_task().regions["WALL"]
    ok = (isinstance(v, list) and len(v) == 2 and all(
        isinstance(c, list) and len(c) == 3 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in c) for c in v))
    if not ok:
        raise SpecError(f"[env].wall: expected [[x, y, z], [x, y, z]] (lower and upper corner, "
                        f"metres), got {v!r}", source=source)
    try:
        return Box([float(x) for x in v[0]], [float(x) for x in v[1]])
    except SpecError as e:
        raise SpecError(f"[env].wall: {e.message}", source=source) from None


def build_world(scenario: "Scenario", seed: int = 0) -> World:
    """The world of ``scenario`` (gridworld100 draws its layout from ``seed``)."""
    env = scenario.env
    kind = env["kind"]
    source = scenario.source
    start_name = env.get("start", "START" if kind != "rooms" else None)
    if start_name is None or start_name not in scenario.regions:
        raise SpecError(f"[env].start: name the region where episodes begin (defined: "
                        f"{sorted(scenario.regions)})", source=source)
    regions = dict(scenario.regions)
    edge_h = int(env.get("edge_horizon", 20))
    task_h = int(env.get("task_horizon", 150))
    if kind in ("rooms", "gridworld100"):
        from autospec.envs.plotting import plot_rooms
        from autospec.envs.layouts import MAX_STEP
        from autospec.envs.rooms import RoomsEnv

        if kind == "gridworld100":
            gw = _gridworld(int(env.get("seed", seed)))
            regions = {**gw.regions, **regions}
            layout = gw.layout
        else:
            layout = layout_for(env, source)
        initial = RegionSampler(regions[start_name].region, 2)
        noise = _action_noise(env, source)

        def make_rooms(n: int) -> Any:
            return RoomsEnv(layout, n, start_sampler=initial, action_noise=noise)

        def draw(ax=None, **kw: Any) -> Any:
            return plot_rooms(layout, ax=ax, **kw)

        return World(f"{kind}:{layout.name}", make_rooms, initial, 2, edge_h, task_h,
                     tuple(regions.items()), draw, scenario.reward,
                     free_boxes=layout.free_boxes(), max_step=MAX_STEP)
    if kind in ("point3d", "panda"):
        from autospec.envs.panda import make_panda_wall_env

        backend = "pybullet" if kind == "panda" else "point3d"
        initial = RegionSampler(regions[start_name].region, 3)

        wall = regions["WALL"].region

        def make_arm(n: int) -> Any:
            e = make_panda_wall_env(n, backend=backend, wall=wall)
            e.set_start_sampler(initial)
            return e

        def draw_arm(ax=None, **kw: Any) -> Any:
            from autospec.plots import draw_arm_world

            return draw_arm_world(ax=ax, **kw)

        return World(kind, make_arm, initial, 3, edge_h, task_h, tuple(regions.items()), draw_arm,
                     scenario.reward)
    raise SpecError(f"[env].kind: unsupported kind {kind!r}", source=source)
