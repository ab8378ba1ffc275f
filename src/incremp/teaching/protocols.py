"""The seam between the teaching loop and the world: value types, `Robot` and `Teacher`.

The teaching loop (Fig. 2, Algorithm 1) is written only against these. A simulated robot, a real
robot adapter, a simulated person and a person in a browser all sit behind the same two calls.

Shapes: trajectories are ``(n_steps, n_dims)`` sampled uniformly in time with step ``dt``; command
profiles are ``(n_steps, n_commands)``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from incremp.errors import ContextOutOfBoundsError, ShapeError, check_finite

#: Torque conventions of a recorded command profile (see ``docs/robots.md``).
#: ``"total"``: the commands are everything the actuators produce, gravity compensation included
#: (MuJoCo, ros2_control efforts). ``"gravity_excluded"``: the robot adds gravity itself (Franka).
#: ``"force"``: generalized forces of a point mass (the 2D particle).
CONVENTIONS = ("total", "gravity_excluded", "force")


def _frozen_array(name: str, value, ndim: int) -> NDArray[np.float64]:
    a = np.array(value, dtype=float)  # a copy: never alias the caller's array
    if a.ndim != ndim:
        raise ShapeError(f"{name} must have {ndim} dimensions, got shape {a.shape}")
    check_finite(name, a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Trajectory:
    """A trajectory sampled uniformly in time.

    Attributes:
        positions: ``(n_steps, n_dims)`` positions (joint angles, or x/y for the particle).
        dt: time between samples in seconds.
    """

    positions: NDArray[np.float64]
    dt: float

    def __post_init__(self):
        object.__setattr__(self, "positions", _frozen_array("positions", self.positions, 2))
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be a positive finite number, got {self.dt!r}")
        if self.positions.shape[0] < 2:
            raise ShapeError(f"a trajectory needs at least 2 steps, got {self.positions.shape[0]}")

    @property
    def n_steps(self) -> int:
        """Number of samples."""
        return self.positions.shape[0]

    @property
    def n_dims(self) -> int:
        """Number of degrees of freedom."""
        return self.positions.shape[1]

    @property
    def times(self) -> NDArray[np.float64]:
        """``(n_steps,)`` sample times starting at 0."""
        return np.arange(self.n_steps) * self.dt

    @property
    def duration(self) -> float:
        """Time from the first to the last sample."""
        return (self.n_steps - 1) * self.dt

    def with_positions(self, positions) -> Trajectory:
        """A trajectory with the same timing and new positions of the same shape."""
        p = np.asarray(positions, dtype=float)
        if p.shape != self.positions.shape:
            raise ShapeError(f"positions must have shape {self.positions.shape}, got {p.shape}")
        return Trajectory(p, self.dt)


@dataclass(frozen=True)
class CommandProfile:
    """The commands a controller sent at each step (the paper's ``u_R``).

    Attributes:
        values: ``(n_steps, n_commands)`` torques or forces.
        dt: time between samples in seconds.
        convention: one of :data:`CONVENTIONS`; replaying a profile recorded under another
            convention must be refused by the robot.
    """

    values: NDArray[np.float64]
    dt: float
    convention: str = "total"

    def __post_init__(self):
        object.__setattr__(self, "values", _frozen_array("commands", self.values, 2))
        if self.convention not in CONVENTIONS:
            raise ValueError(
                f"unknown torque convention {self.convention!r}; valid: {', '.join(CONVENTIONS)}"
            )
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be a positive finite number, got {self.dt!r}")

    @property
    def n_steps(self) -> int:
        """Number of samples."""
        return self.values.shape[0]


def _empty_mapping() -> Mapping[str, Any]:
    return MappingProxyType({})


@dataclass(frozen=True)
class Execution:
    """What one run of the robot produced.

    From :meth:`Robot.track` the trajectory is the paper's ``tau_R`` and ``commands`` is ``u_R``;
    from :meth:`Robot.replay` the trajectory is ``tau_HR`` and ``commands`` is what was replayed.

    Attributes:
        trajectory: the executed trajectory, same timing as the desired one.
        commands: the command profile sent.
        disturbance: ``(n_steps, k)`` the teacher's input at each step (zeros when nobody acted),
            or ``None`` for a run without a teacher.
        extras: named arrays a robot chooses to record (e.g. ``"ee"``: end-effector path
            ``(n_steps, 3)``); read-only.
    """

    trajectory: Trajectory
    commands: CommandProfile
    disturbance: NDArray[np.float64] | None = None
    extras: Mapping[str, NDArray[np.float64]] = field(default_factory=_empty_mapping)

    def __post_init__(self):
        if self.commands.n_steps != self.trajectory.n_steps:
            raise ShapeError(
                f"commands have {self.commands.n_steps} steps but the trajectory has "
                f"{self.trajectory.n_steps}"
            )
        if self.disturbance is not None:
            d = _frozen_array("disturbance", self.disturbance, 2)
            if d.shape[0] != self.trajectory.n_steps:
                raise ShapeError(
                    f"disturbance has {d.shape[0]} steps, the trajectory {self.trajectory.n_steps}"
                )
            object.__setattr__(self, "disturbance", d)
        extras = {}
        for k, v in dict(self.extras).items():
            a = np.array(v, dtype=float)
            a.setflags(write=False)
            extras[k] = a
        object.__setattr__(self, "extras", MappingProxyType(extras))

    @property
    def disturbed(self) -> bool:
        """Whether the teacher applied any non-zero input during this run."""
        return self.disturbance is not None and bool(np.any(self.disturbance != 0.0))


@dataclass(frozen=True)
class Observation:
    """What a teacher perceives of the robot at one control step.

    Attributes:
        t: time since the start of the run in seconds.
        step: index of the control step.
        q: ``(n_dims,)`` current positions (joint angles, or x/y for the particle).
        qdot: ``(n_dims,)`` current velocities.
        point: ``(k,)`` position of the point the teacher acts on (end effector, particle).
        point_velocity: ``(k,)`` its velocity.
    """

    t: float
    step: int
    q: NDArray[np.float64]
    qdot: NDArray[np.float64]
    point: NDArray[np.float64]
    point_velocity: NDArray[np.float64]


@runtime_checkable
class Teacher(Protocol):
    """A person (simulated or real) who disturbs replays and decides when to stop refining.

    The loop calls :meth:`watch` after every tracked run (so the teacher sees the trajectory being
    tracked), :meth:`satisfied` to ask whether to stop, and, during a replay, the robot calls
    :meth:`disturbance` once per control step.
    """

    def watch(
        self, context: NDArray[np.float64], tau_desired: Trajectory, tracked: Execution
    ) -> None:
        """Observe the desired trajectory and what the robot did when tracking it."""
        ...

    def satisfied(self, context: NDArray[np.float64], execution: Execution) -> bool:
        """Whether the person stops refining after seeing ``execution``."""
        ...

    def disturbance(self, observation: Observation) -> NDArray[np.float64]:
        """The teacher's input now (an acceleration for the particle, a force for an arm)."""
        ...


@runtime_checkable
class Robot(Protocol):
    """A robot that tracks a desired trajectory with feedback and replays commands feedforward."""

    @property
    def dt(self) -> float:
        """Control period in seconds."""
        ...

    def track(self, tau_desired: Trajectory) -> Execution:
        """Track ``tau_desired`` with the feedback controller; records ``tau_R`` and ``u_R``."""
        ...

    def replay(self, commands: CommandProfile, teacher: Teacher | None = None) -> Execution:
        """Send ``commands`` feedforward from the start state while ``teacher`` may disturb."""
        ...


@runtime_checkable
class LimitedRobot(Protocol):
    """A :class:`Robot` with joint position limits: an optional capability of a robot.

    The teaching loop projects every ``tau_D`` into these limits before it is tracked
    (:mod:`incremp.teaching.limits`); a robot without the property (the particle), or one that
    returns ``None``, is never projected.
    """

    @property
    def position_limits(self) -> NDArray[np.float64] | None:
        """``(n_dims, 2)`` ``[low, high]`` per taught joint, or ``None`` for no limits.

        The robot's safety margin is already taken off; ``inf`` for an unlimited joint.
        """
        ...


@dataclass(frozen=True)
class Score:
    """How well one execution did the task.

    Attributes:
        value: the number (e.g. eq. 21's MSE, a putt's distance to the hole).
        success: whether the execution counts as a success of the task.
        name: what ``value`` is (``"mse"``, ``"miss"``, ...).
        units: its units (``""`` if none).
    """

    value: float
    success: bool
    name: str
    units: str


@runtime_checkable
class Task(Protocol):
    """What is taught: the contexts it takes and how an execution is scored.

    Attributes:
        name: the task's name (as in :mod:`incremp.suite`).
        context_names: one name per context entry.
        context_units: one unit per context entry.
        context_bounds: ``(n_context, 2)`` ``[low, high]`` per entry: the contexts the task is
            defined for.
    """

    name: str
    context_names: tuple[str, ...]
    context_units: tuple[str, ...]
    context_bounds: NDArray[np.float64]

    def check_context(self, context) -> NDArray[np.float64]:
        """``context`` as a new float array, or :class:`~incremp.errors.ContextOutOfBoundsError`."""
        ...

    def score(self, context: NDArray[np.float64], execution: Execution) -> Score:
        """How well ``execution`` did the task for ``context``."""
        ...


def _numbers(n: int) -> str:
    return "1 number" if n == 1 else f"{n} numbers"


def check_context_bounds(
    context,
    bounds,
    names: tuple[str, ...],
    units: tuple[str, ...] = (),
) -> NDArray[np.float64]:
    """``context`` as a new ``(n_context,)`` array inside ``bounds`` (the usual ``check_context``).

    Raises:
        ShapeError: the context has the wrong shape.
        NonFiniteError: it holds NaN or inf.
        ContextOutOfBoundsError: an entry lies outside ``bounds``; the message names them.
    """
    b = np.asarray(bounds, dtype=float)
    try:
        c = np.array(context, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ShapeError(
            f"a context is {_numbers(len(names))} {list(names)}, got {context!r}"
        ) from exc
    if c.shape != (b.shape[0],):
        raise ShapeError(
            f"a context is {_numbers(b.shape[0])} {list(names)}, got shape {c.shape}"
        )
    check_finite("context", c)
    outside = (c < b[:, 0]) | (c > b[:, 1])
    if np.any(outside):
        u = tuple(units) + ("",) * (len(names) - len(units))
        ranges = ", ".join(
            f"{n} in [{lo:g}, {hi:g}]{(' ' + un) if un else ''}"
            for n, (lo, hi), un in zip(names, b, u, strict=True)
        )
        bad = ", ".join(f"{names[i]}={c[i]:g}" for i in np.flatnonzero(outside))
        raise ContextOutOfBoundsError(
            f"context {bad} is outside the task's bounds: {ranges}", context=c, bounds=b
        )
    return c
