"""A Franka arm (FR3 or Panda) behind the ``Robot`` protocol, through franky (extra ``franka``).

``pip install "incremp[franka]"`` installs `franky-control <https://pypi.org/project/franky-control/>`_
(imported as ``franky``; the PyPI package called ``franky`` is unrelated). franky is imported
only when a :class:`FrankaRobot` connects, so the rest of incremp installs and imports without it.

The two calls of the teaching loop (Fig. 2):

* :meth:`FrankaRobot.track` runs franky's client-side **joint impedance controller** along
  ``tau_D``: every 1 ms control cycle it commands ``K (q_D - q) + D (qdot_D - qdot) + c(q, qdot)``
  (Coriolis compensation; the robot adds gravity itself). At the robot's 1 kHz rate it records the
  joint trajectory ``tau_R``, the torques the robot reports having **applied** (``tau_J_d``:
  the commands after libfranka's low-pass filter, held where a command came late) as ``u_R``,
  and the **measured** link-side torques ``tau_J``.
* :meth:`FrankaRobot.replay` sends ``u_R`` feedforward as a **torque motion** (stiffness,
  damping and filter off) from the same start, and records what the arm did (``tau_HR``). A
  person pushing the arm meanwhile is what the paper's person did; nothing in the adapter
  prevents it beyond the deviation bound. A simulated teacher's disturbance is a force (N, base
  frame) at the end effector, applied through the Jacobian as ``J_v(q)^T f``.

Torque convention: a Franka's commanded torques exclude gravity, so every profile this adapter
records is tagged ``"gravity_excluded"`` and a profile of another convention (e.g. MuJoCo's
``"total"``) is refused by :meth:`~FrankaRobot.replay`.

Both calls run as one franky torque motion in three phases (see ``docs/robots.md``): check the
motion against the :class:`SafetyLimits` (nothing moves if it violates one) and the alignment
bound ``max_approach``; the **approach**, a minimum-jerk path from where the arm is to the start
tracked by the impedance controller at ``approach_speed`` times the velocity/acceleration limits;
the **settle**, a stiff hold at the start for ``settle_time`` so that track and replay leave from
the same state; the **movement**. Every cycle of every phase, a :class:`MotionMonitor` checks
the stop signal (raised by a button or a :class:`~incremp.teaching.safety.Deadman`), the
measured positions and velocities, the torque about to be sent and its rate, the contact
estimates, the workspace box and (during a replay) the deviation from the tracked run; if one
trips, the arm is braked by a damping-only law in the next cycle, the motion is ended with
franky's ``TorqueStopMotion`` and :class:`MotionStopped` is raised with the data recorded so far.
A refused connection, a robot in a reflex/error state (see :meth:`FrankaRobot.status` and
:meth:`FrankaRobot.recover`), or a connection lost mid-motion raise
:class:`RobotConnectionError` / :class:`RobotFaultError`, which also carry what was recorded.
The FR3/Panda presets :func:`fr3_limits` / :func:`panda_limits` carry Franka's documented limits.

Tested against `franky-sim <https://pypi.org/project/franky-sim/>`_, which simulates an FR3 in
MuJoCo and speaks libfranka's network protocol: ``franky-sim -s mujoco`` listens on port 1337 of
127.0.0.1 (or the next free 127.x.y.z, printed) and the client connects with
``RealtimeConfig.Ignore`` on a kernel without real-time support (``realtime=False`` here).
See ``docs/robots.md`` for the measured tracking and replay accuracy.
"""

from __future__ import annotations

import contextlib
import gc
import importlib
import threading
import time
import weakref
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from incremp.errors import (
    MotionStopped,
    NonFiniteError,
    RobotConnectionError,
    RobotError,
    RobotFaultError,
    SafetyError,
    ShapeError,
)
from incremp.teaching.minjerk import minimum_jerk
from incremp.teaching.protocols import CommandProfile, Execution, Observation, Teacher, Trajectory
from incremp.teaching.safety import (
    Deadman,
    DeviationMonitor,
    MotionMonitor,
    SafetyLimits,
    StopSignal,
    Workspace,
    check_alignment,
    check_commands,
    check_convention,
    check_trajectory,
)

#: libfranka's control period (s): one command per 1 kHz cycle.
CONTROL_PERIOD = 0.001
#: The torque convention of every profile recorded (and the only one replayed) by a Franka.
CONVENTION = "gravity_excluded"
#: Joint stiffness of the tracking controller (Nm/rad); libfranka's joint impedance example uses
#: these values.
DEFAULT_STIFFNESS = (600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0)
N_JOINTS = 7

_OK_MODES = ("Idle",)
#: libfranka's kMaxCutoffFrequency: a command low-pass filter at this cutoff is disabled.
_NO_FILTER = 1000.0
#: How long franky's TorqueStopMotion blends the last torque into its damping law (s); the
#: callback's own brake has already slowed the arm, so a short ramp ends the motion quickly
#: (franky's default 0.2 s would keep track/replay from returning for that long).
STOP_RAMP = 0.02
#: The arm counts as at rest after a stop once every joint is slower than this (rad/s):
#: franky's TorqueStopMotion ends the motion there (``MotionStopped.braking_time`` runs to it).
REST_SPEED = 0.02
#: A control cycle arriving this long (s) after the previous one stops the motion: nothing was
#: checked in between. 50 ms tolerates a loaded workstation without a real-time kernel (25 ms
#: gaps were seen on franky-sim under a load average of 10 on 2 cores) while bounding the
#: unchecked travel (at most 0.13 rad at the FR3's 2.62 rad/s).
MAX_CYCLE_GAP = 0.05

# ---------------------------------------------------------------------------- robot presets
# FR3 numbers: Franka's "Robot and interface specifications", section "Limits for Franka
# Research 3" (https://frankaemika.github.io/docs/control_parameters.html): positions as in
# mujoco_menagerie's / franky-sim's fr3.xml, velocities and efforts as in franka_description's
# robots/fr3/joint_limits.yaml, and libfranka's FR3 include/franka/rate_limiting.h (acceleration
# 10 rad/s^2, jerk 5000 rad/s^3, torque rate 1000 Nm/s on every joint).
FR3_POSITION_LOWER = (-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159)
FR3_POSITION_UPPER = (2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159)
FR3_VELOCITY = (2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26)
FR3_ACCELERATION = (10.0,) * 7
FR3_JERK = (5000.0,) * 7
FR3_TORQUE = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
FR3_TORQUE_RATE = (1000.0,) * 7
# Panda (FER): libfranka 0.9's rate_limiting.h and the "Limits for Panda" table.
PANDA_POSITION_LOWER = (-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973)
PANDA_POSITION_UPPER = (2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973)
PANDA_VELOCITY = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)
PANDA_ACCELERATION = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)
PANDA_JERK = (7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0)
# incremp's own choices (not Franka's numbers): stop on a contact below the collision reflex
# thresholds the adapter sets (20 Nm, 30 N), keep the hand above a table at z = 0.05 m and within
# the FR3's 855 mm reach, and stay 0.05 rad inside every joint limit.
CONTACT_FORCE = 25.0
CONTACT_TORQUE = (15.0, 15.0, 15.0, 15.0, 8.0, 8.0, 8.0)
WORKSPACE = Workspace((-0.855, -0.855, 0.05), (0.855, 0.855, 1.2))
JOINT_MARGIN = 0.05


def _preset(lower, upper, velocity, acceleration, jerk, *, margin, max_deviation, workspace,
            external_force, external_torque) -> SafetyLimits:
    if not 0 <= margin < 0.5:
        raise ValueError(f"the joint margin must lie in [0, 0.5) rad, got {margin!r}")
    return SafetyLimits(
        position_lower=np.array(lower) + margin, position_upper=np.array(upper) - margin,
        velocity=velocity, acceleration=acceleration, jerk=jerk, torque=FR3_TORQUE,
        torque_rate=FR3_TORQUE_RATE, external_torque=external_torque,
        external_force=external_force, workspace=workspace, max_deviation=max_deviation,
    )


def fr3_limits(
    *,
    max_deviation: float | ArrayLike | None = 0.3,
    margin: float = JOINT_MARGIN,
    workspace: Workspace | None = WORKSPACE,
    external_force: float | None = CONTACT_FORCE,
    external_torque: ArrayLike | None = CONTACT_TORQUE,
) -> SafetyLimits:
    """The Franka Research 3's limits (sources above), plus incremp's contact/workspace stops.

    Positions are the datasheet's shrunk by ``margin`` on each side; velocity, acceleration,
    jerk, torque and torque rate are the datasheet's. The torque rate is checked on profiles
    before a replay and between the torques sent in consecutive cycles (libfranka's necessary
    condition on ``dtau_J_d``).

    Args:
        max_deviation: the replay deviation bound in rad (not a hardware limit; 0.3 rad lets a
            person push the arm by hand while stopping a runaway replay).
        margin: joint margin (rad) inside the position limits.
        workspace: the end-effector box (m, base frame), ``None`` for none.
        external_force: contact force (N) at the end effector that stops a motion.
        external_torque: ``(7,)`` estimated external joint torques (Nm) that stop a motion.
    """
    return _preset(FR3_POSITION_LOWER, FR3_POSITION_UPPER, FR3_VELOCITY, FR3_ACCELERATION,
                   FR3_JERK, margin=margin, max_deviation=max_deviation, workspace=workspace,
                   external_force=external_force, external_torque=external_torque)


def panda_limits(
    *,
    max_deviation: float | ArrayLike | None = 0.3,
    margin: float = JOINT_MARGIN,
    workspace: Workspace | None = WORKSPACE,
    external_force: float | None = CONTACT_FORCE,
    external_torque: ArrayLike | None = CONTACT_TORQUE,
) -> SafetyLimits:
    """The Franka Emika Panda's limits (libfranka 0.9), as :func:`fr3_limits` otherwise."""
    return _preset(PANDA_POSITION_LOWER, PANDA_POSITION_UPPER, PANDA_VELOCITY,
                   PANDA_ACCELERATION, PANDA_JERK, margin=margin, max_deviation=max_deviation,
                   workspace=workspace, external_force=external_force,
                   external_torque=external_torque)


@dataclass(frozen=True)
class RobotStatus:
    """What the robot reports about itself (for the page's error banner and Recover button).

    Attributes:
        mode: the robot's mode (``"Idle"``, ``"Move"``, ``"Reflex"``, ``"UserStopped"``, ...).
        errors: its active error flags as text (empty when there are none).
        ready: whether a motion may start now (idle, no errors).
        message: a sentence for a person, saying what to do.
    """

    mode: str
    errors: str
    ready: bool
    message: str


_MODE_TEXT = {
    "Reflex": "is in a reflex (it stopped itself, e.g. after a collision or a limit)",
    "UserStopped": "is user-stopped (release the external enabling/stop button)",
    "Guiding": "is in guiding mode (release the guiding buttons)",
    "AutomaticErrorRecovery": "is recovering from an error",
    "Move": "is already moving under another controller",
}


#: A simulated FR3 for MuJoCo (for people without a Franka): kinematics and inertials of
#: mujoco_menagerie's franka_fr3 as franky-sim ships it; see assets/fr3/README.md.
FR3_MJCF = Path(__file__).resolve().parent / "assets" / "fr3" / "fr3.xml"
FR3_JOINTS = tuple(f"fr3_joint{i}" for i in range(1, 8))
FR3_ACTUATORS = tuple(f"fr3_motor{i}" for i in range(1, 8))


def fr3_mujoco_options(**overrides: Any) -> dict[str, Any]:
    """Keyword arguments for ``MujocoRobot(FR3_MJCF, **fr3_mujoco_options())``.

    The simulated FR3 tracks with the Franka adapter's joint stiffness (:data:`DEFAULT_STIFFNESS`,
    critically damped for unit inertia as franky does) from franky-sim's ready pose
    (:func:`default_start`), the person pushing the tool centre point (site ``"ee"``).
    """
    kp = np.array(DEFAULT_STIFFNESS)
    options: dict[str, Any] = {
        "joints": FR3_JOINTS,
        "actuators": FR3_ACTUATORS,
        "site": "ee",
        "kp": kp,
        "kd": 2.0 * np.sqrt(kp),
        "initial": dict(zip(FR3_JOINTS, default_start().tolist(), strict=True)),
    }
    options.update(overrides)
    return options


def import_franky() -> ModuleType:
    """Import franky (PyPI ``franky-control``) or raise ``ImportError`` saying how to install it."""
    try:
        franky = importlib.import_module("franky")
    except ImportError as e:
        raise ImportError(
            "the Franka adapter needs franky-control >= 2.0: pip install 'incremp[franka]' "
            "(the PyPI package is 'franky-control'; 'franky' on PyPI is an unrelated package)"
        ) from e
    if not hasattr(franky, "JointImpedanceTrackingMotion"):
        raise ImportError(
            "the imported 'franky' module has no JointImpedanceTrackingMotion; the Franka adapter "
            "needs franky-control >= 2.0 (pip install 'franky-control>=2.0'), not the unrelated "
            f"PyPI package 'franky' (found {getattr(franky, '__file__', franky)!r})"
        )
    return franky


@dataclass(frozen=True)
class Recording:
    """One run at the robot's rate (1 kHz), as received from the control loop.

    Attributes:
        kind: ``"track"`` or ``"replay"``.
        t: ``(n,)`` time since the start of the movement (s).
        q: ``(n, 7)`` measured joint positions (rad).
        qdot: ``(n, 7)`` measured joint velocities (rad/s).
        tau_commanded: ``(n, 7)`` torques the robot applied in each cycle, as it reports them
            (``tau_J_d`` of the next cycle; Nm, gravity excluded). This is ``u_R``: a replay
            sends exactly these.
        tau_sent: ``(n, 7)`` torques the adapter's controller computed in each cycle; they
            differ from ``tau_commanded`` by libfranka's low-pass filter (during a track) and
            where a command came late (the robot then keeps the previous one).
        tau_measured: ``(n, 7)`` measured link-side torques ``tau_J`` (Nm, gravity included).
        ee: ``(n, 3)`` end-effector position in the base frame (m).
        external_force: ``(n, 3)`` the robot's estimate of the external force at the end
            effector (N, base frame): a person's push on a real arm.
        push: ``(n, 3)`` the simulated teacher's force returned in each cycle (N; applied from
            the next cycle on), zeros without a teacher.
        missed: ``(n,)`` True where no control cycle was received (values interpolated).
    """

    kind: str
    t: NDArray[np.float64]
    q: NDArray[np.float64]
    qdot: NDArray[np.float64]
    tau_commanded: NDArray[np.float64]
    tau_sent: NDArray[np.float64]
    tau_measured: NDArray[np.float64]
    ee: NDArray[np.float64]
    external_force: NDArray[np.float64]
    push: NDArray[np.float64]
    missed: NDArray[np.bool_]

    @property
    def n_steps(self) -> int:
        """Number of control cycles recorded."""
        return self.t.shape[0]


class LiveState:
    """The arm's latest measured state, for a page that draws it while a motion runs.

    The control callback makes a new one every 1 ms cycle and publishes it by swapping one
    reference (:meth:`FrankaRobot.live_state` reads it): the object is never changed after it
    is made, a reference assignment is atomic in CPython, so a reader in another thread always
    sees one whole cycle's state and the 1 kHz loop never waits for a lock.

    Attributes:
        time: ``time.monotonic()`` when it was recorded (s).
        phase: ``"approach"``, ``"settle"``, ``"track"``, ``"replay"`` or ``"move_to_start"``
            while a motion runs; ``"idle"`` when read between motions.
        step: the movement's control cycle (negative during the approach and the settle).
        q: ``(7,)`` measured joint positions (rad).
        dq: ``(7,)`` measured joint velocities (rad/s).
        ee: ``(3,)`` end-effector position (m, base frame).
        external_force: ``(3,)`` the robot's estimate of the external force at the end effector
            (``O_F_ext_hat_K``, N, base frame): a person's push on a real arm.
        push: ``(3,)`` a simulated teacher's force in this cycle (N; zeros without one).
        stopping: whether a check tripped and the arm is being braked.
    """

    __slots__ = ("time", "phase", "step", "q", "dq", "ee", "external_force", "push", "stopping")

    def __init__(self, time, phase, step, q, dq, ee, external_force, push, stopping=False):
        self.time, self.phase, self.step = time, phase, step
        self.q, self.dq, self.ee = q, dq, ee
        self.external_force, self.push, self.stopping = external_force, push, stopping

    def __repr__(self) -> str:
        return f"LiveState(phase={self.phase!r}, step={self.step}, q={np.round(self.q, 4)})"


@dataclass
class _TrackedRun:
    profile: weakref.ref
    start: NDArray[np.float64]
    q: NDArray[np.float64]
    u: NDArray[np.float64]


class _Buffers:
    """Preallocated per-cycle arrays filled by the control callback.

    One cycle more than the movement is kept: the robot reports the torque it applied in a
    cycle (``tau_J_d``) in the next cycle's state.
    """

    def __init__(self, n: int):
        self.n = n
        size = n + 1
        self.q = np.zeros((size, N_JOINTS))
        self.dq = np.zeros((size, N_JOINTS))
        self.sent = np.zeros((size, N_JOINTS))
        self.tau_d = np.zeros((size, N_JOINTS))
        self.tau = np.zeros((size, N_JOINTS))
        self.ee = np.zeros((size, 3))
        self.fext = np.zeros((size, 3))
        self.push = np.zeros((size, 3))
        self.seen = np.zeros(size, dtype=bool)
        #: the latest movement step the control loop reached (-1: none yet)
        self.reached = -1

    def recording(self, kind: str) -> Recording | None:
        """The movement's cycles with missed ones filled in; None if fewer than 2 were seen.

        Measured signals of a missed cycle are interpolated linearly (from the cycle after the
        movement, too, which only reports the last applied torque). The applied torque of
        cycle ``i`` is the robot's ``tau_J_d`` in cycle ``i + 1``; where that state was missed
        the robot kept the previous torque, so it is held. A movement whose control loop went
        past its last cycle (:attr:`reached`) is complete even if that cycle's state was
        missed (without a real-time kernel any cycle may be): it is not cut short.
        """
        n = self.n
        idx = np.flatnonzero(self.seen[:n])
        if idx.size < 2:
            return None
        m = n if self.reached >= n - 1 else int(idx[-1]) + 1
        idx = np.flatnonzero(self.seen[:m + 1])  # the cycle after the movement, if seen
        steps = np.arange(m)
        missing = ~self.seen[:m]
        arrays = []
        for a in (self.q, self.dq, self.sent, self.tau, self.ee, self.fext, self.push):
            b = a[:m].copy()
            if missing.any():
                for j in range(b.shape[1]):
                    b[missing, j] = np.interp(steps[missing], idx, a[idx, j])
            arrays.append(b)
        q, dq, sent, tau, ee, fext, push = arrays
        applied = np.empty_like(sent)
        reported = self.seen[1:m + 1]
        for i in range(m):
            if reported[i]:
                applied[i] = self.tau_d[i + 1]
            elif 0 < i < m - 1:
                applied[i] = applied[i - 1]
            else:  # the first cycle, or the last one of an interrupted run
                applied[i] = sent[i]
        return Recording(kind, steps * CONTROL_PERIOD, q, dq, applied, sent, tau, ee, fext,
                         push, missing.copy())


@dataclass
class _Plan:
    """One movement: what it is, where it starts, what it sends."""

    kind: str  # "track", "replay" or "approach" (move_to_start)
    start: NDArray[np.float64]
    decimation: int  # the movement's sample time in control periods (for .partial)
    q_ref: NDArray[np.float64] | None = None
    dq_ref: NDArray[np.float64] | None = None
    u_full: NDArray[np.float64] | None = None
    teacher: Teacher | None = None

    @property
    def n(self) -> int:
        """Number of control cycles of the movement."""
        return (self.q_ref if self.q_ref is not None else self.u_full).shape[0]


class _Controller:
    """The per-cycle callback of one motion: approach, settle at the start, then the movement.

    Runs in franky's control thread. Cycle ``k`` of the motion is movement step
    ``i = k - offset`` (``offset`` = approach + settle cycles). Every cycle it checks (the gap
    since the previous cycle, stop signal, measured limits, the torque just computed and its
    change from the one applied in the previous cycle, contact estimates, workspace, replay
    deviation), records the movement's cycles, asks the teacher for a push, and sets the next
    cycle's reference. On a failed check it switches to a damping-only brake at the current
    position, notes when and where (:attr:`trip`), and ignores later cycles.
    """

    def __init__(self, robot: FrankaRobot, plan: _Plan, monitor: MotionMonitor,
                 q_a: NDArray[np.float64], dq_a: NDArray[np.float64]):
        franky = robot._franky
        self.franky, self.plan, self.monitor = franky, plan, monitor
        self.approach_monitor = MotionMonitor(monitor.limits.replace(max_deviation=None),
                                              stop=monitor.stop, dt=CONTROL_PERIOD)
        self.q_a, self.dq_a = q_a, dq_a
        self.n_a = q_a.shape[0]
        self.offset = self.n_a + robot.settle_steps
        self.n = plan.n
        self.end = (self.offset + self.n) * CONTROL_PERIOD  # time of the last recorded cycle
        self.buf = _Buffers(self.n)
        self.replaying = plan.kind == "replay"
        self.stiffness, self.damping = robot.stiffness, robot.damping
        self.brake_damping = (2.0 * np.sqrt(robot.stiffness) if robot.damping is None
                              else robot.damping)
        self.tripped: tuple[SafetyError, str] | None = None
        self.error: BaseException | None = None
        self.trip: tuple[float, float, NDArray[np.float64]] | None = None
        #: after a trip, seen in the control thread: (robot time, q) of the first cycle at
        #: rest, of the latest cycle, and the largest joint travel since the trip
        self.rest: tuple[float, NDArray[np.float64]] | None = None
        self.last_braking: tuple[float, NDArray[np.float64]] | None = None
        self.braking_travel = 0.0
        self.push_torque = np.zeros(N_JOINTS)
        self.push_force = np.zeros(3)
        self.robot = robot
        self.kind = "move_to_start" if plan.kind == "approach" else plan.kind
        self.model = robot._robot.model if plan.teacher is not None else None
        self.frame = franky.Frame.EndEffector if plan.teacher is not None else None
        self.contact = (monitor.limits.external_force is not None
                        or monitor.limits.external_torque is not None)
        self.settle_stiffness = robot.settle_stiffness
        motion = franky.JointImpedanceTrackingMotion(
            # the approach tracks with the movement's stiffness, the settle holds stiffer
            stiffness=robot.stiffness if self.n_a else robot.settle_stiffness,
            damping=robot.damping if self.n_a else None,
            compensate_coriolis=not self.replaying,  # a replay sends the recorded torques as is
            gains_time_constant=1e-6,  # gain switches (free <-> braking) take one cycle
        )
        q0 = q_a[0] if self.n_a else plan.start
        motion.set_reference(franky.JointReference(q=q0, dq=np.zeros(N_JOINTS)))
        motion.register_callback(self)
        finish = self.stop_motion()  # the end of the movement: it ran to its last cycle
        finish.register_callback(self._finished)
        motion.add_reaction(franky.Reaction(
            franky.Measure.REL_TIME > self.end + 0.5 * CONTROL_PERIOD, finish))
        self.motion = motion

    def stopping(self, state, time_step, rel_time, abs_time, command) -> None:
        """The cycles of the stop motion sent after a trip (control thread): note the rest."""
        self._note_braking(state)

    def _note_braking(self, state) -> None:
        """A braking cycle after the trip: when the arm came to rest, how far it went."""
        try:
            if self.trip is None:
                return
            t, q = float(state.time.to_sec()), np.asarray(state.q, dtype=float)
            self.last_braking = (t, q)
            self.braking_travel = max(self.braking_travel,
                                      float(np.max(np.abs(q - self.trip[2]))))
            if self.rest is None and float(np.max(np.abs(np.asarray(state.dq)))) < REST_SPEED:
                self.rest = (t, q)
        except Exception:  # nothing may escape into the control loop
            pass

    def _finished(self, state, time_step, rel_time, abs_time, command) -> None:
        """The closing stop motion's cycles: the movement was complete (cycles may be missed).

        Unless it had tripped: then this reaction only fired because the adapter's own stop
        motion came later than the movement's end (a loaded client); the arm is braking.
        """
        if self.tripped is None and self.error is None:
            self.buf.reached = self.n
        else:
            self._note_braking(state)

    def stop_motion(self):
        """End a torque motion gracefully (franky's TorqueStopMotion, a short ramp)."""
        return self.franky.TorqueStopMotion(damping=self.brake_damping, ramp_duration=STOP_RAMP)

    def phase(self, i: int) -> str:
        """Where in the motion movement step ``i`` falls, for messages."""
        if i >= 0:
            return f"at step {i} of the movement"
        return "during the approach to the start" if i < -self.offset + self.n_a else \
            "while settling at the start"

    def __call__(self, state, time_step, rel_time, abs_time, command) -> None:
        i = int(round(rel_time.to_sec() / CONTROL_PERIOD)) - self.offset
        if self.tripped is not None or self.error is not None:
            self._braking_state(state, i)
            return
        q = np.asarray(state.q, dtype=float)
        try:
            ee = np.asarray(state.O_T_EE.translation, dtype=float)
            fext = np.asarray(state.O_F_ext_hat_K, dtype=float)[:3]
            dq = np.asarray(state.dq, dtype=float)
            self.robot._live = LiveState(time.monotonic(), self._phase_name(i), i, q, dq, ee,
                                         fext, self.push_force)
            gap = time_step.to_sec()
            if gap > MAX_CYCLE_GAP:
                raise SafetyError(
                    f"control gap: {gap * 1000:.0f} ms passed between two control cycles "
                    f"(more than {MAX_CYCLE_GAP * 1000:.0f} ms), with nothing checked meanwhile",
                    limit="control gap", step=max(i, 0), excess=gap - MAX_CYCLE_GAP,
                )
            self.buf.reached = max(self.buf.reached, i)
            if 0 <= i <= self.n:  # cycle n only reports the torque applied in cycle n - 1
                self._record(i, state, q, dq, ee, fext, command)  # kept even if a check trips
            self._check(i, state, q, dq, ee, fext, np.asarray(command.tau_J, dtype=float))
            if self.plan.teacher is not None and 0 <= i < self.n:
                self._push(i, state, q, dq)
            self._command(i + 1)  # what is set now is used in the next cycle
        except SafetyError as err:
            self.tripped = (err, self.phase(i))
            self._brake(q)
            self._note_trip(state, q)
            self._note_braking(state)  # (it may trip at rest)
        except Exception as err:  # never let an exception escape into the control loop
            self.error = err
            self._brake(q)
            self._note_trip(state, q)

    def _braking_state(self, state, i: int) -> None:
        """While the arm is braked: the live state (for the page), the moment of rest."""
        self._note_braking(state)
        try:
            self.robot._live = LiveState(
                time.monotonic(), "stopping", i, np.asarray(state.q, dtype=float),
                np.asarray(state.dq, dtype=float),
                np.asarray(state.O_T_EE.translation, dtype=float),
                np.asarray(state.O_F_ext_hat_K, dtype=float)[:3], np.zeros(3), True)
        except Exception:  # nothing may escape into the control loop
            pass

    def _phase_name(self, i: int) -> str:
        """The phase of movement step ``i`` for :class:`LiveState`."""
        if i >= 0:
            return self.kind
        return "approach" if i < -self.offset + self.n_a else "settle"

    def _note_trip(self, state, q) -> None:
        """Remember when (wall clock and robot clock) and where the arm was when it tripped."""
        self.trip = (time.monotonic(), float(state.time.to_sec()), q.copy())

    def _check(self, i: int, state, q, dq, ee, fext, sent) -> None:
        monitor = self.monitor if i >= 0 else self.approach_monitor
        step = min(max(i, 0), self.n - 1)
        if i < self.n:
            monitor.check(step, q, dq)
        # libfranka's necessary condition: the rate from the torque applied last cycle
        monitor.check_sent(step, sent, np.asarray(state.tau_J_d, dtype=float))
        if self.contact:
            monitor.check_contact(step, fext,
                                  np.asarray(state.tau_ext_hat_filtered, dtype=float))
        monitor.check_point(step, ee)

    def _record(self, i: int, state, q, dq, ee, fext, command) -> None:
        buf = self.buf
        buf.q[i], buf.dq[i] = q, dq
        buf.sent[i] = command.tau_J
        buf.tau_d[i] = state.tau_J_d
        buf.tau[i] = state.tau_J
        buf.ee[i] = ee
        buf.fext[i] = fext
        buf.seen[i] = True

    def _push(self, i: int, state, q, dq) -> None:
        jac = np.asarray(self.model.zero_jacobian(self.frame, state), dtype=float)[:3]
        obs = Observation(t=i * CONTROL_PERIOD, step=i, q=q, qdot=dq,
                          point=self.buf.ee[i].copy(), point_velocity=jac @ dq)
        f = np.asarray(self.plan.teacher.disturbance(obs), dtype=float).reshape(-1)
        if f.shape != (3,) or not np.all(np.isfinite(f)):
            raise NonFiniteError(
                f"the teacher's disturbance at step {i} must be a finite force (3,) in N, "
                f"got {f!r}"
            )
        self.buf.push[i] = f
        self.push_force = f
        self.push_torque = jac.T @ f  # applied from the next cycle on

    def _command(self, j: int) -> None:
        franky, motion, plan = self.franky, self.motion, self.plan
        zeros = np.zeros(N_JOINTS)
        a = j + self.offset  # the motion's cycle
        if a < self.n_a:
            motion.set_reference(franky.JointReference(q=self.q_a[a], dq=self.dq_a[a]))
        elif a == self.n_a and self.n_a:  # the approach ends: hold the start, stiffly
            motion.set_reference(franky.JointReference(q=plan.start, dq=zeros))
            motion.set_gains(franky.JointImpedanceGains(self.settle_stiffness, None))
        if j == 0:  # the movement starts next cycle: its gains replace the settle gains
            motion.set_gains(franky.JointImpedanceGains(zeros, zeros) if self.replaying
                             else franky.JointImpedanceGains(self.stiffness, self.damping))
        if not 0 <= j < self.n:
            return
        if self.replaying:
            motion.set_reference(franky.JointReference(
                q=plan.start, dq=zeros, tau_ff=plan.u_full[j] + self.push_torque))
        else:
            motion.set_reference(franky.JointReference(q=plan.q_ref[j], dq=plan.dq_ref[j]))

    def _brake(self, q) -> None:
        """Damping-only law at the current position (the arm comes to rest)."""
        franky = self.franky
        zeros = np.zeros(N_JOINTS)
        self.motion.set_gains(franky.JointImpedanceGains(zeros, self.brake_damping))
        self.motion.set_reference(franky.JointReference(q=q, dq=zeros))


def approach_path(q_now: ArrayLike, start: ArrayLike, limits: SafetyLimits, speed: float,
                  dt: float, tolerance: float = 0.0
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A minimum-jerk path (positions, velocities every ``dt``) from ``q_now`` to ``start``.

    At ``speed`` times the velocity and acceleration limits: its duration ``T`` keeps the peak
    velocity ``1.875 d / T`` and the peak acceleration ``5.774 d / T^2`` of every joint (``d``
    its distance) within them, and is at least 0.2 s. Empty if no joint is further than
    ``tolerance``. The Franka's approach and Move to start, and the simulated FR3's.
    """
    q_now, start = np.asarray(q_now, dtype=float), np.asarray(start, dtype=float)
    n = q_now.shape[0]
    d = np.abs(start - q_now)
    if float(np.max(d)) <= tolerance:
        return np.empty((0, n)), np.empty((0, n))
    v = (limits.velocity if limits.velocity is not None else np.full(n, 1.0)) * speed
    a = (limits.acceleration if limits.acceleration is not None else np.full(n, 5.0)) * speed
    duration = max(0.2, float(np.max(1.875 * d / v)), float(np.max(np.sqrt(5.774 * d / a))))
    q = minimum_jerk(q_now, start, duration, dt).positions
    return q, np.gradient(q, dt, axis=0)


@contextlib.contextmanager
def no_collection_pauses():
    """Python's cyclic garbage collector stays off while the block runs (a motion).

    The 1 kHz control callback runs in Python: a full collection holds the interpreter for
    as long as it takes to traverse every object (30-80 ms in a console process of ~100k
    objects on an idle 2-core machine, 100-1000 ms at a load of 8), during which no cycle is
    answered (a real Franka stops on a missed command deadline) and no heartbeat is read. The
    callback's own objects are freed by reference counting; cyclic garbage waits until the
    motion ends. Nested uses and a collector already off are left as they were.
    """
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def _multiple_of_period(dt: float, what: str) -> int:
    m = dt / CONTROL_PERIOD
    k = int(round(m))
    if k < 1 or abs(m - k) > 1e-6 * max(1.0, m):
        raise ValueError(
            f"{what} dt must be a whole multiple of the Franka's 1 ms control period, got {dt!r} s"
        )
    return k


def _vec7(name: str, value: ArrayLike) -> NDArray[np.float64]:
    a = np.array(value, dtype=float).reshape(-1)
    if a.size == 1:
        a = np.full(N_JOINTS, float(a[0]))
    if a.shape != (N_JOINTS,):
        raise ShapeError(f"{name} must have 7 values (one per joint), got shape {a.shape}")
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"{name} must be finite and non-negative, got {a}")
    return a


class FrankaRobot:
    """A Franka FR3/Panda as a :class:`~incremp.teaching.protocols.Robot` (via franky).

    Args:
        host: the robot's FCI address (for franky-sim, the loopback address it prints).
        dt: time step of the trajectories and profiles exchanged with the teaching loop; a whole
            multiple of the 1 ms control period. The controller always runs at 1 kHz; with a
            coarser ``dt`` the desired trajectory is interpolated (cubic spline) and the records
            are sampled every ``dt`` (full-rate data: :attr:`last_recording`).
        limits: checked before every motion and, for positions, velocities and the replay
            deviation, at every control cycle; torques sent, contact estimates and the workspace
            box also every cycle. Defaults to :func:`fr3_limits`.
        stiffness: ``(7,)`` joint stiffness of the tracking controller (Nm/rad).
        damping: ``(7,)`` joint damping (Nms/rad), or ``None`` for franky's critical damping
            ``2 sqrt(stiffness)``.
        settle_time: how long (s) the arm is held at the start before a movement begins.
        settle_stiffness: ``(7,)`` joint stiffness (Nm/rad, critically damped) while settling;
            defaults to ``stiffness``. Joint friction leaves the arm anywhere within about
            ``friction / stiffness`` of the start, so a stiffer settle makes the start of track
            and replay agree better (see ``docs/robots.md``).
        approach_speed: fraction (0, 1] of the velocity and acceleration limits at which the
            arm is brought to the start of a movement (a minimum-jerk reference tracked by the
            same impedance controller, in the same motion: the stop signal and every per-cycle
            check apply during the approach too).
        start_tolerance: if the arm is further than this (rad, any joint) from the start, it is
            first moved there (the approach).
        max_approach: the alignment bound: refuse (``SafetyError``, limit ``"approach"``) a
            movement whose start is further than this from the arm (rad, any joint); call
            :meth:`move_to_start` to go there slowly on request. ``None`` for no bound.
        stop: a :class:`StopSignal` other threads may raise; checked every control cycle.
        deadman: a :class:`~incremp.teaching.safety.Deadman` that must be held for a motion to
            start (its trips raise its own stop signal, which the robot then checks; give
            either ``stop`` or a deadman, or both with the same signal).
        push_threshold: if set, the robot's estimate of the external force at the end effector
            counts as the person's disturbance whenever its norm exceeds this (N); that is how a
            person pushing a real arm is recorded. ``None``: only a simulated teacher's force is.
        realtime: ``True`` to require a real-time kernel (``RealtimeConfig.Enforce``); the
            default ``False`` (``RealtimeConfig.Ignore``) also works without one.
        collision_torque_threshold: franky's collision reflex threshold (Nm); a person's push
            above it stops the robot in a reflex.
        collision_force_threshold: the same for Cartesian forces (N).
        auto_recover: call franky's automatic error recovery when the robot is found in a
            reflex/error state before a motion; by default such a state raises
            :class:`RobotFaultError` and :meth:`recover` must be called explicitly.
        motion_timeout: extra wall-clock seconds beyond a movement's duration before the adapter
            gives up waiting for the control loop and stops the robot.
        connect_timeout: seconds to wait for the robot to accept the connection.
        cutoff_frequency: libfranka's low-pass filter on the tracking controller's torques (Hz;
            1000 disables it). Replays are never filtered again: they send the filtered torques
            the robot reported applying.
    """

    def __init__(
        self,
        host: str,
        *,
        dt: float = CONTROL_PERIOD,
        limits: SafetyLimits | None = None,
        stiffness: ArrayLike = DEFAULT_STIFFNESS,
        damping: ArrayLike | None = None,
        settle_time: float = 0.5,
        settle_stiffness: ArrayLike | None = None,
        approach_speed: float = 0.2,
        start_tolerance: float = 1e-3,
        max_approach: float | None = 1.0,
        stop: StopSignal | None = None,
        deadman: Deadman | None = None,
        push_threshold: float | None = None,
        realtime: bool = False,
        collision_torque_threshold: float = 20.0,
        collision_force_threshold: float = 30.0,
        auto_recover: bool = False,
        motion_timeout: float = 30.0,
        connect_timeout: float = 10.0,
        cutoff_frequency: float = 100.0,
    ):
        self.host = str(host)
        self._dt = float(dt)
        self._decimation = _multiple_of_period(self._dt, "the robot's")
        self.limits = (limits if limits is not None else fr3_limits()).for_joints(N_JOINTS)
        self.stiffness = _vec7("stiffness", stiffness)
        self.damping = None if damping is None else _vec7("damping", damping)
        self.settle_stiffness = (self.stiffness if settle_stiffness is None
                                 else _vec7("settle_stiffness", settle_stiffness))
        if not (settle_time >= 0):
            raise ValueError(f"settle_time must be >= 0 s, got {settle_time!r}")
        # at least one cycle, so that the first recorded cycle already uses the movement's gains
        self.settle_steps = max(1, int(round(settle_time / CONTROL_PERIOD)))
        if not (0 < approach_speed <= 1):
            raise ValueError(f"approach_speed must lie in (0, 1], got {approach_speed!r}")
        self.approach_speed = float(approach_speed)
        self.start_tolerance = float(start_tolerance)
        self.max_approach = None if max_approach is None else float(max_approach)
        if deadman is not None and stop is not None and deadman.stop is not stop:
            raise ValueError("the deadman must trip the robot's stop signal: pass "
                             "Deadman(stop) with the same StopSignal, or only one of them")
        self.deadman = deadman
        self.stop_signal = (stop if stop is not None else
                            deadman.stop if deadman is not None else StopSignal())
        self.push_threshold = None if push_threshold is None else float(push_threshold)
        self.realtime = bool(realtime)
        self.collision_torque_threshold = float(collision_torque_threshold)
        self.collision_force_threshold = float(collision_force_threshold)
        self.auto_recover = bool(auto_recover)
        self.motion_timeout = float(motion_timeout)
        self.connect_timeout = float(connect_timeout)
        if not (0 < cutoff_frequency <= _NO_FILTER):
            raise ValueError(f"cutoff_frequency must lie in (0, 1000] Hz, got {cutoff_frequency!r}")
        self.cutoff_frequency = float(cutoff_frequency)
        self._franky: ModuleType | None = None
        self._robot: Any = None
        self._connecting = threading.Lock()
        self._runs: dict[int, _TrackedRun] = {}
        self._last_start: NDArray[np.float64] | None = None
        self.last_recording: Recording | None = None
        """The latest run at the robot's 1 kHz rate (also after a failure), or ``None``."""
        self._live: LiveState | None = None  # swapped by the control callback every cycle

    # ------------------------------------------------------------------ connection

    @property
    def dt(self) -> float:
        """Time step of the trajectories and profiles exchanged with the teaching loop."""
        return self._dt

    @property
    def position_limits(self) -> NDArray[np.float64] | None:
        """``(7, 2)`` joint position limits (margin included) the teaching loop keeps tau_D in."""
        lo, hi = self.limits.position_lower, self.limits.position_upper
        if lo is None or hi is None:
            return None
        return np.stack([lo, hi], axis=1)

    @property
    def connected(self) -> bool:
        """Whether a connection is open (it is opened on first use)."""
        return self._robot is not None

    def connect(self) -> FrankaRobot:
        """Open the connection (done automatically by the first motion); returns ``self``.

        Raises:
            ImportError: if franky-control is not installed.
            RobotConnectionError: if the robot refuses or does not answer.
        """
        if self._robot is not None:
            return self
        with self._connecting:  # one connection: the robot serves a single client, so a second
            if self._robot is None:  # attempt (another thread's, e.g. the page's state reader)
                self._open()  # would wait for the first and time out
        return self

    def _open(self) -> None:
        franky = self._franky or import_franky()
        self._franky = franky
        config = franky.RealtimeConfig.Enforce if self.realtime else franky.RealtimeConfig.Ignore
        result: dict[str, Any] = {}
        abandoned = threading.Event()

        def open_connection() -> None:  # libfranka blocks while another client is connected
            try:
                robot = franky.Robot(
                    self.host,
                    realtime_config=config,
                    default_torque_threshold=self.collision_torque_threshold,
                    default_force_threshold=self.collision_force_threshold,
                )
            except Exception as e:  # franky raises its own exception types
                result["error"] = e
                return
            if not abandoned.is_set():
                result["robot"] = robot

        worker = threading.Thread(target=open_connection, name="franky-connect", daemon=True)
        worker.start()
        worker.join(self.connect_timeout)
        if worker.is_alive():
            abandoned.set()
            raise RobotConnectionError(
                f"the Franka at {self.host!r} did not accept the connection within "
                f"{self.connect_timeout} s; another client may be connected to it (the robot and "
                "franky-sim serve one at a time)"
            )
        if "error" in result:
            e = result["error"]
            hint = ""
            if type(e).__name__ == "RealtimeException":
                hint = " (no real-time kernel: pass realtime=False)"
            raise RobotConnectionError(
                f"could not connect to the Franka at {self.host!r}: {type(e).__name__}: {e}{hint}. "
                "Check that the robot (or franky-sim) is running, reachable, and that FCI is "
                "enabled in Desk"
            ) from e
        self._robot = result["robot"]

    def close(self) -> None:
        """Drop the connection (a later motion reconnects)."""
        self._robot = None

    def __enter__(self) -> FrankaRobot:
        return self.connect()

    def __exit__(self, *exc) -> None:
        self.close()

    def _state(self):
        try:
            return self._robot.state
        except Exception as e:
            self._robot = None
            raise RobotConnectionError(
                f"lost the connection to the Franka at {self.host!r} while reading its state: "
                f"{type(e).__name__}: {e}"
            ) from e

    @staticmethod
    def _mode_name(state) -> str:
        mode = state.robot_mode
        return str(getattr(mode, "name", mode)).split(".")[-1]

    def status(self) -> RobotStatus:
        """The robot's mode and active errors, with what a person should do about them.

        Raises:
            RobotConnectionError: if the robot cannot be reached.
        """
        self.connect()
        state = self._state()
        mode = self._mode_name(state)
        has_errors = bool(self._robot.has_errors)
        errors = str(state.current_errors) if has_errors else ""
        if mode in _OK_MODES and not has_errors:
            return RobotStatus(mode, "", True, "ready")
        what = _MODE_TEXT.get(mode, f"is in mode {mode!r}")
        return RobotStatus(
            mode, errors, False,
            f"the Franka at {self.host!r} {what}; active errors: {errors or 'none'}. Check the "
            "workspace, then press Recover (FrankaRobot.recover())",
        )

    def recovers_by_itself(self, status: RobotStatus) -> bool:
        """Whether the next motion first runs the automatic recovery for ``status``.

        (``auto_recover``; never for a user stop, which a person must release.)
        """
        return self.auto_recover and status.mode != "UserStopped"

    def refusal(self) -> str | None:
        """Why a motion started now would be refused by the robot's state, or ``None``.

        The same decision as the motion's own check: an error or reflex state refuses it
        unless ``auto_recover`` will try to clear it first; no connection refuses it too.
        """
        try:
            status = self.status()
        except RobotError as exc:  # no connection
            return str(exc)
        if status.ready or self.recovers_by_itself(status):
            return None
        return status.message

    def _ensure_ready(self) -> None:
        status = self.status()
        if status.ready:
            return
        if self.recovers_by_itself(status):
            self.recover()
            status = self.status()
            if status.ready:
                return
        raise RobotFaultError(status.message.replace("Check", "Nothing was sent. Check"),
                              mode=status.mode, errors=status.errors)

    def recover(self) -> None:
        """Run franky's automatic error recovery (clears a reflex once its cause is gone).

        Raises:
            RobotFaultError: if the robot stays in an error state.
            RobotConnectionError: if there is no connection.
        """
        self.connect()
        try:
            ok = self._robot.recover_from_errors()
        except Exception as e:
            raise RobotFaultError(
                f"automatic error recovery of the Franka at {self.host!r} failed: "
                f"{type(e).__name__}: {e}"
            ) from e
        if ok is False:
            state = self._state()
            raise RobotFaultError(
                f"automatic error recovery of the Franka at {self.host!r} did not succeed; mode "
                f"{self._mode_name(state)}, errors {state.current_errors}",
                mode=self._mode_name(state),
                errors=str(state.current_errors),
            )

    def stop(self, reason: str = "FrankaRobot.stop() called") -> None:
        """Raise the stop signal (thread-safe); a running motion is braked and stopped."""
        self.stop_signal.stop(reason)

    def live_state(self, max_age: float = 0.05) -> LiveState | None:
        """The arm's latest measured state; safe to call from any thread at any time.

        While a motion runs this is what the control callback saw in its latest cycle (a
        :class:`LiveState` younger than ``max_age`` s; reading it never delays the 1 kHz
        loop). Otherwise the robot's state is read (phase ``"idle"``), or ``None`` is returned
        when there is no connection or the read fails (the connection is left as it is).
        """
        live = self._live
        if live is not None and time.monotonic() - live.time <= max_age:
            return live
        robot = self._robot
        if robot is None:
            return None
        try:
            state = robot.state
            return LiveState(time.monotonic(), "idle", 0, np.array(state.q, dtype=float),
                             np.array(state.dq, dtype=float),
                             np.array(state.O_T_EE.translation, dtype=float),
                             np.array(state.O_F_ext_hat_K, dtype=float)[:3], np.zeros(3))
        except Exception:  # a lost connection shows as no state; motions report it
            return None

    @property
    def q(self) -> NDArray[np.float64]:
        """The arm's current joint positions (rad)."""
        self.connect()
        return np.array(self._state().q, dtype=float)

    # ------------------------------------------------------------------ the two calls

    def track(self, tau_desired: Trajectory) -> Execution:
        """Track ``tau_desired`` with the joint impedance controller; records ``tau_R``, ``u_R``.

        Args:
            tau_desired: ``(n_steps, 7)`` joint positions (rad) at a ``dt`` that is a whole
                multiple of 1 ms.

        Returns:
            The execution: measured positions (``tau_R``); as ``commands`` (``u_R``, convention
            ``"gravity_excluded"``) the torques the robot reports having applied (``tau_J_d``:
            the controller's torques after libfranka's low-pass filter, and held where a command
            came late); extras ``"qdot"``, ``"tau_measured"`` (link-side ``tau_J``, gravity
            included), ``"ee"``, ``"external_force"``, all sampled like ``tau_desired``.

        Raises:
            SafetyError: the trajectory violates a limit (nothing was sent).
            MotionStopped: the stop signal or a monitor stopped it (``.partial`` has the data).
            RobotConnectionError, RobotFaultError: see the module docstring (``.partial``).
        """
        if tau_desired.n_dims != N_JOINTS:
            raise ShapeError(f"a Franka trajectory has 7 joint columns, got {tau_desired.n_dims}")
        m = _multiple_of_period(tau_desired.dt, "the trajectory's")
        check_trajectory(tau_desired, self.limits)
        q_ref, dq_ref = self._reference(tau_desired, m)
        if m > 1:  # the interpolated reference is what is actually sent
            check_trajectory(Trajectory(q_ref, CONTROL_PERIOD), self.limits)
        start = tau_desired.positions[0].copy()
        self._check_may_move()
        monitor = MotionMonitor(self.limits.replace(max_deviation=None), stop=self.stop_signal,
                                dt=CONTROL_PERIOD)
        rec = self._run(_Plan("track", start, m, q_ref=q_ref, dq_ref=dq_ref), monitor)
        execution = self._execution(rec, m, None, None, None)
        self._remember(execution.commands, start, rec)
        return execution

    def replay(
        self,
        commands: CommandProfile,
        teacher: Teacher | None = None,
        *,
        reference: Trajectory | None = None,
        start: ArrayLike | None = None,
    ) -> Execution:
        """Send ``commands`` as a torque motion from the start of their tracked run.

        Args:
            commands: a ``"gravity_excluded"`` ``(n_steps, 7)`` torque profile, normally
                ``track(...).commands``.
            teacher: a simulated person, asked once per control cycle for a force (N, base
                frame) at the end effector; ``None`` for a real person (or nobody).
            reference: the trajectory the replay is expected to follow, for the deviation bound.
                Defaults to the run that recorded ``commands``; required for any other profile
                when ``limits.max_deviation`` is set.
            start: joint positions to start from; defaults to the start of the run that
                recorded ``commands``, else of the latest tracked run.

        Returns:
            The execution: measured positions (``tau_HR``), ``commands`` as given, the teacher's
            force per step as ``disturbance`` (``(n_steps, 3)``, plus the measured external force
            above ``push_threshold`` if set; ``None`` without teacher and threshold), and extras
            as for :meth:`track` plus ``"tau_commanded"`` (what was sent, pushes included).

        Raises:
            ConventionError: the profile was not recorded under ``"gravity_excluded"``.
            SafetyError: the profile violates a limit or there is no reference for the deviation
                bound (nothing was sent).
            MotionStopped, RobotConnectionError, RobotFaultError: as for :meth:`track`.
        """
        check_convention(commands, CONVENTION, robot="a Franka")
        if commands.values.shape[1] != N_JOINTS:
            raise ShapeError(
                f"a Franka torque profile has 7 columns, got shape {commands.values.shape}"
            )
        m = _multiple_of_period(commands.dt, "the profile's")
        check_commands(commands, self.limits)
        run = self._known(commands)  # a profile this adapter recorded: its 1 kHz torques
        u_full = run.u if run is not None else self._upsample(commands.values, m)
        if m > 1:
            check_commands(CommandProfile(u_full, CONTROL_PERIOD, CONVENTION), self.limits)
        if start is not None:
            q0 = np.array(start, dtype=float).reshape(-1)
            if q0.shape != (N_JOINTS,):
                raise ShapeError(f"start must have 7 joint positions, got shape {q0.shape}")
        elif run is not None:
            q0 = run.start
        elif self._last_start is not None:
            q0 = self._last_start
        else:
            raise ValueError("replay needs a start: track a trajectory first, or pass start=")
        check_trajectory(Trajectory(np.vstack([q0, q0]), CONTROL_PERIOD),
                         self.limits.replace(velocity=None, acceleration=None))
        deviation = None
        if self.limits.max_deviation is not None:
            if reference is not None:
                if reference.n_steps != commands.n_steps or reference.n_dims != N_JOINTS:
                    raise ShapeError(
                        f"reference must be ({commands.n_steps}, 7) like the profile, got "
                        f"{reference.positions.shape}"
                    )
                q_exp = self._upsample(reference.positions, m)
            elif run is not None:
                q_exp = run.q
            else:
                raise SafetyError(
                    "deviation limit: no reference trajectory to bound this replay by; pass "
                    "reference= (the trajectory tracked when the profile was recorded) or use "
                    "limits without max_deviation. Nothing was sent",
                    limit="deviation",
                    step=0,
                )
            deviation = DeviationMonitor(q_exp, self.limits.max_deviation, dt=CONTROL_PERIOD)
        self._check_may_move()
        monitor = MotionMonitor(self.limits, deviation=deviation, stop=self.stop_signal,
                                dt=CONTROL_PERIOD)
        rec = self._run(_Plan("replay", q0, m, u_full=u_full, teacher=teacher), monitor)
        return self._execution(rec, m, commands, teacher, deviation)

    # ------------------------------------------------------------------ helpers

    @staticmethod
    def _reference(tau: Trajectory, m: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        q = tau.positions
        if m == 1:
            return q.copy(), np.gradient(q, tau.dt, axis=0)
        from scipy.interpolate import CubicSpline

        spline = CubicSpline(tau.times, q, axis=0)
        t = np.arange((tau.n_steps - 1) * m + 1) * CONTROL_PERIOD
        return spline(t), spline(t, 1)

    @staticmethod
    def _upsample(values: NDArray[np.float64], m: int) -> NDArray[np.float64]:
        if m == 1:
            return np.array(values, dtype=float)
        n = values.shape[0]
        t = np.arange((n - 1) * m + 1) / m
        return np.column_stack([np.interp(t, np.arange(n), values[:, j])
                                for j in range(values.shape[1])])

    def _remember(self, profile: CommandProfile, start, rec: Recording) -> None:
        self._last_start = start
        self._runs = {k: r for k, r in self._runs.items() if r.profile() is not None}
        while len(self._runs) >= 8:
            self._runs.pop(next(iter(self._runs)))
        self._runs[id(profile)] = _TrackedRun(weakref.ref(profile), start, rec.q, rec.tau_commanded)

    def _known(self, profile: CommandProfile) -> _TrackedRun | None:
        run = self._runs.get(id(profile))
        if run is not None and run.profile() is profile:
            return run
        return None

    def _check_may_move(self) -> None:
        self.stop_signal.check()
        if self.deadman is not None:
            self.deadman.check()

    def move_to_start(self, start: ArrayLike, *, speed: float | None = None) -> None:
        """Move the arm to ``start`` slowly, on request (no alignment bound; every other check).

        Args:
            start: ``(7,)`` joint positions (rad).
            speed: fraction of the velocity/acceleration limits; defaults to half of
                ``approach_speed``.

        Raises:
            SafetyError: ``start`` is outside the joint limits, or the deadman is not held.
            MotionStopped: the stop signal or a monitor stopped the move.
        """
        q0 = np.array(start, dtype=float).reshape(-1)
        if q0.shape != (N_JOINTS,):
            raise ShapeError(f"start must have 7 joint positions, got shape {q0.shape}")
        fraction = self.approach_speed / 2 if speed is None else float(speed)
        if not 0 < fraction <= 1:
            raise ValueError(f"speed must lie in (0, 1], got {speed!r}")
        check_trajectory(Trajectory(np.vstack([q0, q0]), CONTROL_PERIOD),
                         self.limits.replace(velocity=None, acceleration=None, jerk=None))
        self._check_may_move()
        monitor = MotionMonitor(self.limits.replace(max_deviation=None), stop=self.stop_signal,
                                dt=CONTROL_PERIOD)
        plan = _Plan("approach", q0, 1, q_ref=q0[None, :], dq_ref=np.zeros((1, N_JOINTS)))
        self._run(plan, monitor, approach_speed=fraction, bound=None)

    def alignment(self, start: ArrayLike) -> float:
        """How far (rad, largest joint) the arm is from ``start`` now (for the page)."""
        return float(np.max(np.abs(self.q - np.asarray(start, dtype=float))))

    def _approach_reference(self, q_now: NDArray[np.float64], start: NDArray[np.float64],
                            speed: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """A minimum-jerk path to ``start`` at ``speed`` times the velocity/acceleration limits.

        Its duration ``T`` keeps the peak velocity ``1.875 d / T`` and the peak acceleration
        ``5.774 d / T^2`` of every joint (``d`` its distance) within the scaled limits.
        """
        return approach_path(q_now, start, self.limits, speed, CONTROL_PERIOD,
                             self.start_tolerance)

    def _translate(self, e: BaseException, doing: str, partial: Execution | None) -> RobotError:
        """A franky exception as a RobotError subclass (the connection is dropped if lost)."""
        name = type(e).__name__
        if name == "NetworkException" or isinstance(e, ConnectionError):
            self._robot = None
            return RobotConnectionError(
                f"lost the connection to the Franka at {self.host!r} while {doing}: {name}: {e}. "
                "The recorded data so far is in .partial; the next call reconnects",
                partial=partial,
            )
        mode, errors = "", ""
        try:
            state = self._robot.state
            mode, errors = self._mode_name(state), str(state.current_errors)
        except Exception:  # the connection may be gone too
            pass
        if "reflex" in str(e).lower() or mode == "Reflex" or name == "ControlException":
            return RobotFaultError(
                f"the Franka at {self.host!r} stopped while {doing}: {name}: {e} "
                f"(mode {mode or '?'}, errors {errors or '?'}). The recorded data so far is in "
                ".partial; check the "
                "workspace, then call FrankaRobot.recover()",
                mode=mode,
                errors=errors,
                partial=partial,
            )
        return RobotError(f"the Franka at {self.host!r} failed while {doing}: {name}: {e}",
                          partial=partial)

    def _run(self, plan: _Plan, monitor: MotionMonitor, *, approach_speed: float | None = None,
             bound: float | None | str = "default") -> Recording | None:
        """Approach, settle and run one movement in a single torque motion; returns the record.

        The whole motion (approach included) is one franky ``JointImpedanceTrackingMotion``
        whose callback runs every check each cycle, so a stop in any phase brakes the arm in
        the next cycle.
        """
        self._ensure_ready()
        q_now = np.array(self._state().q, dtype=float)
        check_alignment(q_now, plan.start, self.max_approach if bound == "default" else bound)
        q_a, dq_a = self._approach_reference(q_now, plan.start,
                                             approach_speed or self.approach_speed)
        if q_a.shape[0]:
            check_trajectory(Trajectory(q_a, CONTROL_PERIOD), self.limits)
        ctrl = _Controller(self, plan, monitor, q_a, dq_a)
        failure = self._execute(ctrl, plan)
        rec = ctrl.buf.recording(plan.kind)
        if plan.kind != "approach":
            self.last_recording = rec
        self._raise_outcome(ctrl, plan, rec, failure)
        return rec

    def _execute(self, ctrl: _Controller, plan: _Plan) -> BaseException | None:
        """Run the motion, stopping the robot when the callback trips; returns a franky error."""
        robot = self._robot
        deadline = time.monotonic() + ctrl.end + self.motion_timeout
        try:
            with no_collection_pauses():
                return self._follow(robot, ctrl, plan, deadline)
        except BaseException as e:  # noqa: BLE001 (KeyboardInterrupt must also stop the arm)
            if not isinstance(e, Exception):
                self._torque_stop()
                raise
            return e

    def _follow(self, robot, ctrl: _Controller, plan: _Plan, deadline: float) -> None:
        """Start the motion and wait for its end; move the stop motion once the callback trips."""
        stopping = False
        # libfranka low-pass filters the commanded torques (franky's default 100 Hz); the
        # robot reports the filtered torque it applied (tau_J_d), which is what is recorded,
        # so a replay sends those unfiltered (1000 Hz = libfranka's "no filter")
        robot.move(ctrl.motion, asynchronous=True,
                   cutoff_frequency=_NO_FILTER if plan.kind == "replay"
                   else self.cutoff_frequency)
        while not robot.join_motion(timeout=0.005):
            late = time.monotonic() > deadline
            if late and ctrl.error is None and ctrl.tripped is None:
                ctrl.error = TimeoutError(
                    f"the control loop did not finish the {ctrl.end:.3f} s motion within "
                    f"{self.motion_timeout} s of extra time")
            if (ctrl.tripped or ctrl.error) and not stopping:
                stopping = True
                if robot.is_in_control:
                    stop = ctrl.stop_motion()
                    stop.register_callback(ctrl.stopping)  # the moment of rest, timestamped
                    robot.move(stop, asynchronous=True)
        return None

    def _torque_stop(self) -> None:
        try:
            if self._robot is not None and self._robot.is_in_control:
                self._robot.move(self._franky.TorqueStopMotion(), asynchronous=True)
                self._robot.join_motion(timeout=5.0)
        except Exception:  # the connection may be gone: nothing more can be sent
            pass

    def _raise_outcome(self, ctrl: _Controller, plan: _Plan, rec: Recording | None,
                       failure: BaseException | None) -> None:
        kind, m = plan.kind, plan.decimation
        if failure is not None:
            partial = self._partial(rec, kind, m)
            raise self._translate(failure, f"running the {kind} motion", partial) from failure
        if ctrl.tripped is not None:
            err, phase = ctrl.tripped
            stopped = MotionStopped(
                f"{kind} stopped {phase}: {err}", limit=err.limit, step=err.step,
                excess=err.excess, partial=self._partial(rec, kind, m),
            )
            self._braking(ctrl, stopped)
            raise stopped from err
        if ctrl.error is not None:
            err = ctrl.error
            raise RobotError(
                f"the {kind} motion was stopped because of an error in the control callback: "
                f"{type(err).__name__}: {err}",
                partial=self._partial(rec, kind, m),
            ) from err
        if kind != "approach" and (rec is None or rec.n_steps < plan.n):
            got = 0 if rec is None else rec.n_steps
            raise RobotError(
                f"the {kind} motion ended after {got} of {plan.n} control cycles without an "
                "error; the robot may have been stopped externally",
                partial=self._partial(rec, kind, m),
            )

    def _braking(self, ctrl: _Controller, stopped: MotionStopped) -> None:
        """Attach how the arm came to rest after a trip (robot clock, seen by the control thread).

        ``stopped.braking_time``: robot-clock seconds from the cycle that tripped to the first
        braking cycle in which every joint was slower than :data:`REST_SPEED` (where franky's
        TorqueStopMotion ends the motion), or else to the last braking cycle seen; only if no
        braking cycle was seen, to the robot's clock read now (which includes this thread's
        delay in reading it). ``stopped.braking_distance``: the largest joint travel since
        the trip (rad); ``stopped.tripped_at``: ``time.monotonic()`` of the tripping cycle.
        """
        stopped.braking_time = stopped.braking_distance = stopped.tripped_at = None
        if ctrl.trip is None:
            return
        wall, robot_time, q = ctrl.trip
        stopped.tripped_at = wall
        at_rest = ctrl.rest or ctrl.last_braking
        travel = ctrl.braking_travel
        try:
            state = self._robot.state
            travel = max(travel, float(np.max(np.abs(np.asarray(state.q) - q))))
            if at_rest is None:
                at_rest = (float(state.time.to_sec()), q)
        except Exception:  # the connection may be gone: the figures seen are kept
            pass
        if at_rest is not None:
            stopped.braking_time = at_rest[0] - robot_time
            stopped.braking_distance = travel

    def _partial(self, rec: Recording | None, kind: str, m: int) -> Execution | None:
        if rec is None:
            return None
        q = rec.q[::m]
        if q.shape[0] < 2:
            return None
        return Execution(
            trajectory=Trajectory(q, CONTROL_PERIOD * m),
            commands=CommandProfile(rec.tau_commanded[::m], CONTROL_PERIOD * m, CONVENTION),
            extras=self._extras(rec, m, kind),
        )

    @staticmethod
    def _extras(rec: Recording, m: int, kind: str) -> dict[str, NDArray[np.float64]]:
        extras = {
            "qdot": rec.qdot[::m],
            "tau_measured": rec.tau_measured[::m],
            "ee": rec.ee[::m],
            "external_force": rec.external_force[::m],
        }
        if kind == "replay":
            extras["tau_commanded"] = rec.tau_commanded[::m]
        return extras

    def _execution(
        self,
        rec: Recording,
        m: int,
        commands: CommandProfile | None,
        teacher: Teacher | None,
        deviation: DeviationMonitor | None,
    ) -> Execution:
        dt = CONTROL_PERIOD * m
        kind = "track" if commands is None else "replay"
        extras = self._extras(rec, m, kind)
        if deviation is not None:
            extras["deviation"] = np.max(np.abs(rec.q - deviation.reference), axis=1)[::m]
        disturbance = None
        if commands is not None and (teacher is not None or self.push_threshold is not None):
            disturbance = rec.push.copy()
            if self.push_threshold is not None:
                f = rec.external_force
                pushing = np.linalg.norm(f, axis=1) > self.push_threshold
                disturbance[pushing] += f[pushing]
            disturbance = disturbance[::m]
        profile = commands if commands is not None else CommandProfile(
            rec.tau_commanded[::m], dt, CONVENTION)
        return Execution(Trajectory(rec.q[::m], dt), profile, disturbance, extras)


def default_start() -> NDArray[np.float64]:
    """franky-sim's (and Franka's usual) ready pose ``[0, 0, 0, -1.57, 0, 1.57, 0.785]`` rad."""
    return np.array([0.0, 0.0, 0.0, -1.57, 0.0, 1.57, 0.785])


__all__ = [
    "CONTROL_PERIOD",
    "CONVENTION",
    "FR3_ACTUATORS",
    "FR3_JOINTS",
    "FR3_MJCF",
    "DEFAULT_STIFFNESS",
    "FrankaRobot",
    "LiveState",
    "Recording",
    "RobotStatus",
    "default_start",
    "fr3_limits",
    "fr3_mujoco_options",
    "import_franky",
    "minimum_jerk",
    "panda_limits",
    "Deadman",
    "Workspace",
]
