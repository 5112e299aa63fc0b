"""Matplotlib drawing of abstract graphs (layered left-to-right by depth)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Mapping, Sequence

if TYPE_CHECKING:
    from .graph import AbstractGraph, EdgeKey

__all__ = ["draw_graph", "graph_layout"]


def graph_layout(graph: "AbstractGraph") -> dict[str, tuple[float, float]]:
    """Positions: x = longest distance from the source, y spread within each layer."""
    depth = {graph.source: 0}
    for v in graph.topological_order():
        for e in graph.out_edges(v):
            depth[e.target] = max(depth.get(e.target, 0), depth.get(v, 0) + 1)
    layers: dict[int, list[str]] = {}
    for v in graph.topological_order():
        layers.setdefault(depth.get(v, 0), []).append(v)
    pos = {}
    for x, names in layers.items():
        for i, n in enumerate(names):
            pos[n] = (float(x), (len(names) - 1) / 2.0 - i)
    return pos


def draw_graph(graph: "AbstractGraph", ax: Any = None,
               probabilities: Mapping["EdgeKey", float] | None = None,
               highlight: Sequence[str] | None = None, title: str | None = None) -> Any:
    """Draw ``graph``; label edges with ``probabilities``; thicken the ``highlight`` path.

    Returns the matplotlib figure.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyArrowPatch

    pos = graph_layout(graph)
    width = max(x for x, _ in pos.values()) + 1
    height = max(abs(y) for _, y in pos.values()) * 2 + 1
    if ax is None:
        fig, ax = plt.subplots(figsize=(max(4.0, 1.8 * width), max(2.5, 1.2 * height)))
    else:
        fig = ax.figure
    on_path = set(zip(highlight, highlight[1:])) if highlight else set()
    for e in graph.edges:
        (x0, y0), (x1, y1) = pos[e.source], pos[e.target]
        p = None if probabilities is None else probabilities.get(e.key)
        colour = "0.4" if p is None else ("tab:green" if p >= 0.9 else
                                           "tab:orange" if p > 0 else "tab:red")
        arrow = FancyArrowPatch((x0, y0), (x1, y1), arrowstyle="-|>", mutation_scale=14,
                                shrinkA=16, shrinkB=16, color=colour,
                                lw=3.0 if e.key in on_path else 1.4,
                                linestyle="--" if p == 0 else "-",
                                connectionstyle="arc3,rad=0.08")
        ax.add_patch(arrow)
        if p is not None:
            ax.text((x0 + x1) / 2, (y0 + y1) / 2 + 0.12, f"{p:.2f}", ha="center",
                    fontsize=8, color=colour)
    for name, (x, y) in pos.items():
        final = name in graph.finals
        ax.scatter([x], [y], s=900, c="white", edgecolors="black",
                   linewidths=2.5 if final else 1.2, zorder=3)
        if final:
            ax.scatter([x], [y], s=600, facecolors="none", edgecolors="black", zorder=4)
        ax.text(x, y, name, ha="center", va="center", fontsize=7, zorder=5,
                fontweight="bold" if name == graph.source else "normal")
    ax.set_xlim(-0.6, width - 0.4)
    ax.set_ylim(-height / 2 - 0.2, height / 2 + 0.2)
    ax.set_axis_off()
    if title:
        ax.set_title(title)
    return fig
