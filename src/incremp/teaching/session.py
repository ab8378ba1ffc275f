"""Algorithm 1: for each new context, infer, refine until the person stops, update the model.

For a context ``c``:

1. ``p(tau | c)`` from the model (eqs. 12-13, 16-17); ``tau_D`` is its mean;
2. the refinement loop of Fig. 2 (:class:`~incremp.teaching.refinement.RefinementLoop`), with
   every ``tau_D`` kept inside the robot's joint position limits;
3. ``w_M`` = least-squares weights of the final ``tau_D`` (eq. 4);
4. a *copy* of the model is updated with ``[w_M; c]`` (eqs. 18-20, or their conjugate-prior form);
   the listener (e.g. the skill store) commits it, and only then does the session switch to it.

This is the only implementation of Algorithm 1: the experiments, the web console and the CLI all
drive :class:`TeachingSession`. The model is any
:class:`~incremp.core.model.ContextualModel` (a :class:`~incremp.core.contextual.ContextualProMP`
or a :class:`~incremp.core.mixture.ContextualMixture`).

**Copy-on-accept.** ``session.model`` is never changed in place: readers on other threads (the
console's previews) may hold it while a context is taught, and a failed commit leaves nothing to
take back. **Resume.** A context interrupted after some iterations (the console was stopped)
continues from a :class:`ResumePoint`: its last recorded ``tau_D`` and iteration index. Its
budget of ``max_iterations`` replays counts the iterations already taught
(:meth:`TeachingSession.replays_left`): an interrupted context ends where an uninterrupted one
would have.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from incremp.core.model import ContextualModel
from incremp.errors import NotFittedError, ShapeError, check_finite
from incremp.teaching.limits import SMOOTHING_TIME
from incremp.teaching.protocols import Execution, Robot, Task, Teacher, Trajectory
from incremp.teaching.refinement import Iteration, RefinementLoop, RefinementResult, check_alpha


@dataclass(frozen=True)
class ResumePoint:
    """Where an interrupted demonstration continues.

    Attributes:
        demonstration_id: the incomplete demonstration in the store.
        context: its context.
        tau_desired: the ``tau_D`` to track next (the last recorded ``tau_desired_next``), or
            ``None`` to start from the model's inference.
        next_index: the index of the next iteration.
        last: the last recorded iteration, if any.
    """

    demonstration_id: int
    context: NDArray[np.float64]
    tau_desired: Trajectory | None
    next_index: int
    last: Iteration | None


class SessionListener(Protocol):
    """Receives every step of a teaching session (e.g. to write it to the skill store)."""

    def on_context_start(self, context: NDArray[np.float64], tau_inferred: Trajectory) -> None:
        """A new context begins; ``tau_inferred`` is where its refinement starts."""
        ...

    def on_context_resume(self, context: NDArray[np.float64], resume: ResumePoint) -> None:
        """An interrupted context continues (instead of :meth:`on_context_start`)."""
        ...

    def on_iteration(self, context: NDArray[np.float64], iteration: Iteration) -> None:
        """One refinement iteration finished (its index counts on from a resume point)."""
        ...

    def on_update(
        self, context: NDArray[np.float64], weights: NDArray[np.float64], model: ContextualModel
    ) -> None:
        """Commit ``model``, a copy of the session's model updated with ``[weights; context]``.

        If this raises, the session keeps its old model and re-raises.
        """
        ...


@dataclass(frozen=True)
class ContextRecord:
    """Everything that happened for one taught context.

    Attributes:
        context: ``(n_context,)``.
        tau_inferred: the model's mean trajectory for the context before teaching (or the
            given ``tau_desired``).
        inferred_std: ``(n_steps, n_dims)`` its standard deviation (zeros for a given one).
        refinement: every iteration of the loop (indices count on from a resume point).
        weights: ``w_M`` fitted to the final ``tau_D`` (eq. 4), the vector added to the model.
        n_samples: the model's sample count after the update.
        novelty: how far the context lay from what had been taught (before the update).
        resumed: whether the context continued from a :class:`ResumePoint`.
    """

    context: NDArray[np.float64]
    tau_inferred: Trajectory
    inferred_std: NDArray[np.float64]
    refinement: RefinementResult
    weights: NDArray[np.float64]
    n_samples: float
    novelty: float
    resumed: bool = False

    @property
    def first_execution(self) -> Execution:
        """The tracked run of the inferred trajectory (before the person did anything)."""
        return self.refinement.first_execution

    @property
    def n_refinements(self) -> int:
        """Iterations in which the person's disturbance changed ``tau_D``."""
        return self.refinement.n_refinements


class TeachingSession:
    """Teach a model context after context with a robot and a person (Algorithm 1).

    Args:
        model: the :class:`~incremp.core.model.ContextualModel` to teach; never changed in
            place: each update replaces :attr:`model` with an updated copy.
        robot: a :class:`~incremp.teaching.protocols.Robot`.
        teacher: a :class:`~incremp.teaching.protocols.Teacher`.
        n_steps: samples of the desired trajectory (its time step is ``robot.dt``).
        alpha: step size of eq. 1.
        max_iterations: the most refinement replays per context.
        listener: optional :class:`SessionListener`.
        smooth_updates: project each correction ``tau_HR - tau_R`` onto the model's basis before
            applying eq. 1 (removes high-frequency replay noise the basis cannot represent anyway).
        task: optional :class:`~incremp.teaching.protocols.Task`; contexts outside its bounds
            are refused (:class:`~incremp.errors.ContextOutOfBoundsError`).
        limit_smoothing: half-width (s) of the smooth projection of ``tau_D`` into the robot's
            position limits after eq. 1 (robots with ``position_limits`` only; see
            :mod:`incremp.teaching.limits`). Each iteration records what was projected.
    """

    def __init__(
        self,
        model: ContextualModel,
        robot: Robot,
        teacher: Teacher,
        *,
        n_steps: int,
        alpha: float = 1.0,
        max_iterations: int = 10,
        listener: SessionListener | None = None,
        smooth_updates: bool = False,
        task: Task | None = None,
        limit_smoothing: float = SMOOTHING_TIME,
    ):
        if int(n_steps) < 2:
            raise ValueError(f"n_steps must be >= 2, got {n_steps!r}")
        self.model = model
        self.robot = robot
        self.teacher = teacher
        self.task = task
        self.n_steps = int(n_steps)
        self.alpha = check_alpha(alpha)
        self.listener = listener
        smooth = None
        if smooth_updates:
            promp = model.promp

            def smooth(delta: NDArray[np.float64]) -> NDArray[np.float64]:
                return promp.trajectory(promp.weights(delta), delta.shape[0])

        self.loop = RefinementLoop(
            robot, teacher, alpha=self.alpha, max_iterations=max_iterations, smooth=smooth,
            limit_smoothing=limit_smoothing,
        )

    @property
    def max_iterations(self) -> int:
        """The most refinement replays per context (resumed ones included)."""
        return self.loop.max_iterations

    def replays_left(self, next_index: int) -> int:
        """Replays a context may still have when its next iteration is ``next_index``.

        The budget is per context, not per start: a context resumed at iteration ``k`` has
        ``max_iterations - k`` left (0 once it is used up: its ``tau_D`` is then tracked once
        more, and the loop ends with ``stopped_by == "max_iterations"`` unless the person is
        satisfied).
        """
        return max(0, self.loop.max_iterations - int(next_index))

    def check_context(self, context: ArrayLike) -> NDArray[np.float64]:
        """``context`` as a new ``(n_context,)`` array, or a clear error (shape, finite, bounds)."""
        c = np.array(context, dtype=float)  # a copy: the record must not alias the caller's array
        n = self.model.n_context
        if c.shape != (n,):
            raise ShapeError(f"context must have shape ({n},), got {c.shape}")
        check_finite("context", c)
        if self.task is not None:
            c = np.array(self.task.check_context(c), dtype=float)
        return c

    def infer(self, context: ArrayLike) -> tuple[Trajectory, NDArray[np.float64]]:
        """``tau_D = mean of p(tau | c)`` and its standard deviation (eqs. 12-17)."""
        c = self.check_context(context)
        dist = self.model.predict(c, n_steps=self.n_steps)
        return Trajectory(dist.mean, self.robot.dt), np.asarray(dist.std)

    def execute(self, context: ArrayLike) -> Execution:
        """Track the model's trajectory for ``context`` once, without teaching or learning."""
        tau, _ = self.infer(context)
        return self.robot.track(tau)

    def novelty(self, context: ArrayLike) -> float:
        """The model's novelty of ``context``, ``nan`` before anything is taught."""
        try:
            return float(self.model.novelty(self.check_context(context)))
        except NotFittedError:  # nothing taught yet (then infer() raises it too, unless the
            return float("nan")  # caller starts from its own tau_desired)

    def teach(
        self,
        context: ArrayLike,
        tau_desired: Trajectory | None = None,
        *,
        resume: ResumePoint | None = None,
    ) -> ContextRecord:
        """Run one pass of Algorithm 1's loop body for ``context`` and update the model.

        The update is applied to ``model.copy()``; the listener's ``on_update`` commits it, and
        only then is :attr:`model` replaced. Anything raised before (a robot fault, a NaN from a
        teacher, an overflowing prediction, a failed commit) leaves :attr:`model` as it was and
        propagates.

        Args:
            context: ``(n_context,)``.
            tau_desired: start the refinement from this trajectory instead of the model's
                inference (Algorithm 1's "initialize with a few demonstrations": e.g. a hanging
                or resting pose before a kinesthetic demonstration).
            resume: continue an interrupted context: the refinement starts from
                ``resume.tau_desired`` (if any), iteration indices count on from
                ``resume.next_index``, the replays already taught count against
                ``max_iterations`` (:meth:`replays_left`) and the listener hears
                ``on_context_resume`` instead of ``on_context_start``.
        """
        model = self.model
        c = self.check_context(context)
        novelty = self.novelty(c)
        tau_inferred, std = self._start(c, tau_desired)
        tau, offset = tau_inferred, 0
        if resume is not None:
            offset = int(resume.next_index)
            if resume.tau_desired is not None:
                tau = self._checked_start(resume.tau_desired, "resume.tau_desired")
        listener = self.listener
        on_iteration: Callable[[Iteration], None] | None = None
        if listener is not None:
            if resume is None:
                listener.on_context_start(c, tau_inferred)
            else:
                listener.on_context_resume(c, resume)

            def on_iteration(it: Iteration) -> None:
                listener.on_iteration(c, replace(it, index=it.index + offset) if offset else it)

        result = self.loop.run(c, tau, on_iteration=on_iteration,
                               max_iterations=self.replays_left(offset))
        if offset:
            its = [replace(it, index=it.index + offset) for it in result.iterations]
            result = RefinementResult(its, result.stopped_by)
        w = np.asarray(model.promp.weights(result.tau_desired.positions))  # eq. 4
        new = model.copy()
        new.partial_fit_weights(w, c)  # eqs. 18-20, on the copy
        if listener is not None:
            listener.on_update(c, w, new)  # commits; if it raises, self.model stays the old one
        self.model = new
        return ContextRecord(
            context=c,
            tau_inferred=tau_inferred,
            inferred_std=std,
            refinement=result,
            weights=w,
            n_samples=float(new.n_samples_),
            novelty=novelty,
            resumed=resume is not None,
        )

    def _start(
        self, c: NDArray[np.float64], tau_desired: Trajectory | None
    ) -> tuple[Trajectory, NDArray[np.float64]]:
        if tau_desired is None:
            return self.infer(c)
        tau = self._checked_start(tau_desired, "tau_desired")
        return tau, np.zeros_like(tau.positions)

    def _checked_start(self, tau: Trajectory, name: str) -> Trajectory:
        if tau.n_steps != self.n_steps or not np.isclose(tau.dt, self.robot.dt):
            raise ShapeError(
                f"{name} must have {self.n_steps} steps of {self.robot.dt} s, got "
                f"{tau.n_steps} steps of {tau.dt} s"
            )
        return tau
