"""AutoSpec's PPO presets against stable-baselines3's PPO on one 9-rooms edge, side by side.

    python -m benchmarks.bench_vs_sb3 [--seeds 0 1 2] [--budget 60000] [--append]

The edge: DiRL's 9 rooms, from the centre square of room (0, 0) to that of room (0, 1),
horizon 60, "distance" shaping, no safety constraint. Variants (``--variants``):

* ``autospec_fast`` / ``autospec_paper``: :class:`~autospec.trainers.PPOLearner` with the
  preset, on the batched torch edge env;
* ``sb3_1env`` / ``sb3_8envs``: SB3 ``PPO("MlpPolicy")`` at its defaults (the ``paper``
  preset's settings: 2048 frames per update, minibatch 64, 10 epochs, lr 3e-4), on
  :class:`NumpyRoomsEdge` — a NumPy copy of the rooms step and the edge reward — in a
  ``DummyVecEnv`` of 1 or 8 copies (``n_steps`` 2048 or 256: 2048 frames per update).

Before training, the NumPy copy is checked against ``RoomsEnv`` + the edge task in lock-step
for ``--lockstep`` steps (same state, same action: next state, observation, reward and flags
must agree). Every variant is evaluated the same way after each collected batch of 2048
frames (before the update, with the policy that collected it): ``evaluate`` on the torch edge
env, ``--eval-episodes`` episodes of the deterministic policy (SB3's: its clipped mean
action); the evaluation's time is left out of the training clock. A run stops at the first
evaluation with success >= ``--target`` or at ``--budget`` frames. Reported per variant
(medians over seeds): frames and training seconds to the target, frames/s, milliseconds per
collected frame (training time outside the updates) and per minibatch gradient step (the
update phase over the gradient steps taken). The seeds are the outer loop and the variants
take turns inside it, so load from other jobs hits them alike. ``torch.set_num_threads(1)``
on both sides. stable-baselines3 is the optional ``bench`` extra: without it the SB3
variants are skipped with a message.

A default run (3 seeds x 4 variants) takes 5-10 minutes on 2 busy cores; on a shared machine
split it into short jobs with ``--seeds``/``--variants`` and ``--append`` (as for the saved
``benchmarks/results/vs_sb3.json``: one job per seed and variant, seed-major).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import platform
import statistics
import time
from pathlib import Path
from typing import Any, Sequence

import gymnasium
import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torch import nn

from autospec.envs.edge_task import make_edge_env
from autospec.envs.layouts import NINE_ROOMS, RoomsLayout
from autospec.envs.rooms import RoomsEnv, layout_tensors
from autospec.envs.samplers import RegionSampler
from autospec.specs import EVERYTHING, Box
from autospec.trainers import PPOConfig, PPOLearner, evaluate
from autospec.trainers.protocol import MakeEnv

from .bench_envs import numpy_step

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "vs_sb3.json"
VARIANTS = ("autospec_fast", "autospec_paper", "sb3_1env", "sb3_8envs")
FRAMES_PER_UPDATE = 2048
HORIZON = 60
TARGET_ROOM = (0, 1)


def edge_factory(layout: RoomsLayout = NINE_ROOMS) -> MakeEnv:
    """``make_env(n)``: the benchmark's torch edge env with ``n`` copies."""
    start = RegionSampler(layout.room_centre(0, 0), 2)
    goal = layout.room_centre(*TARGET_ROOM)

    def make_env(num_envs: int):
        return make_edge_env(RoomsEnv(layout, num_envs), goal, EVERYTHING, start, HORIZON)

    return make_env


def box_robustness(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """``Box.robustness`` of one point: minus the distance outside, the depth inside."""
    gap = np.maximum(lo - x, x - hi)
    return float(-(np.sqrt(np.square(np.clip(gap, 0.0, None)).sum()) + min(gap.max(), 0.0)))


class NumpyRoomsEdge(gymnasium.Env):
    """One copy of the benchmark edge in NumPy: ``RoomsEnv``'s step (``numpy_step``) and
    the edge task's "distance" reward, features and flags, for SB3.

    Observation ``(x, y, angle, distance)`` to the target's centre (float32), reward
    ``clamp(rho, -scale, scale) / scale + success_bonus * [rho > 0]``, terminated on
    success, truncated after ``horizon`` steps.
    """

    def __init__(self, layout: RoomsLayout, start: Box, target: Box, horizon: int,
                 scale: float, success_bonus: float = 1.0) -> None:
        self.layout, self.horizon, self.scale = layout, horizon, float(scale)
        self.success_bonus = float(success_bonus)
        self.gaps = layout_tensors(layout).gaps.numpy()
        self.start_lo, self.start_hi = (np.asarray(v, dtype=np.float64) for v in
                                        (start.lo, start.hi))
        self.lo, self.hi = (np.asarray(v, dtype=np.float64) for v in (target.lo, target.hi))
        self.anchor = (self.lo + self.hi) / 2
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (4,), np.float32)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.state = self.start_lo.copy()
        self.t = 0

    def observe(self) -> np.ndarray:
        offset = self.anchor - self.state
        return np.array([*self.state, math.atan2(offset[1], offset[0]),
                         math.hypot(offset[0], offset[1])], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.state = self.np_random.uniform(self.start_lo, self.start_hi)
        self.t = 0
        return self.observe(), {}

    def step(self, action):
        self.state = numpy_step(self.state, np.asarray(action, dtype=np.float64), self.gaps,
                                self.layout)
        self.t += 1
        rho = box_robustness(self.state, self.lo, self.hi)
        success = rho > 0
        reward = min(max(rho, -self.scale), self.scale) / self.scale + self.success_bonus * success
        return self.observe(), reward, success, self.t >= self.horizon, {"success": success}


def numpy_edge(make_env: MakeEnv) -> NumpyRoomsEdge:
    """The NumPy copy of ``make_env``'s edge (its scale and bonus read off the torch env)."""
    env = make_env(1)
    task = env.transform[0]
    return NumpyRoomsEdge(NINE_ROOMS, NINE_ROOMS.room_centre(0, 0), task.target, HORIZON,
                          task.scale, task.success_bonus)


def lockstep_check(make_env: MakeEnv, steps: int, seed: int = 0) -> dict[str, Any]:
    """Step the torch edge env and the NumPy copy from the same state with the same action
    ``steps`` times (uniform, or full speed towards the target's centre: episodes then also end
    in success); raises ``AssertionError`` on a disagreement, returns the largest
    deviations."""
    env = make_env(1)
    env.set_seed(seed)
    copy = numpy_edge(make_env)
    gen = torch.Generator().manual_seed(seed)
    td = env.reset()
    worst = {"state": 0.0, "observation": 0.0, "reward": 0.0}
    flags = {"success": 0, "truncated": 0}
    for i in range(steps):
        copy.state = td["state"][0].double().numpy().copy()
        copy.t = int(td["step_count"][0])
        action = torch.rand(1, 2, generator=gen) * 2 - 1
        if bool(torch.rand((), generator=gen) < 0.6):     # full speed at the target, often
            action = torch.stack((torch.ones(()), td["observation"][0, 2] / math.pi))[None]
        td.set("action", action)
        out, td = env.step_and_maybe_reset(td)
        nxt = out["next"]
        obs, reward, term, trunc, _ = copy.step(action[0].numpy())
        dev = {"state": float(np.abs(copy.state - nxt["state"][0].double().numpy()).max()),
               "observation": float(np.abs(_wrap_angle(obs - nxt["observation"][0].numpy()))
                                    .max()),
               "reward": abs(reward - float(nxt["reward"][0]))}
        for k, v in dev.items():
            worst[k] = max(worst[k], v)
        if max(dev.values()) > 1e-4 or term != bool(nxt["terminated"][0]) \
                or trunc != bool(nxt["truncated"][0]):
            raise AssertionError(f"NumPy copy and RoomsEnv disagree at lock-step {i}: {dev}, "
                                 f"terminated {term} vs {bool(nxt['terminated'][0])}, "
                                 f"truncated {trunc} vs {bool(nxt['truncated'][0])}")
        flags["success"] += int(term)
        flags["truncated"] += int(trunc)
    return {"steps": steps, "max_abs_deviation": worst, "episode_ends": flags}


def _wrap_angle(diff: np.ndarray) -> np.ndarray:
    """An observation difference with its angle entry taken modulo 2 pi (pi and -pi agree)."""
    diff = diff.astype(np.float64)
    diff[2] = (diff[2] + math.pi) % (2 * math.pi) - math.pi
    return diff


# ---------------------------------------------------------------------- runs
def _eval(policy, make_env: MakeEnv, episodes: int, seed: int, k: int) -> float:
    gen = torch.Generator().manual_seed(1000 * seed + k)
    return evaluate(policy, make_env, episodes, generator=gen).p


def _record(evals: list[dict[str, Any]], frames: int, seconds: float, p: float,
            target: float) -> bool:
    evals.append({"env_steps": frames, "wall_time_s": seconds, "p": p})
    return p >= target


def run_autospec(preset: str, make_env: MakeEnv, seed: int, budget: int, target: float,
                 episodes: int) -> dict[str, Any]:
    """One seed of ``PPOLearner`` with ``preset``, stopped by the evaluation hook."""
    evals: list[dict[str, Any]] = []

    def on_batch(point, policy) -> bool:
        return _record(evals, point.env_steps, point.wall_time_s,
                       _eval(policy, make_env, episodes, seed, len(evals)), target)

    result = PPOLearner(PPOConfig.preset(preset), on_batch=on_batch).train(
        make_env, budget, torch.Generator().manual_seed(seed))
    return _summary(evals, target, result.env_steps, result.wall_time_s,
                    result.info["update_s"], result.info["gradient_steps"])


class SB3Deterministic(nn.Module):
    """An SB3 policy's deterministic action (its mean, clipped to the action box)."""

    def __init__(self, policy) -> None:
        super().__init__()
        self.policy = policy

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self.policy._predict(observation, deterministic=True).clamp(-1.0, 1.0)


def run_sb3(num_envs: int, make_env: MakeEnv, seed: int, budget: int, target: float,
            episodes: int) -> dict[str, Any]:
    """One seed of SB3 PPO at its defaults on ``num_envs`` NumPy copies."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv

    evals: list[dict[str, Any]] = []
    clock = {"t0": 0.0, "excluded": 0.0, "update_s": 0.0, "train_calls": 0}

    def seconds() -> float:
        return time.perf_counter() - clock["t0"] - clock["excluded"]

    class Evaluate(BaseCallback):
        reached = False

        def _on_step(self) -> bool:
            return not self.reached

        def _on_rollout_end(self) -> None:
            t = time.perf_counter()
            p = _eval(TensorDictModule(SB3Deterministic(self.model.policy), ["observation"],
                                       ["action"]), make_env, episodes, seed, len(evals))
            clock["excluded"] += time.perf_counter() - t
            self.reached = _record(evals, self.num_timesteps, seconds(), p, target)

    with torch.random.fork_rng(devices=[]):
        clock["t0"] = time.perf_counter()
        vec = DummyVecEnv([lambda: numpy_edge(make_env)] * num_envs)
        model = PPO("MlpPolicy", vec, n_steps=FRAMES_PER_UPDATE // num_envs, batch_size=64,
                    n_epochs=10, learning_rate=3e-4, seed=seed, device="cpu", verbose=0)
        train = model.train

        def timed_train() -> None:
            t = time.perf_counter()
            train()
            clock["update_s"] += time.perf_counter() - t
            clock["train_calls"] += 1

        model.train = timed_train
        model.learn(total_timesteps=budget, callback=Evaluate())
        total = seconds()
    steps_per_train = model.n_epochs * math.ceil(FRAMES_PER_UPDATE / model.batch_size)
    return _summary(evals, target, model.num_timesteps, total, clock["update_s"],
                    clock["train_calls"] * steps_per_train)


def _summary(evals: list[dict[str, Any]], target: float, frames: int, seconds: float,
             update_s: float, gradient_steps: int) -> dict[str, Any]:
    hit = next((e for e in evals if e["p"] >= target), None)
    return {"reached": hit is not None,
            "frames_to_target": hit["env_steps"] if hit else None,
            "seconds_to_target": hit["wall_time_s"] if hit else None,
            "frames": frames, "train_s": seconds, "frames_per_s": frames / seconds,
            "ms_per_frame_outside_updates": 1e3 * (seconds - update_s) / frames,
            "ms_per_gradient_step": 1e3 * update_s / max(gradient_steps, 1),
            "gradient_steps": gradient_steps, "evals": evals}


def run_variant(name: str, make_env: MakeEnv, seed: int, budget: int, target: float,
                episodes: int) -> dict[str, Any]:
    if name.startswith("autospec_"):
        return run_autospec(name.removeprefix("autospec_"), make_env, seed, budget, target,
                            episodes)
    return run_sb3(1 if name == "sb3_1env" else 8, make_env, seed, budget, target, episodes)


def table(runs: list[dict[str, Any]], variants: Sequence[str], target: float) -> str:
    """Markdown table of the medians per variant over its seeds."""
    def med(xs: list[float | None]) -> float | None:
        xs = [x for x in xs if x is not None]
        return statistics.median(xs) if xs else None

    def fmt(x: float | None, spec: str) -> str:
        return "—" if x is None else format(x, spec)

    pct = int(round(target * 100))
    rows = [f"| variant | seeds reaching {pct}% | frames to {pct}% | train s to {pct}% | "
            f"frames/s | ms per frame (collection) | ms per gradient step |",
            "|---|---|---|---|---|---|---|"]
    for v in variants:
        rs = [r for r in runs if r["variant"] == v]
        if not rs:
            continue
        frames = med([r["frames_to_target"] for r in rs])
        rows.append(
            f"| {v} | {sum(r['reached'] for r in rs)}/{len(rs)} | "
            f"{fmt(frames and frames / 1000, '.1f') + ('k' if frames else '')} | "
            f"{fmt(med([r['seconds_to_target'] for r in rs]), '.2f')} | "
            f"{fmt(med([r['frames_per_s'] for r in rs]), ',.0f')} | "
            f"{fmt(med([r['ms_per_frame_outside_updates'] for r in rs]), '.3f')} | "
            f"{fmt(med([r['ms_per_gradient_step'] for r in rs]), '.2f')} |")
    return "\n".join(rows)


def _cpu_model() -> str:
    """The CPU's model name (Linux ``/proc/cpuinfo``), or the platform's processor string."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Command line entry point; returns the JSON-ready results."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--budget", type=int, default=60_000,
                    help="frame cap per run (keeps a run short on a shared machine)")
    ap.add_argument("--target", type=float, default=0.9)
    ap.add_argument("--eval-episodes", type=int, default=200)
    ap.add_argument("--lockstep", type=int, default=1000)
    ap.add_argument("--append", action="store_true",
                    help="add these runs to the JSON already at --out (seeds run in parts)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    make_env = edge_factory()
    variants = list(args.variants)
    skipped = None
    if importlib.util.find_spec("stable_baselines3") is None:
        skipped = ("stable-baselines3 is not installed (pip install 'autospec[bench]'): the "
                   "SB3 variants are skipped")
        print(skipped)
        variants = [v for v in variants if not v.startswith("sb3_")]
    check = lockstep_check(make_env, args.lockstep)
    print(f"lock-step check of the NumPy copy: {check}")
    runs = []
    for seed in args.seeds:
        for v in variants:
            t = time.perf_counter()
            r = run_variant(v, make_env, seed, args.budget, args.target, args.eval_episodes)
            runs.append({"variant": v, "seed": seed, "budget": args.budget, **r})
            print(f"seed {seed} {v}: reached={r['reached']} frames={r['frames_to_target']} "
                  f"train_s={r['seconds_to_target']} ({time.perf_counter() - t:.1f}s)",
                  flush=True)
    checks = [check]
    if args.append and args.out.exists():
        before = json.loads(args.out.read_text())
        runs = before["runs"] + runs
        checks = before.get("lockstep_checks", [before.get("lockstep")]) + checks
    meta = {"edge": f"nine_rooms R00->R{TARGET_ROOM[0]}{TARGET_ROOM[1]}, horizon {HORIZON}, "
                    f"distance shaping",
            "torch_threads": torch.get_num_threads(), "cpu_count": os.cpu_count(),
            "machine": platform.machine(), "torch": torch.__version__,
            "sb3": _version("stable_baselines3"), "load_average": os.getloadavg(),
            "cpu": _cpu_model(),
            "budget_frames_cap": "per run: runs[].budget", "target": args.target,
            "eval_episodes": args.eval_episodes, "eval_every_frames": FRAMES_PER_UPDATE,
            "lockstep_checks": [c for c in checks if c], "skipped": skipped}
    print("\n" + table(runs, VARIANTS, args.target))
    result = {**meta, "runs": runs}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    print(f"\nwrote {args.out}")
    return result


def _version(module: str) -> str | None:
    if importlib.util.find_spec(module) is None:
        return None
    return getattr(__import__(module), "__version__", None)


if __name__ == "__main__":
    main()
