"""The one place that puts robot + task + teacher + model together, by name.

Like dm_control's ``suite.load(domain, task)``: every experiment, the web console and the CLI get
their parts from here, so a scenario is assembled the same way wherever it is used::

    from incremp import suite
    scenario = suite.load("ladder", seed=3)
    session = TeachingSession(scenario.model, scenario.robot, scenario.teacher,
                              n_steps=scenario.n_steps, alpha=scenario.alpha,
                              task=scenario.task)

Names (:func:`names`):

* ``"particle"``: the 2D particle and its two via points (Sec. IV-A), the keyboard person;
* ``"ladder"``: the elastic arm reaching balls on a ladder (Sec. IV-B), the kinesthetic person;
* ``"golf"``: the arm putting one hole (Sec. IV-B, last paragraph), the putting person; the
  context is the hole distance, fixed at :data:`ONE_HOLE` (its bounds are ``[1.5, 1.5]``);
* ``"golf-distance"``: the same with the hole distance as a context in ``[0.5, 3]`` m (the
  hole starts at :data:`ONE_HOLE`);
* ``"obstacle"``: the particle with an obstacle between its via points (two modes),
  ``model="single"`` or ``"mixture"``.

Seeding: the robot's repeatability noise uses ``seed``, the simulated person
``numpy.random.default_rng([seed, 1])`` (as the experiments always did). An experiment that needs
more persons of a particle scenario, each drawing from a generator of its own (the obstacle
experiment's held-out contexts), gets them from :func:`teacher`.

A new scenario: a robot in :mod:`incremp.robots`, a task in :mod:`incremp.tasks`, a teacher in
:mod:`incremp.teachers`, then one builder function and one :data:`PRIORS` entry here (see
``docs/architecture.md``). A user's own MJCF: :func:`load_mujoco`.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from incremp.core.contextual import ContextualProMP
from incremp.core.mixture import ContextualMixture
from incremp.core.model import ContextualModel
from incremp.errors import UnknownNameError
from incremp.teaching.protocols import Robot, Task, Teacher, Trajectory


@dataclass(frozen=True)
class Prior:
    """Algorithm 1's "predefined values" of a scenario's untrained model (eqs. 10, 18-20).

    Attributes:
        weight_std: prior std of each ProMP weight (a scalar, or one per dimension).
        context_mean: prior mean of the context.
        context_std: prior std of the context.
        strength: pseudo-demonstrations the prior counts as (kappa0).
        n_basis: basis functions per dimension (the paper's N).
        noise_var: sigma^2 of eq. 2.
    """

    weight_std: float | tuple[float, ...]
    context_mean: float | tuple[float, ...]
    context_std: float | tuple[float, ...]
    strength: float
    n_basis: int = 20
    noise_var: float = 1e-4

    @property
    def n_context(self) -> int:
        """Context dimensions."""
        return int(np.size(self.context_mean))

    def settings(self) -> dict:
        """The four prior values as the experiments record them (``results.json``)."""
        d = asdict(self)
        return {k: d[k] for k in ("weight_std", "context_mean", "context_std", "strength")}


def _value(v: float | tuple[float, ...]):
    return np.asarray(v) if isinstance(v, tuple) else v


#: The prior of each scenario's model.
PRIORS: dict[str, Prior] = {
    # x is deterministic (x = t); y: +-10 units at 2 std; the zero trajectory passes both via
    # points at y = 0
    "particle": Prior((1e-3, 5.0), (0.0, 0.0), (1.0, 1.0), 1.0, noise_var=1e-4),
    # the start pose held, weak (0.01 pseudo-observations) so that taught data dominate
    "ladder": Prior(0.5, (1.5, 2.0), (0.5, 1.0), 0.01, noise_var=1e-6),
    "golf": Prior(0.5, 1.5, 0.5, 0.01, noise_var=1e-6),
    "obstacle": Prior((1e-3, 5.0), (0.0, 0.0), (1.0, 1.0), 0.1, noise_var=1e-4),
}
PRIORS["golf-distance"] = PRIORS["golf"]

#: the paper's one hole (m from the ball), and the middle of the taught distances
ONE_HOLE = 1.5

#: Model kinds :func:`make_model` builds.
MODEL_KINDS = ("single", "mixture")
#: ``mode_distance`` of the obstacle scenario's mixture (see :mod:`incremp.experiments.multimodal`).
MODE_DISTANCE = 0.75


def make_model(name: str, start: Trajectory, *, kind: str = "single") -> ContextualModel:
    """The untrained model of scenario ``name``: ``start`` is its mean for every context.

    Args:
        name: a scenario (one of :func:`names`; its :data:`PRIORS` entry is used).
        start: the trajectory the untrained model predicts (the particle's zero line, the arm's
            start pose held).
        kind: ``"single"`` (:class:`~incremp.core.contextual.ContextualProMP`, eq. 10) or
            ``"mixture"`` (:class:`~incremp.core.mixture.ContextualMixture`).

    Raises:
        UnknownNameError: an unknown scenario.
        ValueError: an unknown model kind.
    """
    try:
        p = PRIORS[name]
    except KeyError:
        raise UnknownNameError("scenario", name, PRIORS) from None
    prior = {
        "trajectory": start.positions,
        "weight_std": _value(p.weight_std),
        "context_mean": _value(p.context_mean),
        "context_std": _value(p.context_std),
        "strength": p.strength,
    }
    sizes = {"n_basis": p.n_basis, "noise_var": p.noise_var}
    if kind == "single":
        return ContextualProMP.with_prior(start.n_dims, p.n_context, **sizes, **prior)
    if kind == "mixture":
        return ContextualMixture.with_prior(
            start.n_dims, p.n_context, **sizes, mode_distance=MODE_DISTANCE, **prior
        )
    raise ValueError(f"unknown model kind {kind!r}; valid: {', '.join(MODEL_KINDS)}")


@dataclass(frozen=True)
class Scenario:
    """A robot, a task, a simulated person and the untrained model, ready to teach.

    Attributes:
        robot: the :class:`~incremp.teaching.protocols.Robot`.
        task: the :class:`~incremp.teaching.protocols.Task`.
        teacher: the simulated person (:class:`~incremp.teaching.protocols.Teacher`).
        model: the untrained :class:`~incremp.core.model.ContextualModel`.
        n_steps: samples of a desired trajectory.
        alpha: step size of eq. 1.
        scene_xml: the MJCF of a MuJoCo scene (``None`` for the particle).
    """

    robot: Robot
    task: Task
    teacher: Teacher
    model: ContextualModel
    n_steps: int
    alpha: float
    scene_xml: Path | None


def task(name: str) -> Task:
    """The task of scenario ``name`` alone (no robot is built: cheap).

    Raises:
        UnknownNameError: ``name`` is not a scenario.
    """
    from incremp.tasks.golf import GolfTask
    from incremp.tasks.ladder import LadderTask
    from incremp.tasks.obstacle import ObstacleTask
    from incremp.tasks.particle import ParticleTask

    factories: dict[str, Callable[[], Task]] = {
        "particle": ParticleTask,
        "ladder": LadderTask,
        "golf": lambda: GolfTask(name="golf", distance_range=(ONE_HOLE, ONE_HOLE)),
        "golf-distance": lambda: GolfTask(name="golf-distance"),
        "obstacle": ObstacleTask,
    }
    try:
        return factories[name]()
    except KeyError:
        raise UnknownNameError("scenario", name, factories) from None


_task = task  # the builders' `task` option shadows the function


def _teacher_rng(seed: int) -> np.random.Generator:
    return np.random.default_rng([seed, 1])


def teacher(name: str, rng: np.random.Generator, *, task: Task | None = None,
            params=None) -> Teacher:
    """The simulated person of particle scenario ``name`` alone, drawing from ``rng``.

    For an experiment that needs a person of its own (e.g. one per held-out context, each with
    its own seed) beside the scenario :func:`load` assembled. ``"particle"``: the keyboard
    person (``params``: :class:`~incremp.teachers.keyboard.KeyboardTeacherParams`);
    ``"obstacle"``: the person who passes the obstacle on the side with more room (``task``: the
    scenario's :class:`~incremp.tasks.obstacle.ObstacleTask`, default a new one; ``params``:
    :class:`~incremp.teachers.obstacle.ObstacleTeacherParams`).

    Raises:
        UnknownNameError: ``name`` is not a particle scenario.
    """
    from incremp.teachers.keyboard import KeyboardTeacher
    from incremp.teachers.obstacle import ObstacleTeacher

    factories: dict[str, Callable[[], Teacher]] = {
        "particle": lambda: KeyboardTeacher(rng, params),
        "obstacle": lambda: ObstacleTeacher(rng, task or _task("obstacle"), params),
    }
    try:
        return factories[name]()
    except KeyError:
        raise UnknownNameError("particle scenario", name, factories) from None


def _zero_line(robot) -> Trajectory:
    return Trajectory(np.column_stack([robot.x(), np.zeros(robot.n_steps)]), robot.dt)


def _particle(seed: int, *, params=None, teacher_params=None) -> Scenario:
    from incremp.robots.particle import Particle

    robot = Particle(params)
    person = teacher("particle", _teacher_rng(seed), params=teacher_params)
    model = make_model("particle", _zero_line(robot))
    return Scenario(robot, _task("particle"), person, model, robot.n_steps, 1.0, None)


def _obstacle(seed: int, *, model: str = "mixture", teacher_params=None) -> Scenario:
    from incremp.robots.particle import Particle

    robot, obstacle = Particle(), _task("obstacle")
    person = teacher("obstacle", _teacher_rng(seed), task=obstacle, params=teacher_params)
    m = make_model("obstacle", _zero_line(robot), kind=model)
    return Scenario(robot, obstacle, person, m, robot.n_steps, 1.0, None)


def _ladder(seed: int, *, task=None, **teacher_overrides) -> Scenario:
    from incremp.robots.biorob import scene_path
    from incremp.teachers.hand import ladder_teacher

    ladder = task or _task("ladder")
    robot = ladder.robot(seed=seed)
    teacher = ladder_teacher(ladder, seed=_teacher_rng(seed), **teacher_overrides)
    model = make_model("ladder", ladder.start_trajectory(robot))
    return Scenario(robot, ladder, teacher, model, ladder.n_steps, 1.0, scene_path("ladder"))


def _golf(name: str, distance: float):
    def build(seed: int, *, task=None, distance: float = distance, **teacher_overrides):
        from incremp.tasks.golf import SCENE
        from incremp.teachers.golf import PuttingTeacher

        golf = task or _task(name)
        robot = golf.robot(distance, seed=seed)
        teacher = PuttingTeacher(golf, seed=_teacher_rng(seed), **teacher_overrides)
        model = make_model(name, golf.start_trajectory(robot))
        return Scenario(robot, golf, teacher, model, golf.n_steps, 1.0, SCENE)

    return build


_BUILDERS: dict[str, Callable[..., Scenario]] = {
    "particle": _particle,
    "ladder": _ladder,
    "golf": _golf("golf", ONE_HOLE),
    "golf-distance": _golf("golf-distance", ONE_HOLE),
    "obstacle": _obstacle,
}


def names() -> list[str]:
    """The scenarios :func:`load` knows."""
    return list(_BUILDERS)


def load(name: str, *, seed: int = 0, **options) -> Scenario:
    """Assemble scenario ``name`` (one of :func:`names`).

    Args:
        name: the scenario.
        seed: seed of the robot's noise and (as ``[seed, 1]``) of the simulated person.
        **options: the scenario's options: ``"particle"``: ``params``, ``teacher_params``;
            ``"obstacle"``: ``model`` (``"single"`` or ``"mixture"``), ``teacher_params``;
            ``"ladder"``: ``task``, any :class:`~incremp.teachers.hand.HandTeacher` keyword;
            ``"golf"``, ``"golf-distance"``: ``task``, ``distance`` (where the hole starts),
            any :class:`~incremp.teachers.golf.PuttingTeacherParams` field.

    Raises:
        UnknownNameError: ``name`` is not a scenario (the message lists them).
    """
    try:
        build = _BUILDERS[name]
    except KeyError:
        raise UnknownNameError("scenario", name, _BUILDERS) from None
    return build(int(seed), **options)


def load_mujoco(
    xml: str | os.PathLike,
    *,
    site: str,
    joints: Sequence[str],
    actuators: Sequence[str],
    kp: ArrayLike,
    kd: ArrayLike,
    context_bounds: ArrayLike,
    duration: float = 3.0,
    radius: float = 0.03,
    seed: int = 0,
    **robot_options,
) -> Scenario:
    """A scenario for a user's own MJCF robot: reach a target point with ``site``.

    The context is the target point ``[x, y, z]`` (m, world frame) inside ``context_bounds``
    (``(3, 2)``); the task is :class:`~incremp.tasks.reach.ReachTask`, the person the
    kinesthetic :class:`~incremp.teachers.hand.HandTeacher`, the model starts at the robot's
    initial pose held (prior of the ladder scenario, its context prior from the bounds).

    Args:
        xml: the MJCF file.
        site: the site the person holds and that must reach the target.
        joints: the taught joints (as for :class:`~incremp.robots.mujoco.MujocoRobot`).
        actuators: every actuator the controller drives.
        kp: proportional gains per actuator.
        kd: derivative gains per actuator.
        context_bounds: ``(3, 2)`` ``[low, high]`` of the target point per axis.
        duration: length of a movement (s).
        radius: the target counts as reached within this distance (m).
        seed: as for :func:`load`.
        **robot_options: any other :class:`~incremp.robots.mujoco.MujocoRobot` keyword.
    """
    from incremp.robots.mujoco import MujocoRobot
    from incremp.tasks.reach import ReachTask
    from incremp.teachers.hand import HandTeacher

    robot_options.setdefault("seed", seed)
    robot = MujocoRobot(
        xml, joints=joints, actuators=actuators, site=site, kp=kp, kd=kd, **robot_options
    )
    task = ReachTask(bounds=np.asarray(context_bounds, dtype=float), radius=radius)
    n_steps = int(round(duration / robot.dt)) + 1
    start = Trajectory(np.repeat(robot.hold_positions[None, :], n_steps, axis=0), robot.dt)
    b = task.context_bounds
    prior = Prior(0.5, tuple(b.mean(axis=1)), tuple(np.maximum(np.ptp(b, axis=1) / 2, 1e-3)),
                  0.01, noise_var=1e-6)
    teacher = HandTeacher(task.target, radius=radius, tolerance=0.0, seed=_teacher_rng(seed),
                          demo_duration=max(0.5, duration - 0.7))
    model = ContextualProMP.with_prior(
        start.n_dims, 3, n_basis=prior.n_basis, noise_var=prior.noise_var,
        trajectory=start.positions, weight_std=prior.weight_std,
        context_mean=np.asarray(prior.context_mean), context_std=np.asarray(prior.context_std),
        strength=prior.strength,
    )
    return Scenario(robot, task, teacher, model, n_steps, 1.0, Path(xml))


__all__ = [
    "MODEL_KINDS",
    "PRIORS",
    "Prior",
    "Scenario",
    "load",
    "load_mujoco",
    "make_model",
    "names",
    "task",
    "teacher",
]
