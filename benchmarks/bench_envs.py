"""Environment speed: env-steps/s of the batched rooms world against a per-step NumPy loop.

    python -m benchmarks.bench_envs [--sizes 1 64 1024 8192] [--compiled both] [--out FILE]

For each batch size N (16-rooms layout, uniform random actions):

* ``step``          bare ``RoomsEnv.step`` (eager dynamics; ``step_compiled``: torch.compile-d);
* ``edge_rollout``  ``make_edge_env(...).rollout(T, break_when_any_done=False)`` with random
  actions (reward shaping, task features, StepCounter, auto-resets);
* ``collector``     ``torchrl.collectors.Collector`` over the edge env with a random policy;
* ``numpy_loop``    the same dynamics written as a plain per-step NumPy function, stepping one
  environment at a time (as DiRL does); independent of N.

Prints a table and saves JSON (``--out``, default ``benchmarks/results/envs.json``). Goals at
N = 8192 on a 2-core machine: >= 20M steps/s bare, >= 1M through the Collector, >= 100x the
NumPy loop. Timings are the best of ``--repeats`` runs; the machine's load average is recorded,
since other processes on a small machine slow these numbers down.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torch.utils._python_dispatch import TorchDispatchMode
from torchrl.envs import EnvBase

from autospec.envs.base_specs import set_base_specs
from autospec.envs.edge_task import make_edge_env
from autospec.envs.layouts import MAX_STEP, SIXTEEN_ROOMS, RoomsLayout
from autospec.envs.rooms import RoomsEnv, layout_tensors, rooms_step
from autospec.envs.samplers import RegionSampler
from autospec.specs import EVERYTHING

__all__ = ["TrivialEnv", "UniformPolicy", "main", "numpy_step", "overhead"]


# ---------------------------------------------------------------------- baseline
def numpy_step(state: np.ndarray, action: np.ndarray, gaps: np.ndarray,
               layout: RoomsLayout) -> np.ndarray:
    """One step of one environment with NumPy scalars: the rooms dynamics, written plainly.

    Same rule as :func:`autospec.envs.rooms.rooms_step` (refuse a step whose segment leaves free
    space; check the nearest wall slab per axis), one state ``[2]`` at a time.
    """
    a = np.clip(action, -1.0, 1.0)
    speed = (a[0] + 1.0) * 0.5 * MAX_STEP
    angle = a[1] * math.pi
    end = state + speed * np.array([math.cos(angle), math.sin(angle)])
    p, room, w = layout.period, layout.room_size, layout.wall
    d = end - state
    k = np.floor((state + 1.5 * p - room - w / 2) / p)
    row = gaps[int(k[0]) * (layout.cols + 1) + int(k[1])]
    for axis in (0, 1):
        u = state[axis] - (k[axis] * p + room - p)
        e = u + d[axis]
        if max(u, e) <= 0 or min(u, e) >= w:
            continue  # the segment misses this slab
        other = 1 - axis
        if d[axis] == 0:
            t0, t1 = 0.0, 1.0
        else:
            ta, tb = -u / d[axis], (w - u) / d[axis]
            t0, t1 = max(min(ta, tb), 0.0), min(max(ta, tb), 1.0)
        oa = state[other] + t0 * d[other]
        ob = state[other] + t1 * d[other]
        lo, hi = min(oa, ob), max(oa, ob)
        g = row[4 * axis: 4 * axis + 4]
        if not ((g[0] <= lo and hi <= g[1]) or (g[2] <= lo and hi <= g[3])):
            return state
    return end


def _bench_numpy(layout: RoomsLayout, steps: int, repeats: int, seed: int) -> float:
    gen = torch.Generator().manual_seed(seed)
    gaps = layout_tensors(layout).gaps.numpy()
    actions = (torch.rand(steps, 2, generator=gen, dtype=torch.float64) * 2 - 1).numpy()

    def run() -> None:
        s = np.array([4.0, 4.0])
        for i in range(steps):
            s = numpy_step(s, actions[i], gaps, layout)

    return steps / _best(run, repeats)


# ---------------------------------------------------------------------- torch side
def _best(fn: Callable[[], None], repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _bench_step(layout: RoomsLayout, n: int, steps: int, repeats: int, compiled: bool) -> float:
    env = RoomsEnv(layout, n, seed=0, compile_dynamics=compiled)
    td = env.reset()
    td.set("action", torch.rand(n, 2, generator=env.generator) * 2 - 1)
    for _ in range(3):  # warm-up (and compilation)
        env.step(td)

    def run() -> None:
        for _ in range(steps):
            env.step(td)

    return n * steps / _best(run, repeats)


class UniformPolicy:
    """Uniform random actions in ``[-1, 1]^2`` for ``n`` envs, from its own generator.

    (``env.rollout(policy=None)`` would call ``TransformedEnv.rand_action``, which compares
    the full specs on every step; torchrl's ``RandomPolicy`` samples through the spec. Both
    cost more than the environment at large N, so they would measure the wrong thing.)
    """

    def __init__(self, n: int, seed: int = 0) -> None:
        self.n = n
        self.generator = torch.Generator().manual_seed(seed)

    def __call__(self, td):
        td.set("action", torch.rand(self.n, 2, generator=self.generator) * 2 - 1)
        return td


def _edge_env(layout: RoomsLayout, n: int, horizon: int, compiled: bool):
    base = RoomsEnv(layout, n, seed=0, compile_dynamics=compiled)
    start = RegionSampler(layout.room_centre(0, 0), 2)
    target = layout.room_centre(2, 2)
    safety = EVERYTHING - layout.room_centre(1, 0)
    return make_edge_env(base, target, safety, start, horizon)


def _bench_rollout(layout: RoomsLayout, n: int, steps: int, repeats: int, compiled: bool) -> float:
    env = _edge_env(layout, n, 20, compiled)
    policy = UniformPolicy(n)
    env.rollout(3, policy, break_when_any_done=False)

    def run() -> None:
        env.rollout(steps, policy, break_when_any_done=False)

    return n * steps / _best(run, repeats)


def _bench_collector(layout: RoomsLayout, n: int, steps: int, repeats: int,
                     compiled: bool) -> float:
    from torchrl.collectors import Collector

    env = _edge_env(layout, n, 20, compiled)
    frames = n * steps
    collector = Collector(env, UniformPolicy(n), frames_per_batch=frames,
                          total_frames=frames * (repeats + 1),
                          auto_register_policy_transforms=False)
    times = []
    t0 = time.perf_counter()
    for i, _batch in enumerate(collector):
        t1 = time.perf_counter()
        if i > 0:  # the first batch includes start-up
            times.append(t1 - t0)
        t0 = time.perf_counter()
    collector.shutdown()
    return frames / min(times)


class TrivialEnv(EnvBase):
    """TorchRL's own floor: the rooms env's specs and keys, a step that computes nothing
    (``obs_dim``: the width of ``"observation"``, 2 as in the rooms env)."""

    def __init__(self, n: int, obs_dim: int = 2) -> None:
        super().__init__(batch_size=torch.Size([n]))
        box = Bounded(low=torch.zeros(n, 2), high=torch.ones(n, 2), shape=(n, 2))
        obs = Bounded(low=torch.zeros(n, obs_dim), high=torch.ones(n, obs_dim),
                      shape=(n, obs_dim))
        set_base_specs(self, box.clone(), obs, action_dim=2)
        self._zero, self._obs = torch.zeros(n, 2), torch.zeros(n, obs_dim)
        self._false = torch.zeros(n, 1, dtype=torch.bool)

    def _out(self) -> TensorDict:
        return TensorDict({"state": self._zero, "observation": self._obs,
                           "reward": torch.zeros(self.batch_size[0], 1), "done": self._false,
                           "terminated": self._false}, batch_size=self.batch_size)

    def _reset(self, tensordict=None, **kwargs) -> TensorDict:
        out = self._out()
        del out["reward"]
        return out

    def _step(self, tensordict) -> TensorDict:
        return self._out()

    def _set_seed(self, seed) -> None:
        pass


def _per_call_us(fn: Callable[[], None], calls: int, repeats: int) -> float:
    return _best(lambda: [fn() for _ in range(calls)], repeats) / calls * 1e6


class _OpCounter(TorchDispatchMode):
    """Counts the ATen ops a call dispatches, views apart (they move no data)."""

    def __init__(self) -> None:
        super().__init__()
        self.counts = {"compute": 0, "view": 0}

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        self.counts["view" if func.is_view else "compute"] += 1
        return func(*args, **(kwargs or {}))


def overhead(layout: RoomsLayout, repeats: int, large: int = 8192) -> dict:
    """Microseconds per call at N = 1 of ``env.step`` (rooms eager and compiled, trivial env:
    TorchRL's floor), the edge env's ``step`` and ``step_and_maybe_reset``, the dynamics alone
    (``rooms_step``) and one float64 add; steps/s of the same at N = ``large``; and how many
    ATen ops one eager ``rooms_step`` dispatches (each pays the eager per-op cost)."""
    tables = layout_tensors(layout)
    out: dict = {}
    for n, calls in ((1, 2000), (large, 100)):
        gen = torch.Generator().manual_seed(0)
        action = torch.rand(n, 2, generator=gen) * 2 - 1
        rooms, trivial = RoomsEnv(layout, n, seed=0), TrivialEnv(n)
        compiled = RoomsEnv(layout, n, seed=0, compile_dynamics=True)
        edge = _edge_env(layout, n, 10**6, False)           # no truncation inside the timing
        tds = {}
        for name, env in (("rooms", rooms), ("compiled", compiled), ("trivial", trivial),
                          ("edge", edge)):
            td = env.reset()
            td.set("action", action)
            tds[name] = td
        compiled.step(tds["compiled"])                       # compile outside the timing
        state = rooms.reset()["state"]
        column = state[:, 0].double()
        fns = {"step_rooms": lambda: rooms.step(tds["rooms"]),
               "step_rooms_compiled": lambda: compiled.step(tds["compiled"]),
               "step_trivial": lambda: trivial.step(tds["trivial"]),
               "step_edge": lambda: edge.step(tds["edge"]),
               "step_and_maybe_reset_edge": lambda: edge.step_and_maybe_reset(tds["edge"]),
               "rooms_step_function": lambda: rooms_step(state, action, tables),
               "one_float64_add": lambda: column + 1.0}
        times = {k: _per_call_us(f, calls, repeats) for k, f in fns.items()}
        if n == 1:
            out["N1_us_per_call"] = times
            out["N1_rooms_excess_over_torchrl_us"] = times["step_rooms"] - times["step_trivial"]
            with _OpCounter() as counter:
                rooms_step(state, action, tables)
            out["rooms_step_aten_ops"] = counter.counts
        else:
            out[f"N{n}_steps_per_s"] = {k: n / (v * 1e-6) for k, v in times.items()
                                        if k != "one_float64_add"}
            out[f"N{n}_us_per_call"] = times
    return out


# ---------------------------------------------------------------------- main
def _rate(x: float) -> str:
    for div, unit in ((1e6, "M"), (1e3, "k")):
        if x >= div:
            return f"{x / div:.2f}{unit}"
    return f"{x:.0f}"


def main(argv: list[str] | None = None) -> dict:
    """Run the benchmark, print a table, save JSON; returns the result dict."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 8192])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--budget", type=float, default=2e6,
                    help="env-steps per timed run (steps per run = budget / N, within 20..2000)")
    ap.add_argument("--numpy-steps", type=int, default=10_000)
    ap.add_argument("--compiled", choices=["none", "largest", "all"], default="largest",
                    help="also time the torch.compile-d dynamics (compiles once per N, 5-30 s)")
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1,
                    help="torch intra-op threads (default: all cores). Eager ops only split "
                         "work above 32768 elements, so this matters for the compiled "
                         "dynamics (one fused OpenMP loop) and for N >= 65536")
    ap.add_argument("--out", default="benchmarks/results/envs.json")
    ap.add_argument("--overhead-only", action="store_true",
                    help="only the per-call costs at N = 1 and N = 8192 against a trivial "
                         "env (TorchRL's floor); saved to envs_overhead.json beside --out")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    layout = SIXTEEN_ROOMS
    if args.overhead_only:
        load_before = os.getloadavg()[0]
        timings = overhead(layout, args.repeats)
        result = {"layout": layout.name, "threads": torch.get_num_threads(),
                  "cpu_count": os.cpu_count(),
                  "load_average_1min": {"before": load_before, "after": os.getloadavg()[0]},
                  "torch": torch.__version__, **timings}
        print(json.dumps(result, indent=1))
        out = Path(args.out).with_name("envs_overhead.json")
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=2))
        return result

    numpy_sps = _bench_numpy(layout, args.numpy_steps, args.repeats, 0)
    rows = []
    for n in args.sizes:
        steps = int(min(2000, max(20, args.budget // n)))
        row = {"N": n, "steps_per_run": steps,
               "step": _bench_step(layout, n, steps, args.repeats, False),
               "edge_rollout": _bench_rollout(layout, n, steps, args.repeats, False),
               "collector": _bench_collector(layout, n, min(steps, 200), args.repeats, False)}
        if args.compiled == "all" or (args.compiled == "largest" and n == max(args.sizes)):
            row["step_compiled"] = _bench_step(layout, n, steps, args.repeats, True)
            row["edge_rollout_compiled"] = _bench_rollout(layout, n, steps, args.repeats, True)
            row["collector_compiled"] = _bench_collector(layout, n, min(steps, 200),
                                                          args.repeats, True)
        row["step_vs_numpy"] = row["step"] / numpy_sps
        rows.append(row)

    largest = max(rows, key=lambda r: r["N"])
    best_step = max(largest["step"], largest.get("step_compiled", 0.0))
    best_coll = max(largest["collector"], largest.get("collector_compiled", 0.0))
    result = {
        "layout": layout.name, "threads": torch.get_num_threads(),
        "cpu_count": os.cpu_count(), "load_average_1min": os.getloadavg()[0],
        "machine": platform.machine(), "torch": torch.__version__,
        "numpy_loop_steps_per_s": numpy_sps, "rows": rows,
        "goals": {"N": largest["N"],
                  "bare_step_20M": best_step >= 20e6,
                  "collector_1M": best_coll >= 1e6,
                  "vs_numpy_100x": best_step / numpy_sps >= 100,
                  "best_step": best_step, "best_collector": best_coll,
                  "best_vs_numpy": best_step / numpy_sps},
    }
    cols = ["step", "step_compiled", "edge_rollout", "edge_rollout_compiled", "collector",
            "collector_compiled"]
    print(f"numpy per-step loop (one env): {numpy_sps / 1e3:.1f}k steps/s   "
          f"(threads={result['threads']}, load avg {result['load_average_1min']:.2f} "
          f"on {result['cpu_count']} cores)")
    print("env-steps/s")
    print(f"{'N':>6} " + " ".join(f"{c:>22}" for c in cols) + f" {'step/numpy':>11}")
    for r in rows:
        cells = [f"{_rate(r[c]):>22}" if c in r else f"{'-':>22}" for c in cols]
        print(f"{r['N']:>6} " + " ".join(cells) + f" {r['step_vs_numpy']:>10.1f}x")
    print("goals at N={N} (best of eager/compiled): bare {best_step:.3g}/s >= 20M: "
          "{bare_step_20M}; collector {best_collector:.3g}/s >= 1M: {collector_1M}; "
          "{best_vs_numpy:.0f}x numpy >= 100x: {vs_numpy_100x}".format(**result["goals"]))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
