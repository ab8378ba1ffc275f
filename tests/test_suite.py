"""incremp.suite (parts assembled by name) and the Task protocol every task implements."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from incremp import suite  # noqa: E402
from incremp.core.contextual import ContextualProMP  # noqa: E402
from incremp.errors import ContextOutOfBoundsError, UnknownNameError  # noqa: E402
from incremp.store.models import state_difference, state_of  # noqa: E402
from incremp.tasks.golf import GolfTask  # noqa: E402
from incremp.tasks.ladder import LadderTask  # noqa: E402
from incremp.tasks.obstacle import ObstacleTask  # noqa: E402
from incremp.tasks.particle import ParticleTask  # noqa: E402
from incremp.tasks.reach import ReachTask  # noqa: E402
from incremp.teaching.protocols import (  # noqa: E402
    CommandProfile,
    Execution,
    Robot,
    Score,
    Task,
    Teacher,
    Trajectory,
)

TASKS = [suite.task(name) for name in suite.names()] + [
    ReachTask(bounds=np.array([[0.1, 0.5], [-0.2, 0.2], [0.0, 0.4]])),
]


def test_the_tasks_of_the_scenarios():
    kinds = [type(suite.task(n)) for n in suite.names()]
    assert kinds == [ParticleTask, LadderTask, GolfTask, GolfTask, ObstacleTask]
    np.testing.assert_array_equal(suite.task("golf").context_bounds, [[1.5, 1.5]])  # one hole
    np.testing.assert_array_equal(suite.task("golf-distance").context_bounds, [[0.5, 3.0]])
    with pytest.raises(UnknownNameError, match="valid choices"):
        suite.task("pendulum")


def test_the_suite_names_the_five_scenarios_and_refuses_others():
    assert suite.names() == ["particle", "ladder", "golf", "golf-distance", "obstacle"]
    with pytest.raises(UnknownNameError) as info:
        suite.load("pendulum")
    message = str(info.value)
    assert "'pendulum'" in message and all(n in message for n in suite.names())
    with pytest.raises(UnknownNameError, match="valid choices: golf, golf-distance, ladder"):
        suite.make_model("pendulum", Trajectory(np.zeros((3, 2)), 0.1))
    with pytest.raises(ValueError, match="valid: single, mixture"):
        suite.make_model("particle", Trajectory(np.zeros((3, 2)), 0.1), kind="gp")


@pytest.mark.parametrize("task", TASKS, ids=lambda t: t.name)
def test_every_task_implements_the_protocol_and_names_its_bounds(task):
    assert isinstance(task, Task)
    b = np.asarray(task.context_bounds)
    n = len(task.context_names)
    assert b.shape == (n, 2) and len(task.context_units) == n and np.all(b[:, 0] <= b[:, 1])
    centre = b.mean(axis=1)
    out = task.check_context(centre)
    np.testing.assert_array_equal(out, centre)
    np.testing.assert_array_equal(task.check_context(b[:, 0]), b[:, 0])  # the bounds are in
    for i, name in enumerate(task.context_names):
        for side, step in ((1, 1e-6), (0, -1e-6)):
            c = centre.copy()
            c[i] = b[i, side] + step * max(1.0, abs(b[i, side]))
            with pytest.raises(ContextOutOfBoundsError) as info:
                task.check_context(c)
            assert f"{name} in [{b[i, 0]:g}, {b[i, 1]:g}]" in str(info.value)
            assert isinstance(info.value, ValueError)


def test_the_particle_score_is_eq_21_and_success_is_both_via_points_within_tolerance():
    task = ParticleTask()
    x = np.linspace(0, 5, 501)
    y = np.where(x < 2.8, 1.0, -1.0)  # y(2) = 1, y(3.6) = -1
    tau = Trajectory(np.column_stack([x, y]), 0.01)
    run = Execution(tau, CommandProfile(np.zeros((501, 1)), 0.01, "force"))
    s = task.score(np.array([1.3, -1.0]), run)
    assert s.value == pytest.approx(0.5 * 0.3**2, abs=1e-12)  # eq. 21 by hand
    assert (s.success, s.name, s.units) == (True, "mse", "units^2")
    assert not task.score(np.array([1.6, -1.0]), run).success  # 0.6 > tolerance 0.5


def _old_particle_model():
    """The particle experiment's model as it was built before the suite (literal values)."""
    from incremp.robots.particle import Particle

    robot = Particle()
    zero = np.column_stack([robot.x(), np.zeros(robot.n_steps)])
    return ContextualProMP.with_prior(
        n_dims=2, n_context=2, n_basis=20, noise_var=1e-4, trajectory=zero,
        weight_std=np.array([1e-3, 5.0]), context_mean=np.array([0.0, 0.0]),
        context_std=np.array([1.0, 1.0]), strength=1.0,
    )


def test_the_particle_scenario_is_the_experiments_set_up():
    sc = suite.load("particle", seed=4)
    assert isinstance(sc.robot, Robot) and isinstance(sc.teacher, Teacher)
    assert sc.n_steps == sc.robot.n_steps == 501 and sc.alpha == 1.0 and sc.scene_xml is None
    assert state_difference(state_of(sc.model), state_of(_old_particle_model())) == 0.0
    # the person's generator is [seed, 1], as in the experiments
    again = suite.load("particle", seed=4).teacher.rng.normal(size=3)
    np.testing.assert_array_equal(again, np.random.default_rng([4, 1]).normal(size=3))


def test_the_obstacle_scenario_builds_both_model_kinds():
    single = suite.load("obstacle", model="single").model
    mixture = suite.load("obstacle", model="mixture").model
    c = np.array([1.0, -2.0])
    np.testing.assert_allclose(mixture.predict(c, 50).mean, single.predict(c, 50).mean)
    assert type(mixture).__name__ == "ContextualMixture"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ladder", "golf", "golf-distance"])
def test_the_mujoco_scenarios_assemble_and_score_a_run(name):
    sc = suite.load(name, seed=1)
    assert isinstance(sc.robot, Robot) and isinstance(sc.teacher, Teacher)
    assert sc.scene_xml is not None and sc.scene_xml.is_file()
    c = sc.task.check_context(np.asarray(sc.task.context_bounds).mean(axis=1))
    if name.startswith("golf"):
        c = np.array([suite.ONE_HOLE])
    mean = sc.model.predict(c, n_steps=sc.n_steps).mean
    score = sc.task.score(c, sc.robot.track(Trajectory(mean, sc.robot.dt)))
    assert isinstance(score, Score) and not score.success  # the untaught arm does not move
    assert np.isfinite(score.value)


def test_the_cli_lists_and_teaches_a_scenario(tmp_path, capsys):
    from incremp.cli import main
    from incremp.store import open_store

    assert main(["suite"]) == 0
    listing = capsys.readouterr().out
    assert all(name in listing for name in suite.names())
    assert "y1 in [-10, 10] units" in listing and "distance in [0.5, 3] m" in listing
    store = tmp_path / "s.db"
    assert main(["suite", "particle", "--contexts", "2", "--seed", "1", "--store", str(store),
                 "--no-progress"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("context")]
    assert len(lines) == 2 and all("first mse" in ln for ln in lines)
    with open_store(store, read_only=True) as s:
        info = s.skill("particle-seed1")
        assert info.n_demonstrations == 2 and s.verify("particle-seed1") < 1e-9
    assert main(["suite", "pendulum"]) == 2
    err = capsys.readouterr().err
    assert "valid choices: golf, golf-distance, ladder, obstacle, particle" in err


@pytest.mark.slow
def test_a_users_mjcf_is_taught_to_reach_points_inside_its_bounds():
    from incremp.robots import biorob
    from incremp.teaching.session import TeachingSession

    sc = suite.load_mujoco(
        biorob.scene_path("arm"), site="ee", joints=biorob.JOINTS, actuators=biorob.ACTUATORS,
        kp=biorob.KP, kd=biorob.KD, initial=biorob.START_POSE, duration=3.2,
        context_bounds=[[0.4, 0.6], [-0.2, 0.2], [0.1, 0.35]],
    )
    session = TeachingSession(sc.model, sc.robot, sc.teacher, n_steps=sc.n_steps, task=sc.task,
                              max_iterations=6)
    record = session.teach([0.5, 0.2, 0.3])
    assert not sc.task.score(record.context, record.first_execution).success  # untaught
    final = sc.task.score(record.context, record.refinement.iterations[-1].tracked)
    assert final.success and final.value <= sc.task.radius
    with pytest.raises(ContextOutOfBoundsError, match=r"z in \[0.1, 0.35\] m"):
        session.teach([0.5, 0.0, 0.9])


def test_the_cli_draws_its_bar_like_every_long_command(capsys):
    """``--progress`` / ``--no-progress``; by default a bar only on a terminal (not a pipe)."""
    from incremp.cli import main

    for flags, drawn in (([], False), (["--progress"], True), (["--no-progress"], False)):
        assert main(["suite", "particle", "--contexts", "1", *flags]) == 0
        assert ("particle contexts" in capsys.readouterr().err) is drawn, flags
