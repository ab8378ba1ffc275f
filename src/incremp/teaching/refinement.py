"""The refinement loop of Fig. 2: track, replay while the person disturbs, update (eq. 1).

One refinement iteration:

1. the robot tracks ``tau_D`` with its feedback controller, recording ``tau_R`` and ``u_R``;
2. the person watches and either is satisfied (the loop stops) or
3. the robot replays ``u_R`` feedforward from the same start while the person disturbs it,
   recording ``tau_HR``;
4. ``tau_D <- tau_D + alpha (tau_HR - tau_R)`` (eq. 1), then projected (smoothly) into the
   robot's joint position limits, if it has any (:mod:`incremp.teaching.limits`): a push that
   folds a joint to its stop must not give a ``tau_D`` the robot refuses to track.

**An iteration without any disturbance leaves tau_D unchanged.** The paper's stopping case is
exactly this: when the person stops disturbing, ``tau_HR = tau_R`` and eq. 1 gives
``tau_D_new = tau_D_old``. On a real (or realistically simulated) robot, an undisturbed replay is
not bit-identical to the tracked run: it differs by the robot's repeatability error. Applying
eq. 1 then would write that noise into ``tau_D`` with gain ``alpha`` at every idle iteration and
make ``tau_D`` random-walk (measured on the elastic arm: 0.5 cm -> 1 cm after a few idle
iterations). So the loop applies eq. 1 only when the replay recorded a non-zero disturbance,
which is what the paper's derivation assumes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from incremp.errors import ShapeError, check_finite
from incremp.teaching.limits import (
    SMOOTHING_TIME,
    LimitProjection,
    project_into_limits,
    robot_position_limits,
)
from incremp.teaching.protocols import Execution, Robot, Teacher, Trajectory


def check_alpha(alpha: float) -> float:
    """Return ``alpha`` as a float, or raise ``ValueError`` unless it lies in [0, 1] (eq. 1)."""
    a = float(alpha)
    if not (0.0 <= a <= 1.0):
        raise ValueError(f"alpha must lie in [0, 1] (eq. 1), got {alpha!r}")
    return a


def refine(
    tau_D: ArrayLike, tau_R: ArrayLike, tau_HR: ArrayLike, alpha: float = 1.0
) -> NDArray[np.float64]:
    """The update of eq. 1: ``tau_D + alpha * (tau_HR - tau_R)``.

    Args:
        tau_D: ``(n_steps, n_dims)`` the desired trajectory that was tracked.
        tau_R: ``(n_steps, n_dims)`` what the robot did when tracking it.
        tau_HR: ``(n_steps, n_dims)`` what the robot did when its recorded commands were
            replayed while the person disturbed it.
        alpha: step size in [0, 1]; the paper uses 1.

    Returns:
        The new desired trajectory, a new array (the inputs are not modified).
    """
    a = check_alpha(alpha)
    d, r, h = (np.asarray(x, dtype=float) for x in (tau_D, tau_R, tau_HR))
    if not (d.shape == r.shape == h.shape):
        raise ShapeError(
            f"tau_D, tau_R and tau_HR must have one shape; got {d.shape}, {r.shape}, {h.shape}"
        )
    for name, x in (("tau_D", d), ("tau_R", r), ("tau_HR", h)):
        check_finite(name, x)
    return d + a * (h - r)


@dataclass(frozen=True)
class Iteration:
    """One pass through the loop of Fig. 2.

    Attributes:
        index: 0 for the first iteration of a context.
        tau_desired: the trajectory that was tracked (``tau_D``).
        tracked: the feedback run (``tau_R``, ``u_R``).
        replayed: the feedforward run with the person (``tau_HR``), or ``None`` if the person
            was satisfied after watching the tracked run.
        updated: whether eq. 1 changed ``tau_D`` (a disturbance was recorded).
        tau_desired_next: ``tau_D`` after this iteration (eq. 1, then kept inside the robot's
            joint position limits).
        projection: how far eq. 1's ``tau_D`` lay outside the robot's position limits and was
            projected back, or ``None`` if it lay inside (or the robot has no limits).
        start_projection: the same for ``tau_desired`` itself, on the first iteration of a
            context only (a model's inference outside the limits); ``None`` otherwise.
    """

    index: int
    tau_desired: Trajectory
    tracked: Execution
    replayed: Execution | None
    updated: bool
    tau_desired_next: Trajectory
    projection: LimitProjection | None = None
    start_projection: LimitProjection | None = None

    def kept_inside(self) -> dict | None:
        """What was kept inside the joint limits, or ``None`` if nothing was.

        ``{"next": ..., "start": ...}``: :meth:`LimitProjection.to_dict` of :attr:`projection`
        and :attr:`start_projection`, those that are set (the console sends it, the store keeps
        it).
        """
        parts = {key: p.to_dict() for key, p in
                 (("next", self.projection), ("start", self.start_projection)) if p is not None}
        return parts or None


@dataclass(frozen=True)
class RefinementResult:
    """Every iteration of one refinement loop.

    Attributes:
        iterations: in order; the last one's ``tau_desired_next`` is the final ``tau_D``.
        stopped_by: ``"teacher"`` (satisfied), or ``"max_iterations"``.
    """

    iterations: list[Iteration] = field(default_factory=list)
    stopped_by: str = "teacher"

    @property
    def tau_desired(self) -> Trajectory:
        """The final desired trajectory."""
        return self.iterations[-1].tau_desired_next

    @property
    def n_refinements(self) -> int:
        """How many iterations changed ``tau_D``."""
        return sum(it.updated for it in self.iterations)

    @property
    def first_execution(self) -> Execution:
        """The robot's first tracked run of the context (before any refinement)."""
        return self.iterations[0].tracked


class RefinementLoop:
    """Runs Fig. 2 for one context until the teacher is satisfied or ``max_iterations``.

    Args:
        robot: anything implementing :class:`~incremp.teaching.protocols.Robot`.
        teacher: anything implementing :class:`~incremp.teaching.protocols.Teacher`.
        alpha: step size of eq. 1, in [0, 1].
        max_iterations: the most replays (refinement attempts) per context; the loop then
            tracks the last ``tau_D`` once more so that every iteration's result is observed.
        smooth: optional callable mapping an update ``tau_HR - tau_R`` (``(n_steps, n_dims)``) to
            a smoothed one, e.g. its projection onto the ProMP basis.
        limit_smoothing: half-width (s) of the smooth projection into the robot's position
            limits (:func:`~incremp.teaching.limits.project_into_limits`; 0: a hard clip).
    """

    def __init__(
        self,
        robot: Robot,
        teacher: Teacher,
        *,
        alpha: float = 1.0,
        max_iterations: int = 10,
        smooth: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None,
        limit_smoothing: float = SMOOTHING_TIME,
    ):
        self.robot = robot
        self.teacher = teacher
        self.alpha = check_alpha(alpha)
        if int(max_iterations) < 0:
            raise ValueError(f"max_iterations must be >= 0, got {max_iterations!r}")
        self.max_iterations = int(max_iterations)
        self.smooth = smooth
        if not (float(limit_smoothing) >= 0):
            raise ValueError(f"limit_smoothing must be >= 0 s, got {limit_smoothing!r}")
        self.limit_smoothing = float(limit_smoothing)

    def keep_inside(self, tau: Trajectory) -> tuple[Trajectory, LimitProjection | None]:
        """``tau`` projected into the robot's position limits (``tau`` itself when inside)."""
        limits = robot_position_limits(self.robot, tau.n_dims)
        if limits is None:
            return tau, None
        names = getattr(self.robot, "joints", None)
        q, report = project_into_limits(
            tau.positions, limits, dt=tau.dt, smoothing_time=self.limit_smoothing,
            names=names if names is not None and len(names) == tau.n_dims else None,
        )
        return (tau, None) if report is None else (tau.with_positions(q), report)

    def run(
        self,
        context: ArrayLike,
        tau_desired: Trajectory,
        *,
        on_iteration: Callable[[Iteration], None] | None = None,
        max_iterations: int | None = None,
    ) -> RefinementResult:
        """Refine ``tau_desired`` for ``context``; returns every iteration's arrays.

        Args:
            context: ``(n_context,)``.
            tau_desired: where the refinement starts.
            on_iteration: called with every iteration as it ends.
            max_iterations: this run's budget of replays instead of the loop's (e.g. what is
                left of a resumed context's, see
                :meth:`~incremp.teaching.session.TeachingSession.replays_left`).
        """
        c = np.asarray(context, dtype=float)
        check_finite("context", c)
        budget = self.max_iterations if max_iterations is None else int(max_iterations)
        if budget < 0:
            raise ValueError(f"max_iterations must be >= 0, got {max_iterations!r}")
        tau, start = self.keep_inside(tau_desired)
        iterations: list[Iteration] = []
        for k in range(budget + 1):
            first = start if k == 0 else None
            tracked = self.robot.track(tau)
            self.teacher.watch(c, tau, tracked)
            stop = "teacher" if self.teacher.satisfied(c, tracked) else None
            if stop is None and k == budget:
                stop = "max_iterations"
            if stop is not None:  # a last tracked run, observed but not replayed
                it = Iteration(k, tau, tracked, None, False, tau, start_projection=first)
                iterations.append(it)
                if on_iteration is not None:
                    on_iteration(it)
                return RefinementResult(iterations, stop)
            replayed = self.robot.replay(tracked.commands, self.teacher)
            updated = replayed.disturbed
            projection = None
            if updated:
                next_tau, projection = self.keep_inside(self._eq1(tau, tracked, replayed))
            else:
                next_tau = tau
            it = Iteration(k, tau, tracked, replayed, updated, next_tau, projection, first)
            iterations.append(it)
            if on_iteration is not None:
                on_iteration(it)
            tau = next_tau
        raise AssertionError("unreachable")  # pragma: no cover

    def _eq1(self, tau: Trajectory, tracked: Execution, replayed: Execution) -> Trajectory:
        """Eq. 1, with the correction smoothed first if the loop was given ``smooth``."""
        tau_R = tracked.trajectory.positions
        tau_HR = replayed.trajectory.positions
        if self.smooth is not None:  # smooth the correction, keep eq. 1's form
            tau_HR = tau_R + np.asarray(self.smooth(tau_HR - tau_R), dtype=float)
        return tau.with_positions(refine(tau.positions, tau_R, tau_HR, self.alpha))
