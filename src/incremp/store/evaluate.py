"""Run a stored skill on a context in its own scene and score it with the task's success test.

``incremp skills eval NAME --context ...`` (:mod:`incremp.cli_skills`) is built on
:func:`evaluate`: the skill's current model predicts ``p(tau | c)`` (eqs. 14-17), the robot of the
skill's scene tracks the mean once (no teacher, no refinement) and the task scores the run.

The robot and the task come from :mod:`incremp.suite` (``suite.load(scene)``: ``robot``,
``task``, ``n_steps``); the task's ``check_context`` refuses a context outside its bounds and its
``score(context, execution) -> Score`` is the success test (``incremp.teaching.protocols``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from incremp.core.model import ContextualModel
from incremp.teaching.protocols import Execution, Robot, Score, Task, Trajectory


@dataclass(frozen=True)
class Evaluation:
    """One run of a skill.

    Attributes:
        skill: the skill's name.
        scene: the scene it ran in.
        context: the context ``c``.
        score: the task's score of the run.
        success_test: the task's success test, in words.
        desired: ``(n_steps, n_dims)`` the predicted mean ``mu_tau given c`` that was tracked.
        execution: the robot's run (``tau_R``, ``u_R``, extras such as the end-effector path).
        robot: the robot it ran on (for rendering).
        task: the task that scored it.
    """

    skill: str
    scene: str
    context: NDArray[np.float64]
    score: Score
    success_test: str
    desired: NDArray[np.float64]
    execution: Execution
    robot: Robot = field(repr=False, compare=False)
    task: Task = field(repr=False, compare=False)

    def as_dict(self) -> dict[str, Any]:
        """A JSON-able summary."""
        return {
            "skill": self.skill,
            "scene": self.scene,
            "context": self.context.tolist(),
            "score": {
                "name": self.score.name,
                "value": self.score.value,
                "units": self.score.units,
            },
            "success": self.score.success,
            "success_test": self.success_test,
        }


def scenario(scene: str):
    """``(robot, task, n_steps)`` of ``scene`` from :func:`incremp.suite.load`."""
    from incremp import suite

    s = suite.load(scene)
    return s.robot, s.task, s.n_steps


def success_test(scene: str, task: Task) -> str:
    """The task's success test in words, from the task's own parameters."""
    if scene == "ladder":
        return (
            f"the end effector comes within {100 * task.success_distance:.1f} cm of the ball's "
            "centre (its radius + the tolerance)"
        )
    if scene in ("golf", "golf-distance"):
        return "the ball drops into the hole"
    if scene == "obstacle":
        return f"the path misses the obstacle and passes both via points within {task.tolerance:g}"
    if scene == "particle":
        return f"both via points passed within {task.tolerance:g} in y"
    doc = (type(task).__doc__ or "").strip().split("\n")[0].rstrip(".")
    return doc or str(getattr(task, "name", type(task).__name__))


def evaluate(model: ContextualModel, skill: str, scene: str, context) -> Evaluation:
    """Track ``model``'s mean for ``context`` once on the scene's robot and score it.

    Raises:
        UnknownNameError: the scene is not known.
        ValueError / ContextOutOfBoundsError: the context is not one the task accepts.
    """
    robot, task, n_steps = scenario(scene)
    c = task.check_context(context)
    place_hole = getattr(task, "place_hole", None)
    if place_hole is not None:  # golf: move the hole to the context's distance
        place_hole(robot, c)
    mean = np.asarray(model.predict(c, n_steps).mean, dtype=float)
    execution = robot.track(Trajectory(mean, robot.dt))
    s = task.score(c, execution)
    score = Score(float(s.value), bool(s.success), str(s.name), str(s.units))
    test = success_test(scene, task)
    return Evaluation(skill, scene, c, score, test, mean, execution, robot, task)


def frames(result: Evaluation) -> list[NDArray[np.uint8]]:
    """Rendered images of a MuJoCo run; ``[]`` for the particle scenes (drawn, not rendered).

    Ladder: the arm when it is closest to the ball; golf: address, impact, the end of the roll.
    """
    from incremp.robots.render import render_poses

    robot, execution = result.robot, result.execution
    if result.scene == "ladder":
        ball = result.task.ball_position(result.context)
        d = np.linalg.norm(np.asarray(execution.extras["ee"]) - ball, axis=1)
        q = robot.qpos(execution.trajectory.positions[int(np.argmin(d))])
        return render_poses(robot.model, q, camera="overview", mocap={"ball": ball})
    if result.scene in ("golf", "golf-distance"):
        return _golf_frames(result)
    return []


def _golf_frames(result: Evaluation) -> list[NDArray[np.uint8]]:
    from incremp.robots.render import render_poses

    robot, execution = result.robot, result.execution
    o = result.task.outcome(result.context, execution)
    m = robot.model
    qa = int(m.joint("ball").qposadr[0])
    n = execution.trajectory.n_steps
    quat = np.asarray(execution.extras["ball_quat"])

    def pose(k: int) -> NDArray[np.float64]:
        q = robot.qpos(execution.trajectory.positions[min(k, n - 1)])
        q[qa : qa + 3] = o.path[min(k, len(o.path) - 1)]
        q[qa + 3 : qa + 7] = quat[min(k, n - 1)]
        return q

    impact = int(round(o.impact_time / robot.dt)) if np.isfinite(o.impact_time) else n // 2
    shots = [(0, "address"), (impact, "overview"), (len(o.path) - 1, "cup")]
    return [render_poses(m, pose(k), camera=cam)[0] for k, cam in shots]
