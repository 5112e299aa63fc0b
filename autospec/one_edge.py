"""The TorchRL env of one edge of a scenario, for training loops of one's own.

::

    import autospec

    env = autospec.edge_env("or_refine", "start->MID1", num_envs=64)      # a TransformedEnv
    rollout = env.rollout(env_horizon, policy)

The env is exactly the one the search trains and evaluates the edge on
(:meth:`autospec.edges.EdgeTask.env_factory`): the scenario's world, its edge horizon and
shaped reward, the edge's target and safety region, and a start-state sampler installed on the
base env (see :mod:`autospec.envs.edge_task` for the keys).
"""

from __future__ import annotations

import inspect
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import torch

from autospec.edges import EdgeOutcome, EdgeTask
from autospec.envs.samplers import RegionSampler, StartSampler, StateSetSampler, free_part
from autospec.specs import Box, Region, SpecError
from autospec.specs.graph import AbstractGraph, Edge, EdgeKey
from autospec.trainers.evaluate import EvalResult

if TYPE_CHECKING:
    from torchrl.envs import TransformedEnv

    from autospec.scenario import Scenario

__all__ = ["edge_env", "resolve_edge", "start_sampler"]

Start = str | Region | torch.Tensor | EvalResult | EdgeOutcome | StartSampler | None
"""What :func:`edge_env` accepts as ``start`` (see there)."""


def resolve_edge(graph: AbstractGraph, edge: Edge | EdgeKey | str) -> Edge:
    """The edge of ``graph`` named by an :class:`Edge`, a ``(source, target)`` key or a
    ``"SRC->DST"`` string; a :class:`SpecError` lists the graph's edges otherwise."""
    if isinstance(edge, Edge):
        key = edge.key
    elif isinstance(edge, str):
        source, sep, target = edge.partition("->")
        if not sep:
            raise SpecError(f"edge {edge!r}: expected 'SOURCE->TARGET', e.g. "
                            f"{str(graph.edges[0])!r}")
        key = (source.strip(), target.strip())
    elif isinstance(edge, tuple) and len(edge) == 2:
        key = (str(edge[0]), str(edge[1]))
    else:
        raise TypeError(f"edge must be an Edge, a (source, target) tuple or 'SRC->DST', got "
                        f"{type(edge).__name__}")
    if key not in {e.key for e in graph.edges}:
        raise SpecError(f"no edge {key[0]}->{key[1]} in the graph; its edges: "
                        f"{[str(e) for e in graph.edges]}")
    return graph.edge(*key)


def start_sampler(start: Start, scenario: "Scenario", graph: AbstractGraph, edge: Edge,
                  initial: StartSampler, state_dim: int,
                  free_boxes: Sequence[Box] | None = None) -> StartSampler:
    """Where the edge's episodes begin (see :func:`edge_env`); region starts are drawn from
    the free part of the region when the world's ``free_boxes`` are given."""
    if start is None:
        if edge.source == graph.source:
            return initial
        return RegionSampler(free_part(graph.vertex(edge.source).region, free_boxes), state_dim)
    if isinstance(start, str):
        if start not in scenario.regions:
            raise SpecError(f"start {start!r}: no such region; defined: "
                            f"{sorted(scenario.regions)}", source=scenario.source)
        return RegionSampler(free_part(scenario.regions[start].region, free_boxes), state_dim)
    if isinstance(start, Region):
        return RegionSampler(free_part(start, free_boxes), state_dim)
    if isinstance(start, EdgeOutcome):
        start = start.evaluation
    if isinstance(start, EvalResult):
        if start.successes == 0:
            raise ValueError("start: the predecessor's evaluation has no successful episode, "
                             "so no arrival states to start from")
        start = start.arrival_states
    if isinstance(start, torch.Tensor):
        return StateSetSampler(start)
    if callable(start):
        return start
    raise TypeError(f"start must be a region name, a Region, arrival states [k, "
                    f"{state_dim}], an EvalResult/EdgeOutcome of the predecessor or a sampler "
                    f"(n, generator) -> [n, {state_dim}], got {type(start).__name__}")


def edge_env(scenario: "Scenario | str", edge: Edge | EdgeKey | str, *, num_envs: int = 1,
             start: Start = None, device: Any = None, seed: int | None = None,
             graph: AbstractGraph | None = None) -> "TransformedEnv":
    """The TorchRL env of one edge of ``scenario``: ``num_envs`` copies in one batch.

    :param scenario: a :class:`~autospec.scenario.Scenario`, or a shipped scenario's name or a
        scenario file's path (:func:`~autospec.scenario.load_scenario`).
    :param edge: an :class:`Edge`, a ``(source, target)`` key or ``"SRC->DST"`` of the
        scenario's abstract graph (or of ``graph``, e.g. a refined one).
    :param num_envs: batch size of the env.
    :param start: where episodes begin. ``None``: the world's start distribution for an edge out
        of the graph's source, else uniform over the source vertex's region (its free part,
        in worlds with walls). A region name of
        the scenario or a :class:`Region`: uniform over it. The arrival states of a trained
        predecessor edge: a ``[k, D]`` tensor, its ``EvalResult`` (``arrival_states``) or its
        ``EdgeOutcome``. Or any sampler ``(n, generator) -> [n, D]``.
    :param device: handed to the world's base env when it takes one (``None``: its default);
        the CPU needs no support.
    :param seed: seeds the env (``env.set_seed``); ``None`` keeps the base env's own seed.
    :param graph: the abstract graph the edge belongs to (default: the scenario's).
    :returns: ``TransformedEnv(base, Compose(EdgeTaskTransform, StepCounter(edge_horizon)))``.
    """
    if isinstance(scenario, str):
        from autospec.scenario import load_scenario

        scenario = load_scenario(scenario)
    if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
        raise ValueError(f"edge_env: num_envs must be a positive int, got {num_envs!r}")
    graph = graph if graph is not None else scenario.graph
    e = resolve_edge(graph, edge)
    world = scenario.world()
    sampler = start_sampler(start, scenario, graph, e, world.initial, world.state_dim,
                            world.free_boxes)
    task = EdgeTask(sampler, graph.target_region(e), e.safety, world.edge_horizon,
                    world.edge_reward)
    env = task.env_factory(_on_device(world, device))(num_envs)
    if seed is not None:
        env.set_seed(int(seed))
    return env


def _on_device(world: Any, device: Any) -> Any:
    """``world`` whose base envs are built on ``device`` (unchanged for ``None``)."""
    if device is None:
        return world
    import dataclasses

    make = world.make_base_env
    if "device" in inspect.signature(make).parameters:
        return dataclasses.replace(world, make_base_env=lambda n: make(n, device=device))
    if torch.device(device).type == "cpu":
        return world
    raise ValueError(f"edge_env: the {world.name} world builds its envs on the CPU only; "
                     f"device={device!r} is not supported by it")
