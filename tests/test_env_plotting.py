"""Pictures of rooms worlds: a PNG with layout, regions and trajectories is non-trivial."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from matplotlib.figure import Figure
from matplotlib.image import imread

from autospec.envs.gridworld100 import generate_gridworld100
from autospec.envs.layouts import NINE_ROOMS, room_centre
from autospec.envs.plotting import (
    draw_layout,
    draw_regions,
    draw_trajectories,
    plot_rooms,
    polygon_vertices,
    save_figure,
)
from autospec.envs.rooms import RoomsEnv
from autospec.envs.samplers import RegionSampler
from autospec.specs import EVERYTHING, Ball, Box, Halfspace, convex_hull

def test_polygon_vertices_clip_and_handle_unbounded_and_empty():
    A = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    square = polygon_vertices(A, np.array([2.0, 0.0, 3.0, -1.0]), (-10, -10), (10, 10))
    assert sorted(map(tuple, square.round(9))) == [(0, 1), (0, 3), (2, 1), (2, 3)]
    half = polygon_vertices(np.array([[1.0, 1.0]]), np.array([0.0]), (-1, -1), (1, 1))
    assert len(half) == 3                                           # a triangle of the view
    assert polygon_vertices(np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([-1.0, -1.0]),
                            (0, 0), (5, 5)).shape == (0, 2)


def test_plot_rooms_png_is_non_trivial(tmp_path):
    env = RoomsEnv(NINE_ROOMS, 12, start_sampler=RegionSampler(room_centre(0, 0), 2), seed=0)
    states = env.rollout(40)["next", "state"]
    success = torch.arange(12) % 3 == 0
    hull = convex_hull(states[:3].reshape(-1, 2)).named("HULL")
    regions = {"R00": room_centre(0, 0).named("R00"), "R22": room_centre(2, 2).named("R22"),
               "AVOID": (EVERYTHING - room_centre(1, 0)).named("AVOID"),
               "BALL": Ball((14.0, 24.0), 2.0), "HALF": Halfspace((0.0, -1.0), -26.0)}
    refined = {"R22r": (room_centre(2, 2) & Halfspace((1.0, 1.0), 48.5)).named("R22r"),
               "HULL": hull}
    fig = plot_rooms(NINE_ROOMS, regions=regions, refined=refined, trajectories=states,
                     success=success, title="9 rooms")
    assert isinstance(fig, Figure)
    path = tmp_path / "nine_rooms.png"
    save_figure(fig, path)
    assert path.stat().st_size > 20_000
    img = imread(path)
    assert img.shape[0] > 300 and img.shape[1] > 300
    colours = np.unique((img[..., :3] * 255).astype(np.uint8).reshape(-1, 3), axis=0)
    assert len(colours) > 50                                        # walls, regions, lines
    green = (img[..., 1] > 0.45) & (img[..., 0] < 0.35) & (img[..., 2] < 0.35)
    assert green.sum() > 50                                         # successful trajectories


def test_functions_draw_on_a_given_axes_and_return_its_figure(tmp_path):
    fig = Figure(figsize=(8, 4))
    ax1, ax2 = fig.subplots(1, 2)
    w = generate_gridworld100(0)
    assert draw_layout(w.layout, ax1, label_rooms=True) is fig
    assert draw_regions(w.regions, ax1, layout=w.layout) is fig
    assert draw_layout(NINE_ROOMS, ax2) is fig
    assert draw_regions([Box((3.0, 13.0), (5.0, 15.0)).named("R01")], ax2) is fig
    assert draw_trajectories(torch.rand(5, 10, 2, generator=torch.Generator().manual_seed(0)) * 28,
                             ax2) is fig
    save_figure(fig, tmp_path / "two.png")
    assert (tmp_path / "two.png").stat().st_size > 10_000
    with pytest.raises(ValueError, match="states"):
        draw_trajectories(torch.zeros(4), ax2)


def test_a_split_region_in_3d_is_drawn_as_its_polytope_not_its_bounding_box():
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    from autospec.envs.plotting import draw_arm_world
    from autospec.specs import Box, Halfspace

    cube = Box([0.0, 0.0, 0.0], [1.0, 1.0, 1.0])
    split = cube & Halfspace([1.0, 1.0, 0.0], 1.0)    # a triangular prism: 6 corners, 9 edges
    fig = draw_arm_world(regions={"RED": cube}, refined={"RED'": split})
    solid, dashed = [c for c in fig.axes[0].collections if isinstance(c, Line3DCollection)]
    assert len(solid._segments3d) == 12                    # the box: its 12 edges
    segments = np.asarray(dashed._segments3d)
    assert segments.shape == (9, 2, 3)
    corners = {tuple(np.round(p, 6)) for p in segments.reshape(-1, 3)}
    assert corners == {(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (0, 1, 1)}
    # what the search makes of panda_wall's RED: a vertex region RED & !WALL, then split
    wall = Box([2.0, 0.0, 0.0], [3.0, 1.0, 1.0]).named("WALL")
    searched = cube.named("RED") & ~wall & Halfspace([1.0, 1.0, 0.0], 1.0)
    fig = draw_arm_world(regions={"RED": cube}, refined={"RED": searched})
    _, dashed = [c for c in fig.axes[0].collections if isinstance(c, Line3DCollection)]
    assert np.asarray(dashed._segments3d).shape == (9, 2, 3)
