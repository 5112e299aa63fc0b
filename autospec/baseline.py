"""The monolithic "DRL" baseline of the paper, run on a scenario like the search runs are.

One PPO agent learns the whole task on the product of the base env and the specification's
monitor (:mod:`autospec.envs.spec_monitor`, trained by :mod:`autospec.trainers.monolithic`);
there is no graph decomposition and no refinement. The result folder mirrors
:func:`autospec.run.run_scenario`'s:

* ``run.json`` — what this run is (scenario, seed, variant, budgets);
* ``policy.pt`` + ``training.json`` — the trained policy's ``state_dict`` and its training
  record, written atomically as soon as training ends (the checkpoint ``resume`` uses);
* ``curves.json`` — the training curve (in the ``edges`` list plots already read, under the
  pseudo-edge ``monolithic``, and as ``curve``);
* ``result.json`` — the same contract keys as a search run, written last.

Budget. DiRL spends at most ``[search].edge_budget`` frames on each edge it learns, so the
baseline gets ``edge_budget * number_of_edges`` frames of the ORIGINAL graph: what DiRL would
spend if it trained every edge once with its full budget (an upper bound on DiRL without
refinement; AutoSpec's retraining of refined edges comes on top of it).
"""

from __future__ import annotations

import time
from pathlib import Path
from collections.abc import Callable
from typing import Any

import torch

from autospec.envs.spec_monitor import make_task_env
from autospec.io import atomic_torch_save, atomic_write_json, read_json
from autospec.scenario import Scenario
from autospec.trainers.monolithic import evaluate_monolithic, monolithic_config, train_monolithic
from autospec.trainers.ppo import PPOLearner
from autospec.trainers.protocol import env_dims

__all__ = ["run_monolithic", "monolithic_budget", "VARIANT"]

VARIANT = "monolithic"
"""The ``variant`` field of the baseline's result.json."""

SOUNDNESS_NOTE = ("monolithic baseline: there is no refinement, so every trajectory is judged "
                  "by the original specification directly and no refined-vs-original soundness "
                  "violation can occur; monitor_disagreements counts episodes where the "
                  "training monitor's verdict differs from the specification's semantics "
                  "(must be 0)")


def monolithic_budget(scenario: Scenario) -> int:
    """Training frames of the baseline: ``[search].edge_budget`` x edges of the original graph."""
    return int(scenario.search.edge_budget) * len(scenario.graph.edges)


def _run_exists_error(message: str) -> Exception:
    from autospec.run import RunExistsError

    return RunExistsError(message)


def run_monolithic(scenario: Scenario, *, seed: int = 0, out_dir: str | Path = "runs/monolithic",
                   resume: bool = False,
                   metrics: Callable[[str, float, int], None] | None = None,
                   log: Callable[[str], None] = print) -> dict[str, Any]:
    """Train and evaluate the monolithic PPO baseline on ``scenario``; returns result.json's dict.

    :param seed: seeds training (``torch.Generator().manual_seed(seed)``) and, separately, the
        final evaluation (as in :func:`autospec.run.run_scenario`).
    :param out_dir: the run folder. One that already holds a run needs ``resume=True``
        (else :class:`autospec.run.RunExistsError`).
    :param resume: return a finished ``result.json`` as it is; after a run killed during
        evaluation, reload ``policy.pt`` and only evaluate; otherwise train from scratch
        (training itself is not checkpointed midway).
    :param metrics: ``metrics(name, value, step)`` for an experiment tracker
        (``monolithic/train_success_rate`` per PPO batch, ``final/success_probability``).
    :param log: progress messages.
    """
    out = Path(out_dir)
    graph = scenario.graph
    budget = monolithic_budget(scenario)
    run_info = {"scenario": scenario.name, "seed": seed, "refine": False, "variant": VARIANT,
                "source": scenario.source, "formula": scenario.formula, "budget": budget,
                "search": scenario.search.to_dict(), "train": scenario.train.to_dict()}
    identity = ("scenario", "seed", "variant")
    if (out / "run.json").exists() or (out / "result.json").exists():
        if not resume:
            raise _run_exists_error(f"{out} already holds a run; pass --resume to continue it "
                                    f"or choose another --out")
        before = read_json(out / "run.json") if (out / "run.json").exists() else {}
        if {k: before.get(k) for k in identity} != {k: run_info[k] for k in identity}:
            raise _run_exists_error(
                f"{out} holds a different run ({before.get('scenario')}, seed "
                f"{before.get('seed')}, variant {before.get('variant')}); it cannot be resumed "
                f"as the monolithic baseline of {scenario.name}, seed {seed}")
        if (out / "result.json").exists():
            result = read_json(out / "result.json")
            log(f"{scenario.name}: monolithic baseline, seed {seed}: finished run found in "
                f"{out}; not retraining")
            return result
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "run.json", run_info)

    t0 = time.perf_counter()
    world = scenario.world()
    horizon = int(world.task_horizon)

    def make_base_env(n: int):
        env = world.make_base_env(n)
        if hasattr(env, "set_start_sampler"):
            env.set_start_sampler(world.initial)
        return env
    make_base_env.max_copies = world.max_copies          # see trainers.protocol.copies_per_call

    probe = make_task_env(make_base_env(1), graph, horizon)
    obs_dim, action_dim = env_dims(probe)
    probe.close()
    learner = PPOLearner(monolithic_config(scenario.train))

    if resume and (out / "policy.pt").exists() and (out / "training.json").exists():
        training = read_json(out / "training.json")
        policy = learner.build_policy(obs_dim, action_dim)
        policy.load_state_dict(torch.load(out / "policy.pt", weights_only=True))
        log(f"{scenario.name}: monolithic baseline, seed {seed}: trained policy found in {out}; "
            f"evaluating it")
    else:
        log(f"{scenario.name}: monolithic baseline, seed {seed}: PPO on the whole task "
            f"({len(graph.vertices)} vertices, {len(graph.edges)} edges, horizon {horizon}, "
            f"budget {budget:,} frames)")
        trained = train_monolithic(make_base_env, graph, horizon, scenario.train, budget,
                                   torch.Generator().manual_seed(seed))
        policy = trained.policy
        training = {"env_steps": trained.env_steps, "wall_time_s": trained.wall_time_s,
                    "stopped_early": trained.stopped_early, "info": trained.info,
                    "curve": [c.to_dict() for c in trained.curve]}
        atomic_torch_save(out / "policy.pt", policy.state_dict())
        atomic_write_json(out / "training.json", training)
    curve = training["curve"]
    if metrics is not None:
        for c in curve:
            if c["success_rate"] is not None:
                metrics("monolithic/train_success_rate", c["success_rate"], c["env_steps"])
    atomic_write_json(out / "curves.json", {
        "variant": VARIANT, "progress": [], "curve": curve,
        "edges": [{"source": graph.source, "target": VARIANT, "key": VARIANT, "curve": curve}]})

    ev = evaluate_monolithic(policy, make_base_env, graph, scenario.spec, horizon,
                             scenario.search.final_episodes,
                             torch.Generator().manual_seed(seed * 7919 + 17))
    lo, hi = ev.success_ci95
    log(f"monolithic policy: success {ev.success_probability:.3f} [{lo:.2f}, {hi:.2f}] on the "
        f"original specification ({ev.episodes} episodes)")
    env_steps = int(training["env_steps"]) + ev.env_steps
    result = {
        "scenario": scenario.name, "seed": seed, "refine": False, "variant": VARIANT,
        "success_probability": ev.success_probability, "success_ci95": [lo, hi],
        "env_steps": env_steps, "wall_time_s": time.perf_counter() - t0,
        "path": None, "edges": [], "refinements": [],
        "soundness": {"checked_trajectories": ev.episodes, "violations": 0,
                      "monitor_disagreements": ev.monitor_disagreements,
                      "ok": ev.monitor_disagreements == 0, "note": SOUNDNESS_NOTE},
        "final_evaluation": ev.summary(),
        "training": {k: training[k] for k in ("env_steps", "wall_time_s", "stopped_early")}
        | {"budget": budget, "horizon": horizon},
        "policy": {"file": "policy.pt", "obs_dim": obs_dim, "action_dim": action_dim},
        "search": scenario.search.to_dict(), "train": scenario.train.to_dict(),
    }
    atomic_write_json(out / "result.json", result)
    if metrics is not None:
        metrics("final/success_probability", ev.success_probability, env_steps)
    return result

