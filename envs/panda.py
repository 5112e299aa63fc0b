"""panda-gym ``PandaReach-v3`` (PyBullet) as an AutoSpec base env, with an invisible wall.

Each of the ``N`` copies is one ``torchrl.envs.GymEnv("panda_gym:PandaReach-v3")`` (its own
PyBullet client, created by TorchRL's gym wrapper); :class:`PandaEnv` steps them in a Python
loop and batches the results to ``[N, ...]``. PyBullet is per process and runs a few hundred
to ~900 steps/s, so keep ``N`` small. The reach task's own goal, reward, success termination
and 50-step time limit are not used: the AutoSpec edge task supplies targets (regions),
rewards and horizons. A step therefore drives the unwrapped simulator directly —
panda-gym's own end-effector controller (``robot.set_action``: IK towards ``ee + 0.05 * a``,
position control) followed by its 20 physics substeps — because the wall must be checked
between substeps, which the gym ``step`` does not allow.

**State and observation.** ``"state"`` is the end-effector position ``[N, 3]`` (what regions
talk about; panda-gym's ``achieved_goal``). ``"observation"`` is the end-effector position and
velocity ``[N, 6]`` (or the position alone with ``PandaParams(observe_velocity=False)``); the
panda goal and the wall are not observed.

**Workspace.** The displacement an action asks for is clipped so that its target
``ee + 0.05 * a`` stays in ``params.workspace`` (default: the reach task's goal range, the same
box as :class:`~autospec.envs.point3d.Point3DEnv`). The arm can still overshoot the box by a
few millimetres through its dynamics; the target clipping pulls it back.

**Wall mechanism (refusal).** Before a step the positions of the 9 controlled joints are
recorded. After every physics substep (2 ms) the straight segment the end effector moved
along in it (at most ~5 mm, measured over random rollouts) is tested against the wall box
inflated by ``wall_margin``; if it touches it, the step is refused: the joints are reset to the recorded positions with zero velocity (the
arm stands still where the step began, like the point world's refused step, and the end
effector is exactly back at its pre-step position). PyBullet's ``saveState`` /
``restoreState`` would restore the same pose, but ``saveState`` costs ~4 ms, more than a step;
the Reach scene has no other moving body (the goal sphere is a static ghost), so the arm's
joint positions are the whole configuration, and the velocities are zeroed on purpose (a
refused step stops the arm, as it stops the point). Checking substep segments, not where
steps end, matters: one step moves up to ~5 cm, more than a thin wall (a test uses 0.5 mm).
The margin (default 1 mm) keeps end-effector positions strictly outside the wall even after
rounding to float32, so ``!WALL`` robustness stays > 0. A substep that *starts* inside the
margin band (only possible after a start placement) is tested against the true wall only, so
the arm can always move away.

**Start states (IK placement).** A reset puts the arm in panda-gym's neutral pose and then
teleports it with iterated PyBullet inverse kinematics (gripper pointing down, as in
panda-gym's controller) to the sampled end-effector position: up to ``ik_max_rounds`` rounds
of ``calculateInverseKinematics`` + ``resetJointState`` (zero velocities), stopping once the
error is below 1e-5 m. Measured over the workspace (200 random targets and its corners):
every target gets below 1e-5 m within the 10 rounds (all 10 rounds give max 3.7e-6 m, mean
6e-7 m; a single round leaves up to 1.2 cm at the far corners); most need 2-5 rounds. A placement
whose error stays above ``ik_tolerance`` (default 1 mm) raises. The reached position, not the
sampled one, is the returned ``"state"``; ``env.last_placement_error`` holds the errors.
Starting from the neutral pose makes placement depend on the target only (reproducible).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import math
import os
import sys
from dataclasses import dataclass
from collections.abc import Iterator, Mapping
from types import MappingProxyType
from typing import Any, Literal

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Unbounded
from torchrl.envs import EnvBase

from autospec.specs import Box, Region, SpecError
from autospec.specs.spec import Spec

from .base_specs import set_base_specs
from .point3d import (NEUTRAL_EE, PANDA_STEP_SIZE, PANDA_WORKSPACE, Point3DEnv, Point3DParams,
                      _check_xyz_box, _reset_mask, draw_starts_and_sims)
from .samplers import FixedSampler, RegionSampler, StartSampler, StartSamplerSlot

__all__ = [
    "PANDA_ENV_ID", "PandaParams", "PandaEnv", "make_panda_gym_env", "PandaWallTask",
    "panda_wall_task", "make_panda_wall_env", "PANDA_WALL_SPEC",
]

#: The gym id, module-qualified so that gymnasium imports panda_gym (registering it) itself.
PANDA_ENV_ID = "panda_gym:PandaReach-v3"


def _libc_fflush() -> None:
    """Flush C stdio buffers (text PyBullet printed must go to the silenced descriptor)."""
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # pragma: no cover - platform without a C library handle
        pass


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Silence C-level writes to stdout (PyBullet prints its ``argv`` on every connect)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # no real file descriptor (e.g. a notebook)
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), fd)
        yield
    finally:
        sys.stdout.flush()
        _libc_fflush()
        os.dup2(saved, fd)
        os.close(saved)


def make_panda_gym_env() -> Any:
    """One ``torchrl.envs.GymEnv("panda_gym:PandaReach-v3")`` (imports panda_gym here).

    :raises ImportError: with the install hint when ``panda_gym`` / ``pybullet`` are missing.
    """
    try:
        with _quiet_stdout():
            import panda_gym  # noqa: F401  (registers the Panda ids with gymnasium)
    except ImportError as e:  # pragma: no cover - depends on the installation
        raise ImportError(f"PandaEnv needs panda-gym and pybullet ({e}); install them with "
                          f"`pip install -e '.[panda]'`") from e
    from torchrl.envs import GymEnv

    with _quiet_stdout():
        return GymEnv(PANDA_ENV_ID)


@dataclass(frozen=True)
class PandaParams:
    """Configuration of :class:`PandaEnv` (immutable)."""

    workspace: Box = PANDA_WORKSPACE
    """Step targets ``ee + 0.05 * a`` are clipped into this box."""
    wall: Box | None = None
    """The invisible wall the end effector may not touch; ``None``: no wall."""
    wall_margin: float = 1e-3
    """Metres: a substep may not end closer than this to the wall (per axis)."""
    observe_velocity: bool = True
    """``"observation"`` = end-effector position + velocity (6) instead of position (3)."""
    ik_tolerance: float = 1e-3
    """Metres: a start placement farther than this from the sampled position raises."""
    ik_max_rounds: int = 10
    """At most this many IK + teleport rounds per start placement."""

    def __post_init__(self) -> None:
        _check_xyz_box(self.workspace, "PandaParams.workspace")
        if self.wall is not None:
            _check_xyz_box(self.wall, "PandaParams.wall")
        for name in ("wall_margin", "ik_tolerance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise SpecError(f"PandaParams.{name} must be a finite number >= 0, got {v!r}")
        if not (isinstance(self.ik_max_rounds, int) and self.ik_max_rounds >= 1):
            raise SpecError(f"PandaParams.ik_max_rounds must be an int >= 1, got "
                            f"{self.ik_max_rounds!r}")


# ---------------------------------------------------------------------- scalar geometry
def _in_closed_box(p: tuple[float, ...], lo: tuple[float, ...], hi: tuple[float, ...]) -> bool:
    return all(l <= x <= h for x, l, h in zip(p, lo, hi))


def _segment_touches_box(p: tuple[float, ...], q: tuple[float, ...], lo: tuple[float, ...],
                         hi: tuple[float, ...]) -> bool:
    """Slab test on plain floats (same rule as :func:`~autospec.envs.point3d.segment_hits_box`)."""
    enter, leave = -math.inf, math.inf
    for a, b, l, h in zip(p, q, lo, hi):
        d = b - a
        if d == 0.0:
            if a < l or a > h:
                return False
            continue
        t1, t2 = (l - a) / d, (h - a) / d
        if t1 > t2:
            t1, t2 = t2, t1
        enter, leave = max(enter, t1), min(leave, t2)
        if enter > leave:
            return False
    return leave >= 0.0 and enter <= 1.0


class WallTest:
    """Whether the segment of one physics substep touches the wall (the refusal rule).

    A substep is refused when its segment touches the wall inflated by the margin, or, when it
    starts inside that margin band (only possible after a start placement), the true wall.
    """

    def __init__(self, wall: Box, margin: float) -> None:
        self.true = (tuple(wall.lo), tuple(wall.hi))
        self.inflated = (tuple(v - margin for v in wall.lo), tuple(v + margin for v in wall.hi))
        # 1e-9 beyond the inflated box: the slab test's rounding cannot reach that far
        self._separated = (tuple(v - 1e-9 for v in self.inflated[0]),
                           tuple(v + 1e-9 for v in self.inflated[1]))

    def touched_by(self, p: tuple[float, ...], q: tuple[float, ...]) -> bool:
        """Whether the refusal rule refuses the substep from ``p`` to ``q``."""
        # most substeps lie on one side of the wall along some axis: no slab test needed
        for a, b, lo, hi in zip(p, q, *self._separated):
            if (a < lo and b < lo) or (a > hi and b > hi):
                return False
        lo, hi = self.inflated
        if _in_closed_box(p, lo, hi):  # started in the margin band: only the true wall counts
            lo, hi = self.true
        return _segment_touches_box(p, q, lo, hi)


class _BoundClient:
    """A ``BulletClient`` whose pybullet functions are bound to the client id once.

    ``BulletClient.__getattr__`` builds a new ``functools.partial`` on every attribute access
    (~3 us), and one arm step makes ~50 of them (panda-gym's controller included); this keeps
    each partial after its first use. The calls themselves are unchanged.
    """

    def __init__(self, client: Any) -> None:
        self._inner = client

    def __getattr__(self, name: str) -> Any:
        value = getattr(self._inner, name)
        if isinstance(value, functools.partial) and name != "disconnect":
            self.__dict__[name] = value
        return value


SIM_STATE_DIM = 18
"""``"sim_state"``: the 9 controlled joints' positions, then their velocities"""


class _PandaCopy:
    """One PandaReach simulator: stepping with the wall, IK placement, read-outs."""

    def __init__(self, params: PandaParams) -> None:
        self.gym_env = make_panda_gym_env()
        self.raw = self.gym_env._env.unwrapped  # panda_gym.envs.core.RobotTaskEnv
        self.sim = self.raw.sim
        self.robot = self.raw.robot
        self.client = _BoundClient(self.sim.physics_client)
        self.sim.physics_client = self.client   # panda-gym's controller calls through it too
        self.body = self.sim._bodies_idx[self.robot.body_name]
        self.joints = [int(j) for j in self.robot.joint_indices]  # 7 arm + 2 finger joints
        self.arm_joints = self.joints[:7]
        self.ee_link = int(self.robot.ee_link)
        self.n_substeps = int(self.sim.n_substeps)
        # sorted contact pairs: otherwise their order follows memory addresses and the same
        # seed and actions give different trajectories once the arm touches the table
        self.client.setPhysicsEngineParameter(deterministicOverlappingPairs=1)
        self.params = params
        self.ws_lo = np.asarray(params.workspace.lo)
        self.ws_hi = np.asarray(params.workspace.hi)
        self.wall = None if params.wall is None else WallTest(params.wall, params.wall_margin)

    # -------------------------------------------------------------- read-outs
    def ee(self) -> tuple[float, float, float]:
        """End-effector position (panda-gym's ``get_ee_position``), valid after a teleport."""
        return self.client.getLinkState(self.body, self.ee_link,
                                        computeForwardKinematics=True)[0]

    def _ee_after_physics(self) -> tuple[float, float, float]:
        """End-effector position right after ``stepSimulation`` (no forward kinematics needed)."""
        return self.client.getLinkState(self.body, self.ee_link)[0]

    def ee_position_velocity(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """End-effector position and linear velocity (world frame)."""
        ls = self.client.getLinkState(self.body, self.ee_link, computeLinkVelocity=True,
                                      computeForwardKinematics=True)
        return ls[0], ls[6]

    # -------------------------------------------------------------- dynamics
    def step(self, action: np.ndarray) -> bool:
        """One env step; returns whether the wall refused it."""
        a = np.clip(action.astype(np.float64), -1.0, 1.0)
        ee0 = self.ee()
        ee0_np = np.asarray(ee0)
        target = np.clip(ee0_np + PANDA_STEP_SIZE * a, self.ws_lo, self.ws_hi)
        a = (target - ee0_np) / PANDA_STEP_SIZE
        if self.wall is None:
            self.robot.set_action(a)
            self.sim.step()
            return False
        q0 = [s[0] for s in self.client.getJointStates(self.body, self.joints)]
        self.robot.set_action(a)
        prev = ee0
        for _ in range(self.n_substeps):
            self.client.stepSimulation()
            cur = self._ee_after_physics()
            if self.wall.touched_by(prev, cur):
                self._set_joints(self.joints, q0)
                return True
            prev = cur
        return False

    def sim_state(self) -> list[float]:
        """The arm's joint positions then velocities (9 + 9): with :meth:`restore`, all that
        moves in the Reach scene."""
        states = self.client.getJointStates(self.body, self.joints)
        return [s[0] for s in states] + [s[1] for s in states]

    def restore(self, sim: np.ndarray) -> None:
        """Put the arm exactly in a :meth:`sim_state` (positions and velocities)."""
        k = len(self.joints)
        for j, q, v in zip(self.joints, sim[:k], sim[k:]):
            self.client.resetJointState(self.body, j, float(q), float(v))

    def _set_joints(self, joints: list[int], angles: list[float]) -> None:
        for j, q in zip(joints, angles):
            self.client.resetJointState(self.body, j, float(q), 0.0)

    def place(self, target: np.ndarray) -> float:
        """Teleport the end effector to ``target`` (neutral pose + iterated IK); the error."""
        self._set_joints(self.joints, list(self.robot.neutral_joint_values))
        goal = [float(v) for v in target]
        err = float(np.linalg.norm(np.asarray(self.ee()) - target))
        for _ in range(self.params.ik_max_rounds):
            if err < 1e-5:
                break
            q = self.client.calculateInverseKinematics(
                self.body, self.ee_link, goal, [1.0, 0.0, 0.0, 0.0],
                maxNumIterations=100, residualThreshold=1e-6)
            self._set_joints(self.arm_joints, list(q[:7]))
            err = float(np.linalg.norm(np.asarray(self.ee()) - target))
        return err

    def close(self) -> None:
        self.gym_env.close()


class PandaEnv(StartSamplerSlot, EnvBase):
    """``N`` PandaReach simulators with an invisible wall; follows the base-env contract.

    Keys: ``"state"`` float32 ``[N, 3]`` (end-effector position), ``"observation"`` float32
    ``[N, 6]`` (position, velocity) or ``[N, 3]``, ``"action"`` in ``[-1, 1]^3`` (end-effector
    displacement, x 0.05 m), ``"reward"`` (always 0), ``"done"`` / ``"terminated"`` (always
    false). See the module docstring for the wall and the start-placement mechanisms.

    :param num_envs: ``N``, the number of simulators (each ~0.5 s to create, stepped in turn).
    :param params: workspace, wall and placement settings.
    :param start_sampler: ``(n, generator) -> Tensor[n, 3]`` of end-effector positions;
        default: panda-gym's neutral end-effector position.
    :param seed: seed of :attr:`generator`.
    :param device: where the returned tensors, :attr:`generator` and the specs live (the
        simulators themselves run on the CPU).
    """

    state_dim: int = 3

    def __init__(self, num_envs: int = 1, params: PandaParams | None = None, *,
                 start_sampler: StartSampler | None = None, seed: int = 0,
                 device: torch.device | str = "cpu") -> None:
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"PandaEnv: num_envs must be a positive int, got {num_envs!r}")
        if num_envs > MAX_PANDA_ENVS:
            raise ValueError(
                f"PandaEnv: {num_envs} copies asked for, at most {MAX_PANDA_ENVS}: every copy is "
                f"its own PyBullet simulator (~90 MB), so 256 of them fill 24 GB. Lower the "
                f"batch ([search] eval_episodes / final_episodes, [train] num_envs / "
                f"early_stop_check) or use "
                f"kind = \"point3d\"")
        super().__init__(batch_size=torch.Size([num_envs]), device=device)
        self.params = params if params is not None else PandaParams()
        self.num_envs = num_envs
        self.observation_dim = 6 if self.params.observe_velocity else 3
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)
        self._sampler: StartSampler = FixedSampler(torch.tensor(NEUTRAL_EE))
        if start_sampler is not None:
            self.set_start_sampler(start_sampler)
        self._copies: list[_PandaCopy] = []
        try:
            for _ in range(num_envs):
                self._copies.append(_PandaCopy(self.params))
        except BaseException:
            for c in self._copies:
                c.close()
            raise
        #: Per row, the distance (m) between the sampled and the reached start of the last reset.
        self.last_placement_error = torch.zeros(num_envs, dtype=torch.float64)
        #: Per row, whether the wall refused the last step.
        self.last_refused = torch.zeros(num_envs, dtype=torch.bool)
        self._make_specs()

    # ------------------------------------------------------------------ contract
    @property
    def gym_envs(self) -> list[Any]:
        """The underlying ``torchrl.envs.GymEnv`` of each row."""
        return [c.gym_env for c in self._copies]

    # ------------------------------------------------------------------ torchrl
    def _make_specs(self) -> None:
        n = self.num_envs
        set_base_specs(self, Unbounded(shape=(n, 3), dtype=torch.float32),
                       Unbounded(shape=(n, self.observation_dim), dtype=torch.float32),
                       action_dim=3)
        self.observation_spec["sim_state"] = Unbounded(shape=(n, SIM_STATE_DIM),
                                                       dtype=torch.float32, device=self.device)

    def _read(self) -> dict[str, torch.Tensor]:
        pv = torch.tensor([c.ee_position_velocity() for c in self._copies], dtype=torch.float32)
        pos = pv[:, 0].contiguous()
        obs = pv.flatten(1) if self.params.observe_velocity else pos.clone()
        n, device = self.num_envs, self.device
        sim = torch.tensor([c.sim_state() for c in self._copies], dtype=torch.float32)
        return {"state": pos.to(device), "observation": obs.to(device),
                "sim_state": sim.to(device),
                "done": torch.zeros(n, 1, dtype=torch.bool, device=device),
                "terminated": torch.zeros(n, 1, dtype=torch.bool, device=device)}

    def _check_starts(self, starts: torch.Tensor) -> None:
        wall = self.params.wall
        if wall is None:
            return
        lo, hi = tuple(wall.lo), tuple(wall.hi)
        for s in starts.tolist():
            if _in_closed_box(tuple(s), lo, hi):
                raise SpecError(f"PandaEnv: start state {s} lies in the wall {wall.describe()} "
                                f"(closed box)")

    def _reset(self, tensordict: TensorDictBase | None, **kwargs) -> TensorDictBase:
        mask = _reset_mask(tensordict, self.num_envs)               # on the CPU, as PyBullet
        rows = mask.nonzero().flatten().tolist()
        if rows:
            starts, sims = draw_starts_and_sims(self._sampler, len(rows), self.generator, 3,
                                                "PandaEnv")
            self._check_starts(starts)
            errors = self.last_placement_error.clone()
            for i, (row, start) in enumerate(zip(rows, starts.to("cpu", torch.float64).numpy())):
                if sims is not None and bool(torch.isfinite(sims[i]).all()):
                    self._copies[row].restore(sims[i].to("cpu", torch.float64).numpy())
                    errors[row] = 0.0                   # exactly where an episode ended
                    continue
                err = self._copies[row].place(start)
                if err > self.params.ik_tolerance:
                    raise SpecError(
                        f"PandaEnv: cannot place the end effector at start state "
                        f"{start.tolist()}: inverse kinematics got within {err:.4g} m, more "
                        f"than ik_tolerance={self.params.ik_tolerance} m (is it reachable?)")
                errors[row] = err
            self.last_placement_error = errors
            refused = self.last_refused.clone()
            refused[mask] = False
            self.last_refused = refused
        return TensorDict(self._read(), batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.get("action").detach().to("cpu", torch.float64).numpy()
        self.last_refused = torch.tensor([c.step(a) for c, a in zip(self._copies, actions)],
                                         dtype=torch.bool)
        out = self._read()
        out["reward"] = torch.zeros(self.num_envs, 1, device=self.device)
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            self.generator.seed()
        else:
            self.generator.manual_seed(int(seed))

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Disconnect every PyBullet client."""
        for c in getattr(self, "_copies", []):
            c.close()
        self._copies = []
        super().close(raise_if_closed=raise_if_closed)


# ---------------------------------------------------------------------- panda_wall (Fig. 5)
MAX_PANDA_ENVS = 128
"""Most PyBullet copies one :class:`PandaEnv` may hold (each is a simulator of ~90 MB)."""

#: ``(achieve RED ensuring !WALL); (achieve GREEN ensuring !WALL)``
PANDA_WALL_SPEC = "(achieve RED ensuring !WALL); (achieve GREEN ensuring !WALL)"


@dataclass(frozen=True)
class PandaWallTask:
    """The regions and the specification of the ``panda_wall`` experiment (paper, Fig. 5)."""

    regions: Mapping[str, Region]
    """``RED``, ``GREEN``, ``WALL`` (the names the spec text uses), all over ``(x, y, z)``;
    a read-only mapping."""
    spec_text: str
    """:data:`PANDA_WALL_SPEC`."""
    start: Box
    """Where episodes of the first edge begin (around panda-gym's neutral EE position)."""
    workspace: Box
    """The box step targets are clipped into (both worlds)."""

    def spec(self) -> Spec:
        """The parsed specification (``parse(spec_text, regions)``)."""
        from autospec.specs.text import parse

        return parse(self.spec_text, self.regions, source="panda_wall")


def panda_wall_task() -> PandaWallTask:
    """The built-in ``panda_wall`` geometry: reach RED, then GREEN, never touching WALL.

    These are the defaults of arm scenarios; a scenario file may replace the wall
    (``[env] wall``) and START/RED/GREEN (``[regions]``), as the shipped
    ``autospec/scenarios/panda_wall.toml`` does (a side gap in the wall, where plain DiRL
    fails; with this default geometry DiRL already succeeds).

    Coordinates (metres, panda-gym world frame; robot base at ``x = -0.6``; the workspace is
    the reach task's goal range ``[-0.15, 0.15]^2 x [0, 0.3]``):

    * ``START`` ``[0.02, 0.06] x [-0.02, 0.02] x [0.18, 0.22]``: around the neutral EE
      position ``(0.038, 0, 0.197)``.
    * ``WALL`` ``[-0.3, 0.3] x [0.05, 0.07] x [0.10, 0.45]``: a 2 cm slab across the whole
      workspace width at ``y in [0.05, 0.07]``, from ``z = 0.10`` to above the workspace; the
      only way to the far side (``y > 0.07``) is underneath it (``z < 0.10``). It extends past
      the workspace so that neither overshoot nor clipping lets the arm go round it.
    * ``RED`` ``[-0.06, 0.10] x [0.08, 0.14] x [0.02, 0.28]``: just behind the wall. Its part
      above the wall's lower edge (``z > 0.10``, 2/3 of it) is *behind the wall*: the straight
      line from START to RED's nearest face runs into WALL, so a policy that follows the
      region's robustness gets stuck. Successful rollouts pass under the wall and enter RED
      through its lower part; ReachRefine's hull of those entry states drops the part behind
      the wall.
    * ``GREEN`` ``[-0.14, -0.06] x [-0.12, -0.04] x [0.02, 0.12]``: back on the start side,
      low: from RED the arm must pass under the wall again; RED states near the gap are the
      good approach states (PastRefine's choice).
    """
    regions: dict[str, Region] = {
        "RED": Box((-0.06, 0.08, 0.02), (0.10, 0.14, 0.28)),
        "GREEN": Box((-0.14, -0.12, 0.02), (-0.06, -0.04, 0.12)),
        "WALL": Box((-0.3, 0.05, 0.10), (0.3, 0.07, 0.45)),
    }
    return PandaWallTask(regions=MappingProxyType(regions), spec_text=PANDA_WALL_SPEC,
                         start=Box((0.02, -0.02, 0.18), (0.06, 0.02, 0.22)),
                         workspace=PANDA_WORKSPACE)


def make_panda_wall_env(num_envs: int = 1, *,
                        backend: Literal["pybullet", "point3d"] = "pybullet",
                        seed: int = 0, wall: Box | None = None,
                        device: torch.device | str = "cpu") -> PandaEnv | Point3DEnv:
    """The base env of ``panda_wall``: WALL installed, starts uniform over ``START``.

    :param num_envs: batch size (keep it small for ``"pybullet"``).
    :param backend: ``"pybullet"`` for the real :class:`PandaEnv`, ``"point3d"`` for the cheap
        :class:`~autospec.envs.point3d.Point3DEnv` with the same geometry (tests, debugging).
    :param seed: seed of the env's generator.
    :param device: the env's device.
    :param wall: the invisible wall (default: the task's ``WALL``).
    """
    task = panda_wall_task()
    if wall is None:
        wall = task.regions["WALL"]
    if not isinstance(wall, Box):
        raise TypeError(f"make_panda_wall_env: the wall must be a Box, got {type(wall).__name__}")
    sampler = RegionSampler(task.start, 3)
    if backend == "pybullet":
        return PandaEnv(num_envs, PandaParams(workspace=task.workspace, wall=wall),
                        start_sampler=sampler, seed=seed, device=device)
    if backend == "point3d":
        return Point3DEnv(num_envs, Point3DParams(workspace=task.workspace, wall=wall),
                          start_sampler=sampler, seed=seed, device=device)
    raise ValueError(f"make_panda_wall_env: unknown backend {backend!r} (expected 'pybullet' "
                     f"or 'point3d')")
