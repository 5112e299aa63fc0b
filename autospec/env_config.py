"""The scenario file's ``[env]`` table (:class:`EnvConfig`), the world it builds, and what
that world's scenarios get by default (:func:`world_defaults`).

:func:`build_world` takes the table, the named regions and the edge reward (not a whole
scenario), so this module sits below :mod:`autospec.scenario`.

A world chooses its edge learner and the settings its edges need (rooms worlds: the geodesic
reward; the PyBullet arm: few env copies): a scenario's ``[train]``, ``[reward]`` and
``[search]`` tables start from the tables' own defaults, then the world's, then the file's keys.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING, Any, ClassVar, Mapping

from autospec.envs.edge_task import EdgeReward
from autospec.envs.layouts import LAYOUTS
from autospec.envs.samplers import RegionSampler, free_part
from autospec.settings import ConfigBase, ConfigError, setting
from autospec.specs import Box, Named, SpecError
from autospec.world import World

if TYPE_CHECKING:
    from autospec.envs.layouts import RoomsLayout

__all__ = ["EnvConfig", "DoorConfig", "ENV_KINDS", "STATE_DIMS", "layout_for", "base_regions",
           "arm_default_regions", "build_world", "WorldDefaults", "world_defaults",
           "horizon_reward_scale", "horizon_discount"]

ENV_KINDS = ("rooms", "gridworld100", "point3d", "panda")
"""the world kinds ``[env].kind`` names"""
STATE_DIMS = {"rooms": 2, "gridworld100": 2, "point3d": 3, "panda": 3}
"""the dimension of each kind's state, the vector regions talk about"""
ARM_DEFAULT_REGIONS = ("START", "RED", "GREEN")
"""panda_wall regions a point3d/panda scenario may define itself (else the built-in ones)"""

_ROOMS = ("rooms",)
_ARM = ("point3d", "panda")
RoomPair = tuple[tuple[int, int], tuple[int, int]]
Corners3 = tuple[tuple[float, float, float], tuple[float, float, float]]


@dataclass(frozen=True)
class DoorConfig(ConfigBase):
    """One door of a custom rooms layout (an inline table of ``[env].doors``)."""

    rooms: RoomPair
    """the two adjacent rooms the door joins, ``[[row, col], [row, col]]``"""
    width: float | None = setting(None, gt=0)
    """the door's width (none: the layout's ``door_width``)"""
    offset: float = 0.0
    """shift of the door along its wall from the wall's middle, in state units"""


@dataclass(frozen=True)
class EnvConfig(ConfigBase):
    """The world a scenario runs in (the scenario file's ``[env]`` table).

    Keys marked with a kind belong to worlds of that kind only.
    """

    kind: str = setting(choices=ENV_KINDS)
    """the world: rooms (DiRL's rooms, a built-in or custom layout), gridworld100 (a random
    10x10 rooms maze, drawn from the run seed), point3d or panda (the panda_wall arm task:
    a point mass, or PyBullet's Panda arm)"""
    start: str | None = None
    """the region where episodes begin (required for rooms; gridworld100: its ``"Start"``;
    else ``"START"``)"""
    edge_horizon: int = setting(20, gt=0)
    """steps allowed for one edge"""
    task_horizon: int = setting(150, gt=0)
    """steps of a whole-task episode of the monolithic baseline (the composed policy runs each
    stage for its own edge's horizon instead)"""
    layout: str | None = setting(None, choices=tuple(LAYOUTS), kinds=_ROOMS)
    """a built-in layout (none: a custom ``rows`` x ``cols`` one)"""
    rows: int = setting(3, gt=0, kinds=_ROOMS)
    """custom layout: rows of rooms"""
    cols: int = setting(3, gt=0, kinds=_ROOMS)
    """custom layout: columns of rooms"""
    room_size: float = setting(8.0, gt=0, kinds=_ROOMS)
    """custom layout: side of a room (walls included), in state units"""
    wall_thickness: float = setting(2.0, gt=0, kinds=_ROOMS)
    """custom layout: thickness of the walls between rooms"""
    door_width: float = setting(2.0, gt=0, kinds=_ROOMS)
    """custom layout: width of every door"""
    blocked: tuple[RoomPair, ...] = setting((), kinds=_ROOMS)
    """doors to close, each by its two rooms: ``[[[r, c], [r, c]], ...]``"""
    doors: tuple[DoorConfig, ...] = setting((), kinds=_ROOMS)
    """doors with their own width or offset: ``[{ rooms = [[r, c], [r, c]], width = 1.0,
    offset = 0.0 }, ...]``"""
    action_noise: float = setting(0.0, ge=0, lt=1, kinds=_ROOMS)
    """std of the Gaussian actuation noise, in action units"""
    seed: int | None = setting(None, ge=0, kinds=("gridworld100",))
    """the maze instance (none: the run's seed)"""
    wall_box: Corners3 | None = setting(None, kinds=_ARM)
    """the invisible wall, ``[[x, y, z], [x, y, z]]`` (lower and upper corner, metres; none:
    panda_wall's)"""

    RENAMED: ClassVar[dict[str, str]] = {
        "wall": "wall_thickness (rooms) or wall_box (point3d, panda)"}

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.kind == "rooms" and self.start is None:
            raise ConfigError("missing: name the region where episodes begin", "start")
        custom = ("rows", "cols", "room_size", "wall_thickness", "door_width")
        if self.layout is not None:
            given = [n for n in custom if getattr(self, n) != _FIELD_DEFAULTS[n]]
            if given:
                raise ConfigError(f"a built-in layout has its own geometry; drop {given} or "
                                  f"the layout", "layout")
        if self.wall_box is not None:
            lo, hi = self.wall_box
            if not all(a <= b for a, b in zip(lo, hi)):
                raise ConfigError(f"the lower corner must not exceed the upper one, got "
                                  f"{[list(lo), list(hi)]}", "wall_box")

    @property
    def start_region(self) -> str:
        """The name of the region where episodes begin."""
        if self.start is not None:
            return self.start
        return "Start" if self.kind == "gridworld100" else "START"   # the maze's own name

    @property
    def state_dim(self) -> int:
        return STATE_DIMS[self.kind]

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], path: str | None = None,
                  base: "EnvConfig | None" = None) -> "EnvConfig":
        """As :meth:`ConfigBase.from_dict`, and keys of another kind's worlds are refused."""
        cfg = super().from_dict(d, path, base)
        by_name = {f.name: f for f in cls.__dataclass_fields__.values()}
        for key in d:
            kinds = by_name[key].metadata.get("kinds")
            if kinds and cfg.kind not in kinds:
                raise ConfigError(f"only for kind {' or '.join(kinds)} (this world is "
                                  f"{cfg.kind!r})", key, path)
        return cfg


_FIELD_DEFAULTS = {f.name: f.default for f in EnvConfig.__dataclass_fields__.values()}


@dataclass(frozen=True)
class WorldDefaults:
    """What every scenario of one world gets unless its file says otherwise."""

    learner: str = "ppo"
    """the edge learner (``[train] learner``)"""
    train: dict[str, Any] = field(default_factory=dict)
    """``[train]`` keys; each learner takes those its configuration has"""
    ppo_train: dict[str, Any] = field(default_factory=dict)
    """``[train]`` keys only the PPO learner takes (settings measured with PPO alone)"""
    reward: dict[str, Any] = field(default_factory=dict)
    """``[reward]`` keys"""
    search: dict[str, Any] = field(default_factory=dict)
    """``[search]`` keys"""

    def train_for(self, fields: set[str], learner: str) -> dict[str, Any]:
        """The ``[train]`` defaults that ``learner``, whose configuration has ``fields``,
        takes."""
        keys = {**self.train, **(self.ppo_train if learner == "ppo" else {})}
        return {k: v for k, v in keys.items() if k in fields}


PYBULLET_COPIES = 8
"""env copies of the PyBullet arm per call: what its edges train on and how many simulators
one evaluation builds at once (each takes ~0.1 s and ~90 MB to build)"""

REWARD_SCALE_HORIZON = 30
"""edges up to this many steps keep their rewards unscaled (see :func:`horizon_reward_scale`)"""


def horizon_reward_scale(edge_horizon: int) -> float:
    """The reward scale of an edge of ``edge_horizon`` steps: 1 up to
    :data:`REWARD_SCALE_HORIZON` steps, then ``(REWARD_SCALE_HORIZON / H)^2``.

    A step's distance reward grows with the distance still to go, which grows with the
    horizon like the number of steps does, so an edge's return grows like ``H^2``; the scale
    keeps the critic's targets at the size they have for a 30-step edge (one room of reach).
    """
    return float(f"{min(1.0, (REWARD_SCALE_HORIZON / edge_horizon) ** 2):.3g}")


DISCOUNT_HORIZONS = 1.5
"""the discount's effective horizon ``1 / (1 - gamma)``, in edge horizons (see
:func:`horizon_discount`)"""


def horizon_discount(edge_horizon: int) -> float:
    """The discount of an edge of ``edge_horizon`` steps in rooms-like worlds: the ``gamma``
    whose effective horizon ``1 / (1 - gamma)`` is :data:`DISCOUNT_HORIZONS` edge horizons,
    within ``[0.95, 0.99]`` (0.973 for 25 steps, 0.989 for 60, 0.99 from 67 on).

    A step that a wall refuses leaves the robot where it was, so a policy pressed against the
    wall beside a door still collects nearly the distance reward of one that goes through:
    with ``gamma = 0.99`` on a 25-step edge the two differ too little in value for PPO to
    leave the wall (the generated suite's `past` edges learned from all of their source
    region: 2 of 8 trainings learned at 0.99, 8 of 8 with this discount; ``docs/results.md``).
    """
    return round(min(0.99, max(0.95, 1.0 - 1.0 / (DISCOUNT_HORIZONS * edge_horizon))), 4)


def world_defaults(env: EnvConfig) -> WorldDefaults:
    """The defaults of the world ``env`` describes (docs/scenario.md lists them per kind).

    Every world: edges stop once a confirmed 98% of their episodes succeed (at 95% a path of
    one or two edges could end below 0.98 on 500 fresh episodes), and rewards are
    scaled by the edge horizon (:func:`horizon_reward_scale`). Rooms-like worlds shape the
    reward by the geodesic distance (the straight line points at walls), and PPO discounts by
    the edge horizon (:func:`horizon_discount`); their policies steer relative to the way to
    the target (``action_frame = "path"``). gridworld100's long maze edges: normalised
    observations, no restarts and no giving up (a first success can take 250k frames), and
    each edge starts from the policy that led to its source. The PyBullet arm: 8 env copies
    (one simulator, ~90 MB, each; evaluations run in rounds of 8 copies, see
    ``World.max_copies``), 64 evaluation episodes and 64-episode early-stop checks that stop
    at 95% (98% of 64 would allow a single failure; 256 evaluation episodes were measured and
    scored no better over seeds 0–4, ``docs/results.md``), and 512 end-to-end episodes: the
    final evaluation runs once per candidate path, in rounds of the 8 simulators (8k more arm
    steps than 64 episodes, under a minute of a 15-minute run), where 64 episodes left an
    interval 0.2 wide.
    """
    train: dict[str, Any] = {"early_stop_success": 0.98,
                             "reward_scale": horizon_reward_scale(env.edge_horizon)}
    reward: dict[str, Any] = {}
    search: dict[str, Any] = {}
    ppo: dict[str, Any] = {}
    if env.kind in ("rooms", "gridworld100"):
        reward["shaping"] = "geodesic"
        ppo["gamma"] = horizon_discount(env.edge_horizon)
        reward["action_frame"] = "path"
    if env.kind == "gridworld100":
        train.update(normalize_observations=True, restart_after=0, give_up_after=0)
        search["warm_start"] = True
    if env.kind == "panda":
        train.update(num_envs=PYBULLET_COPIES, frames_per_batch=1024, minibatch_size=256,
                     early_stop_check=64, early_stop_success=0.95)
        search.update(eval_episodes=64, final_episodes=512)
    return WorldDefaults("ppo", train, ppo, reward, search)


@lru_cache(maxsize=32)
def _gridworld(seed: int):
    from autospec.envs.gridworld100 import generate_gridworld100

    return generate_gridworld100(seed)


def free_start_region(start: Named, layout: "RoomsLayout", source: str) -> Any:
    """The free part of a rooms world's start region: a region over several rooms covers
    walls, where no episode may begin (``free_part``; a region inside one room or door is
    returned as it is). Raises :class:`SpecError` naming ``[env].start`` when no free part
    is found."""
    region = free_part(start.region, layout.free_boxes())
    if region is not start.region:
        import torch

        try:
            region.sample(1, torch.Generator().manual_seed(0), max_draws=200_000)
        except SpecError:
            raise SpecError(f"[env].start: the region {start.name!r} has no free space: it "
                            f"lies in walls or outside the grid", source=source) from None
    return region


def check_arm_start(env: EnvConfig, start: Named, source: str) -> None:
    """Refuse, naming ``[env].start``, an arm world's start region that reaches outside the
    workspace or into the wall (checked on 4,096 of its states, drawn with seed 0): the env
    would refuse such start states at its first reset."""
    import torch

    from autospec.envs.point3d import PANDA_WORKSPACE

    states = start.region.sample(4096, torch.Generator().manual_seed(0)).double()
    for what, box, bad in (("reaches outside the workspace", PANDA_WORKSPACE, False),
                           ("reaches into the wall", _arm_wall(env), True)):
        inside = box.robustness(states) >= 0                   # the closed box, as the env's
        wrong = inside if bad else ~inside
        if bool(wrong.any()):
            example = [round(x, 3) for x in states[wrong][0].tolist()]
            raise SpecError(f"[env].start: the region {start.name!r} {what} "
                            f"{[list(box.lo), list(box.hi)]}, e.g. at {example}", source=source)


def layout_for(env: EnvConfig, source: str, seed: int = 0) -> "RoomsLayout | None":
    """The rooms layout of a rooms-like world (None for other kinds)."""
    from autospec.envs.layouts import Door, RoomsLayout, door_key, get_layout

    if env.kind == "gridworld100":
        return _gridworld(env.seed if env.seed is not None else seed).layout
    if env.kind != "rooms":
        return None
    key = "[env]"
    try:
        if env.layout is not None:
            base = get_layout(env.layout)
        else:
            base = RoomsLayout(rows=env.rows, cols=env.cols, room_size=env.room_size,
                               wall=env.wall_thickness, door_width=env.door_width, name="custom")
        key = "[env].blocked"
        blocked = tuple(door_key(a, b) for a, b in env.blocked)
        key = "[env].doors"
        doors = tuple(Door(door_key(*d.rooms), d.width if d.width is not None else
                           base.door_width, d.offset) for d in env.doors)
        key = "[env]"
        if blocked or doors:
            base = RoomsLayout(rows=base.rows, cols=base.cols, room_size=base.room_size,
                               wall=base.wall, door_width=base.door_width,
                               doors=base.doors + doors, blocked=base.blocked + blocked,
                               name=base.name)
        return base
    except (SpecError, ValueError) as e:
        raise SpecError(f"{key}: bad layout ({getattr(e, 'message', e)})", source=source) \
            from None


def base_regions(env: EnvConfig, seed: int = 0) -> dict[str, Named]:
    """Regions the environment itself provides (gridworld100's blocks, panda_wall's WALL)."""
    if env.kind == "gridworld100":
        return dict(_gridworld(env.seed if env.seed is not None else seed).regions)
    if env.kind in _ARM:
        return {"WALL": Named("WALL", _arm_wall(env))}
    return {}


def arm_default_regions(env: EnvConfig) -> dict[str, Named]:
    """The built-in ``START``, ``RED``, ``GREEN`` of panda_wall (for point3d/panda scenarios
    whose ``[regions]`` table leaves them out); ``{}`` for other kinds."""
    if env.kind not in _ARM:
        return {}
    from autospec.envs.panda import panda_wall_task

    task = panda_wall_task()
    regions = {**task.regions, "START": task.start}
    return {n: Named(n, regions[n]) for n in ARM_DEFAULT_REGIONS}


def _arm_wall(env: EnvConfig) -> Box:
    """``[env].wall_box`` as a Box (default: panda_wall's WALL)."""
    if env.wall_box is None:
        from autospec.envs.panda import panda_wall_task

        return panda_wall_task().regions["WALL"]
    lo, hi = env.wall_box
    return Box(list(lo), list(hi))


def build_world(env: EnvConfig, regions: Mapping[str, Named], reward: EdgeReward = EdgeReward(),
                seed: int = 0, source: str = "<scenario>") -> World:
    """The world of an ``[env]`` table with its named ``regions`` (gridworld100 draws its
    layout from ``[env].seed``, else from ``seed``)."""
    start_name = env.start_region
    if start_name not in regions:
        raise SpecError(f"[env].start: unknown region {start_name!r}; defined: "
                        f"{sorted(regions)}", source=source)
    regions = dict(regions)
    if env.kind in ("rooms", "gridworld100"):
        from autospec.envs.layouts import MAX_STEP
        from autospec.envs.plotting import plot_rooms
        from autospec.envs.rooms import RoomsEnv

        layout = layout_for(env, source, seed)
        if env.kind == "gridworld100":
            regions = {**base_regions(env, seed), **regions}
        initial = RegionSampler(free_start_region(regions[start_name], layout, source), 2)
        noise = env.action_noise

        def make_rooms(n: int) -> Any:
            return RoomsEnv(layout, n, start_sampler=initial, action_noise=noise)

        def draw(ax=None, **kw: Any) -> Any:
            return plot_rooms(layout, ax=ax, **kw)

        return World(f"{env.kind}:{layout.name}", make_rooms, initial, 2, env.edge_horizon,
                     env.task_horizon, tuple(regions.items()), draw, reward,
                     free_boxes=layout.free_boxes(), max_step=MAX_STEP)
    from autospec.envs.panda import make_panda_wall_env
    from autospec.envs.plotting import draw_arm_world

    backend = "pybullet" if env.kind == "panda" else "point3d"
    initial = RegionSampler(regions[start_name].region, 3)
    wall = regions["WALL"].region

    def make_arm(n: int) -> Any:
        e = make_panda_wall_env(n, backend=backend, wall=wall)
        e.set_start_sampler(initial)
        return e

    return World(env.kind, make_arm, initial, 3, env.edge_horizon, env.task_horizon,
                 tuple(regions.items()), draw_arm_world, reward,
                 max_copies=PYBULLET_COPIES if env.kind == "panda" else None)
