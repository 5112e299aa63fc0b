"""Pictures of rooms worlds: walls, doors, regions (original and refined) and trajectories.

Drawn like a matrix, as in the AutoSpec paper's figures: the horizontal axis is state dim 1
(``y``, the room column) growing to the right, the vertical axis is state dim 0 (``x``, the room
row) growing *downwards*, so room ``(0, 0)`` is top-left. Every function takes an optional
``ax`` and returns the :class:`~matplotlib.figure.Figure`; without ``ax`` a new figure is made
with :class:`~matplotlib.figure.Figure` directly (no pyplot, no global state, any backend —
PNGs render through Agg). Nothing here touches the dynamics.

Regions are drawn exactly where possible: boxes and balls as patches, polytopes (and
intersections of boxes/polytopes/half-spaces) by their vertices, computed by clipping the view
rectangle with each half-plane; anything else (complements, unions of mixed kinds, regions over
one coordinate) by a filled contour of ``region.contains`` on a grid. An avoid region
``!R`` (or ``!R1 & !R2``) is drawn as ``R`` cross-hatched, unfilled.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon, Rectangle

from autospec.specs import (
    Ball,
    Complement,
    Everything,
    Intersection,
    Named,
    Nothing,
    Region,
    SpecError,
    Union,
)
from autospec.specs.regions import as_polytope

from .layouts import RoomsLayout

if TYPE_CHECKING:
    from .tasks import GeneratedTask

__all__ = ["ORIGINAL_STYLE", "REFINED_STYLE", "draw_arm_world", "draw_layout", "draw_region",
           "draw_regions", "draw_trajectories", "plot_rooms", "plot_task_oracle",
           "polygon_vertices", "save_figure"]

ORIGINAL_STYLE: dict = {"alpha": 0.35, "linewidth": 1.5, "linestyle": "-", "hatch": None,
                        "fill": True}
"""How regions of the original specification are drawn (filled, solid edge)."""

REFINED_STYLE: dict = {"alpha": 0.9, "linewidth": 2.0, "linestyle": "--", "hatch": "//",
                       "fill": False}
"""How refined regions are drawn (hatched, dashed edge, not filled)."""

_PALETTE = ("tab:green", "tab:red", "tab:blue", "tab:purple", "tab:orange", "tab:cyan",
            "tab:olive", "tab:pink", "tab:brown", "tab:gray")


def _axes(ax: Axes | None, figsize: tuple[float, float] = (6.0, 6.0)) -> tuple[Figure, Axes]:
    if ax is None:
        fig = Figure(figsize=figsize)
        return fig, fig.add_subplot()
    return ax.figure, ax


def _view(layout: RoomsLayout | None, ax: Axes) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of the drawing in state coordinates ``(x, y)``."""
    if layout is not None:
        w = layout.wall
        xmax, ymax = layout.extent
        return np.array([-w, -w]), np.array([xmax + w, ymax + w])
    (y0, y1), (x1, x0) = ax.get_xlim(), ax.get_ylim()  # vertical axis is inverted
    return np.array([min(x0, x1), min(y0, y1)]), np.array([max(x0, x1), max(y0, y1)])


def _rect(lo: Sequence[float], hi: Sequence[float], **kw) -> Rectangle:
    """A rectangle given in state coordinates ``(x, y)`` as a patch in picture coordinates."""
    return Rectangle((lo[1], lo[0]), hi[1] - lo[1], hi[0] - lo[0], **kw)


def draw_layout(layout: RoomsLayout, ax: Axes | None = None, *, wall_color: str = "0.25",
                floor_color: str = "white", door_color: str | None = None,
                label_rooms: bool = False) -> Figure:
    """Draw walls (filled), rooms and doors of ``layout``.

    :param door_color: fill doors with this colour (default: same as the floor).
    :param label_rooms: write ``(r, c)`` in each room.
    """
    fig, ax = _axes(ax)
    lo, hi = _view(layout, ax)
    ax.add_patch(_rect(lo, hi, facecolor=wall_color, edgecolor="none", zorder=0))
    for r in range(layout.rows):
        for c in range(layout.cols):
            box = layout.room_box(r, c)
            ax.add_patch(_rect(box.lo, box.hi, facecolor=floor_color, edgecolor="none", zorder=0.1))
            if label_rooms:
                cx, cy = (box.lo[0] + box.hi[0]) / 2, (box.lo[1] + box.hi[1]) / 2
                ax.text(cy, cx, f"{r},{c}", ha="center", va="center", fontsize=7, color="0.6",
                        zorder=0.2)
    for door in layout.open_doors():
        box = layout.door_box(*door.rooms)
        if box is not None:
            ax.add_patch(_rect(box.lo, box.hi, facecolor=door_color or floor_color,
                               edgecolor="none", zorder=0.1))
    ax.set_xlim(lo[1], hi[1])
    ax.set_ylim(hi[0], lo[0])  # row 0 at the top
    ax.set_aspect("equal")
    ax.set_xlabel("y (state dim 1, column)")
    ax.set_ylabel("x (state dim 0, row)")
    ax.set_title(layout.name)
    return fig


def polygon_vertices(A: np.ndarray, b: np.ndarray, lo: Sequence[float],
                     hi: Sequence[float]) -> np.ndarray:
    """Vertices ``[k, 2]`` (in order) of ``{z : A z <= b}`` clipped to the box ``[lo, hi]``.

    Sutherland-Hodgman clipping of the box by each half-plane: works for unbounded and empty
    polytopes (an empty result has shape ``[0, 2]``).
    """
    A = np.asarray(A, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(b, dtype=np.float64).reshape(-1)
    poly = [np.array([lo[0], lo[1]]), np.array([hi[0], lo[1]]), np.array([hi[0], hi[1]]),
            np.array([lo[0], hi[1]])]
    for a, bi in zip(A, b, strict=True):
        out: list[np.ndarray] = []
        n = len(poly)
        for i in range(n):
            p, q = poly[i], poly[(i + 1) % n]
            fp, fq = a @ p - bi, a @ q - bi
            if fp <= 0:
                out.append(p)
            if (fp < 0 < fq) or (fq < 0 < fp):
                t = fp / (fp - fq)
                out.append(p + t * (q - p))
        poly = out
        if not poly:
            return np.zeros((0, 2))
    return np.array(poly)


def _halfspaces(region: Region) -> tuple[np.ndarray, np.ndarray] | None:
    """``(A, b)`` over ``(x, y)`` if ``region`` is an intersection of boxes/polytopes, else None."""
    poly = as_polytope(region)
    if poly is None or any(d > 1 for d in poly.dims):
        return None
    A = np.zeros((len(poly.b), 2))
    A[:, list(poly.dims)] = poly.A_np
    return A, poly.b_np


def _complement_parts(region: Region) -> list[Region] | None:
    """``[R1, R2, ...]`` if ``region`` is ``!R1 & !R2 & ...`` (an avoid region), else None."""
    if isinstance(region, Named):
        return _complement_parts(region.region)
    if isinstance(region, Complement):
        return [region.inner]
    if isinstance(region, Intersection) and region.parts:
        out: list[Region] = []
        for p in region.parts:
            sub = _complement_parts(p)
            if sub is None:
                return None
            out += sub
        return out
    return None


def _label_at(region: Region, ax: Axes, name: str, color: str, lo: np.ndarray,
              hi: np.ndarray) -> None:
    rlo, rhi = region.bounding_box()
    centre = (lo + hi) / 2
    box_lo, box_hi = lo.copy(), hi.copy()
    for j, d in enumerate(region.dims):
        if d < 2:
            if np.isfinite(rlo[j]):
                box_lo[d] = max(box_lo[d], rlo[j])
            if np.isfinite(rhi[j]):
                box_hi[d] = min(box_hi[d], rhi[j])
    if not np.all(box_hi >= box_lo):
        return  # empty (or outside the view): nothing to label
    centre = (box_lo + box_hi) / 2
    ax.text(centre[1], centre[0], name, ha="center", va="center", fontsize=9, color=color,
            fontweight="bold", zorder=5)


def draw_region(region: Region, ax: Axes, *, color: str = "tab:blue", label: str | None = None,
                style: Mapping | None = None, layout: RoomsLayout | None = None,
                grid: int = 300) -> Figure:
    """Draw one region on ``ax`` (see the module docstring for how each kind is drawn).

    :param label: text written at the region's centre (default: its name if ``Named``).
    :param style: ``ORIGINAL_STYLE`` (default), ``REFINED_STYLE`` or a dict like them.
    :param layout: the layout being drawn (sets the view for unbounded regions).
    :param grid: resolution of the contour fallback.
    """
    st = dict(ORIGINAL_STYLE if style is None else style)
    if label is None and isinstance(region, Named):
        label = region.name
    inner = region.region if isinstance(region, Named) else region
    lo, hi = _view(layout, ax)
    patch_kw = dict(facecolor=color if st.get("fill", True) else "none", edgecolor=color,
                    alpha=st.get("alpha", 0.35), linewidth=st.get("linewidth", 1.5),
                    linestyle=st.get("linestyle", "-"), hatch=st.get("hatch"), zorder=2)
    forbidden = _complement_parts(inner)
    if isinstance(inner, (Everything, Nothing)):
        pass
    elif forbidden is not None:
        # "stay out of R": draw R itself, cross-hatched and unfilled, labelled "!name"
        st_out = {**st, "fill": False, "hatch": "xx", "alpha": max(st.get("alpha", 0.35), 0.8)}
        for part in forbidden:
            draw_region(part, ax, color=color, label="", style=st_out, layout=layout, grid=grid)
        if label:
            _label_at(forbidden[0], ax, label, color, lo, hi)
        return ax.figure
    elif isinstance(inner, Ball) and inner.dims == (0, 1):
        ax.add_patch(Circle((inner.centre[1], inner.centre[0]), inner.radius, **patch_kw))
    elif isinstance(inner, Union) and all(_halfspaces(p) is not None for p in inner.parts):
        for p in inner.parts:
            draw_region(p, ax, color=color, label="", style=st, layout=layout, grid=grid)
    elif (hs := _halfspaces(inner)) is not None:
        verts = polygon_vertices(hs[0], hs[1], lo, hi)
        if len(verts) >= 3:
            ax.add_patch(Polygon(verts[:, ::-1], closed=True, **patch_kw))
    else:
        xs = np.linspace(lo[0], hi[0], grid)
        ys = np.linspace(lo[1], hi[1], grid)
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        pts = torch.as_tensor(np.stack([X, Y], -1), dtype=torch.float64)
        width = max(2, region.state_dim_required)
        if width > 2:
            pts = torch.cat([pts, torch.zeros(*pts.shape[:-1], width - 2, dtype=pts.dtype)], -1)
        inside = region.contains(pts).numpy().astype(float)
        if inside.any():
            if st.get("fill", True):
                ax.contourf(Y, X, inside, levels=[0.5, 1.5], colors=[color],
                            alpha=st.get("alpha", 0.35), zorder=2,
                            hatches=[st.get("hatch")])
            ax.contour(Y, X, inside, levels=[0.5], colors=[color],
                       linewidths=st.get("linewidth", 1.5),
                       linestyles=st.get("linestyle", "-"), zorder=2)
    if label:
        _label_at(inner, ax, label, color, lo, hi)
    return ax.figure


def draw_regions(regions: Mapping[str, Region] | Iterable[Region], ax: Axes | None = None, *,
                 style: Mapping | None = None, colors: Mapping[str, str] | None = None,
                 layout: RoomsLayout | None = None) -> Figure:
    """Draw several regions, each in its own colour, labelled by name.

    :param regions: ``{name: region}`` or an iterable of (preferably ``Named``) regions.
    :param style: ``ORIGINAL_STYLE`` (default) or ``REFINED_STYLE``.
    :param colors: colour per name (default: a fixed palette in order).
    """
    fig, ax = _axes(ax)
    items = (list(regions.items()) if isinstance(regions, Mapping)
             else [(getattr(r, "name", f"region{i}"), r) for i, r in enumerate(regions)])
    for i, (name, region) in enumerate(items):
        color = (colors or {}).get(name, _PALETTE[i % len(_PALETTE)])
        draw_region(region, ax, color=color, label=name, style=style, layout=layout)
    return fig


def _as_numpy(x) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().double().numpy()
    return np.asarray(x, dtype=np.float64)


def draw_trajectories(states, ax: Axes | None = None, *, success=None, mask=None,
                      colors: tuple[str, str] = ("tab:green", "tab:red"), color: str | None = None,
                      alpha: float = 0.6, linewidth: float = 1.0,
                      max_trajectories: int | None = 200) -> Figure:
    """Draw trajectories ``[E, T, >=2]`` (dims 0, 1 used) coloured by success.

    :param success: bool ``[E]`` (or ``[E, 1]``): ``colors[0]`` for successes, ``colors[1]``
        for failures. Without it every trajectory gets ``color`` (default ``colors[0]``).
    :param mask: bool ``[E, T]``: which steps are valid (e.g. before the episode ended).
    :param max_trajectories: draw at most this many (the first ones).
    """
    fig, ax = _axes(ax)
    S = _as_numpy(states)
    if S.ndim == 2:
        S = S[None]
    if S.ndim != 3 or S.shape[-1] < 2:
        raise ValueError(f"draw_trajectories expects states [E, T, D>=2], got {S.shape}")
    E = S.shape[0] if max_trajectories is None else min(S.shape[0], max_trajectories)
    M = np.ones(S.shape[:2], dtype=bool) if mask is None else _as_numpy(mask).reshape(
        S.shape[0], -1).astype(bool)
    ok = None if success is None else _as_numpy(success).reshape(-1).astype(bool)
    segs, cols = [], []
    for e in range(E):
        pts = S[e, M[e], :2]
        if len(pts) < 2:
            continue
        segs.append(pts[:, ::-1])
        cols.append(color or (colors[0] if ok is None or ok[e] else colors[1]))
    if segs:
        ax.add_collection(LineCollection(segs, colors=cols, linewidths=linewidth, alpha=alpha,
                                         zorder=3))
        starts = np.array([s[0] for s in segs])
        ax.scatter(starts[:, 0], starts[:, 1], s=6, c=cols, zorder=4, alpha=alpha)
    return fig


def plot_rooms(layout: RoomsLayout, *, regions: Mapping[str, Region] | None = None,
               refined: Mapping[str, Region] | None = None, trajectories=None, success=None,
               mask=None, ax: Axes | None = None, title: str | None = None,
               colors: Mapping[str, str] | None = None) -> Figure:
    """One picture in the style of the paper's Figs 7-11: layout, regions, trajectories.

    :param regions: original regions ``{name: region}`` (filled).
    :param refined: refined regions ``{name: region}`` (hatched, dashed).
    :param trajectories: states ``[E, T, >=2]``, coloured by ``success`` (``[E]``).
    :param mask: valid steps ``[E, T]``.
    """
    fig, ax = _axes(ax)
    draw_layout(layout, ax)
    if regions:
        draw_regions(regions, ax, style=ORIGINAL_STYLE, colors=colors, layout=layout)
    if refined:
        ref_colors = dict(colors or {})
        for i, name in enumerate(refined):
            ref_colors.setdefault(name, "black" if i == 0 else _PALETTE[-1 - i % len(_PALETTE)])
        draw_regions(refined, ax, style=REFINED_STYLE, colors=ref_colors, layout=layout)
    if trajectories is not None:
        draw_trajectories(trajectories, ax, success=success, mask=mask)
    if title is not None:
        ax.set_title(title)
    return fig


def save_figure(fig: Figure, path, *, dpi: int = 120) -> None:
    """Save ``fig`` (PNG/PDF/SVG by the path's extension)."""
    fig.savefig(path, dpi=dpi, bbox_inches="tight")


def _box_edges(lo: Any, hi: Any) -> list[list[tuple[float, float, float]]]:
    import itertools

    corners = list(itertools.product(*zip(lo, hi)))
    return [[a, b] for a, b in itertools.combinations(corners, 2)
            if sum(x != y for x, y in zip(a, b)) == 1]


def draw_arm_world(ax: Axes | None = None, *, regions: Mapping | None = None,
                   refined: Mapping | None = None, trajectories: Any = None, success: Any = None,
                   title: str | None = None, **_: Any) -> Figure:
    """3-D picture of an arm world: region boxes (original solid, refined dashed) and the
    end-effector trajectories coloured by success."""
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the "3d" projection)
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    if ax is None:
        ax = Figure(figsize=(6.5, 6)).add_subplot(projection="3d")
    fig = ax.figure
    palette = {"WALL": "0.3", "RED": "tab:red", "GREEN": "tab:green", "START": "tab:blue"}
    for style, group in (("-", regions or {}), ("--", refined or {})):
        for name, region in group.items():
            lo, hi = region.bounding_box()
            if len(lo) != 3 or not (np.isfinite(lo).all() and np.isfinite(hi).all()):
                continue
            col = palette.get(name, "black" if style == "--" else "tab:purple")
            edges = _polytope_edges(region)
            ax.add_collection3d(Line3DCollection(_box_edges(lo, hi) if edges is None
                                                 else edges, colors=col, linestyles=style,
                                                 linewidths=1.2))
            ax.text(*hi, name, color=col, fontsize=8)
    if trajectories is not None:
        S = np.asarray(trajectories, dtype=float)
        ok = np.ones(len(S), bool) if success is None else np.asarray(success, bool)
        for i in range(min(len(S), 60)):
            ax.plot(S[i, :, 0], S[i, :, 1], S[i, :, 2], lw=0.7, alpha=0.6,
                    color="tab:green" if ok[i] else "tab:red")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    if title:
        ax.set_title(title)
    return fig


def _polytope_edges(region: Region) -> list[np.ndarray] | None:
    """The edges ``[[p, q], ...]`` of a 3-D region that is a polytope but not a box (a split
    or a hull: its real shape, not its bounding box); None for a box or any other region."""
    from scipy.spatial import ConvexHull

    poly = as_polytope(region, drop_complements=True)    # a split RED & !WALL: RED's split
    if poly is None or tuple(poly.dims) != (0, 1, 2) or all(
            np.count_nonzero(a) == 1 for a in poly.A_np):
        return None
    try:
        vertices = poly.vertices()
        hull = ConvexHull(vertices)
    except (SpecError, ValueError, RuntimeError):   # no interior, unbounded, flat (Qhull)
        return None
    normals = np.round(hull.equations, 6)
    edges = set()
    for i, simplex in enumerate(hull.simplices):    # triangle sides between two facets
        for a, b in ((0, 1), (1, 2), (0, 2)):
            p, q = sorted((int(simplex[a]), int(simplex[b])))
            others = [j for j, s in enumerate(hull.simplices) if j != i and p in s and q in s]
            if not others or any(not np.allclose(normals[i], normals[j]) for j in others):
                edges.add((p, q))
    return [vertices[[p, q]] for p, q in sorted(edges)]


def plot_task_oracle(task: "GeneratedTask", ax: Axes | None = None, *,
                     starts: int = 24) -> Figure:
    """A generated task (:mod:`autospec.envs.tasks`): its layout, its regions and the oracle's
    greedy descents along the best path of the original graph, from ``starts`` start states
    (one colour per edge, descents that fail in red)."""
    from .oracle import free_starts, path_oracle, rooms_dynamics

    fig, ax = _axes(ax)
    lay, graph = task.layout, task.graph
    plot_rooms(lay, regions=task.regions, ax=ax)
    path = task.oracle.best_path or next(graph.paths())
    s0 = free_starts(lay, task.regions["START"], starts,
                     torch.Generator().manual_seed(task.oracle_seed))
    run = path_oracle(graph, path, lay.free_boxes(), rooms_dynamics(lay), s0,
                      task.edge_horizon, record=True)
    for i, edge in enumerate(run.edges):
        if edge.trajectory is not None and edge.trajectory.shape[0]:
            colour = _PALETTE[(i + 2) % len(_PALETTE)]
            draw_trajectories(edge.trajectory, ax, success=edge.reached,
                              colors=(colour, "tab:red"), linewidth=1.2)
    ax.set_title(f"{task.name}: {task.variant}, oracle path {' -> '.join(path)} "
                 f"({run.success:.2f})", fontsize=9)
    return fig
