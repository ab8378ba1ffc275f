"""The console's drag law is MuJoCo's perturbation spring (issue 13, item 2)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from incremp.teaching.protocols import Observation
from incremp.web.perturbation import MujocoPerturbation
from incremp.web.teacher import BrowserTeacher, InputState


@pytest.fixture(scope="module")
def robot():
    from incremp.tasks.ladder import LadderTask

    return LadderTask().robot()


def dense_effective_mass(law, d, point, body) -> float:
    """3 / tr(J M^-1 J^T) with the dense mass matrix and numpy's inverse (the reference)."""
    m = law.model
    jac = np.zeros((3, m.nv))
    mujoco.mj_jac(m, d, jac, None, point, body)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    return 3.0 / np.trace(jac @ np.linalg.inv(full) @ jac.T)


@settings(max_examples=25, deadline=None)
@given(q=st.lists(st.floats(-0.8, 0.8), min_size=3, max_size=3),
       qdot=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
       offset=st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3))
def test_force_is_stiffness_times_effective_mass_plus_damping(robot, q, qdot, offset):
    law = MujocoPerturbation(robot, max_force=1e6)
    q, qdot = np.array(q), np.array(qdot)
    d = law.state(q, qdot)
    site = d.site_xpos[law.site].copy()
    grab = law.grab_at(d, site)
    m_eff = dense_effective_mass(law, d, site, law.body)
    assert law.effective_mass(d, grab) == pytest.approx(m_eff, rel=1e-9)
    jac = np.zeros((3, law.model.nv))
    mujoco.mj_jac(law.model, d, jac, None, site, law.body)
    v = jac @ d.qvel
    target = site + np.array(offset)
    k = law.stiffness
    expected = k * m_eff * (target - site) - np.sqrt(k) * m_eff * v  # mjv_applyPerturbForce
    np.testing.assert_allclose(law.force(d, grab, target), expected, rtol=1e-9, atol=1e-12)


def test_defaults_cap_and_release(robot):
    law = MujocoPerturbation(robot)
    assert law.stiffness == robot.model.vis.map.stiffness == 100.0  # MuJoCo's default
    assert law.max_force == 20.0
    q = robot.initial_positions
    d = law.state(q)
    p = d.site_xpos[law.site].copy()
    obs = Observation(0.0, 0, q, np.zeros_like(q), p, np.zeros(3))
    far = law(InputState(target=p + [0.0, 0.0, 50.0], grab_key=1), obs)
    np.testing.assert_allclose(far, [0.0, 0.0, 20.0], atol=1e-9)  # capped, direction kept
    np.testing.assert_array_equal(law(InputState(target=None), obs), np.zeros(3))  # let go
    with pytest.raises(ValueError, match="max_force"):
        MujocoPerturbation(robot, max_force=0.0)
    with pytest.raises(ValueError, match="stiffness"):
        MujocoPerturbation(robot, stiffness=float("nan"))


def test_every_link_feels_the_same_spring_acceleration(robot):
    """m_eff scales the force: the grab point's acceleration ~ k * stretch for any body mass."""
    light = MujocoPerturbation(robot, max_force=1e6)
    d = light.state(robot.initial_positions)
    p = d.site_xpos[light.site].copy()
    grab = light.grab_at(d, p)
    f = light.force(d, grab, p + [0.0, 0.01, 0.0])
    m_eff = light.effective_mass(d, grab)
    np.testing.assert_allclose(np.linalg.norm(f) / m_eff, light.stiffness * 0.01, rtol=1e-9)


def test_a_new_grab_is_a_new_grab_point():
    teacher = BrowserTeacher(None, 0.01, decide=lambda: True)
    teacher.set_target([0.0, 0.0, 1.0], 1, grab=[0.0, 0.0, 0.9])
    first = teacher.input_state()
    teacher.set_target([0.0, 0.1, 1.0], 2)  # the mouse moves: the same grab
    assert teacher.input_state().grab_key is first.grab_key
    np.testing.assert_array_equal(teacher.input_state().grab, [0.0, 0.0, 0.9])
    teacher.set_target(None, 3)  # let go
    assert teacher.input_state().grab_key is None and teacher.input_state().grab is None
    teacher.set_target([0.0, 0.0, 1.0], 4, grab=[0.0, 0.0, 0.9])  # grabbed again
    assert teacher.input_state().grab_key is not first.grab_key


def test_the_tube_is_two_sigma_of_the_end_effector_under_small_joint_noise():
    """tube_radii (J Sigma_q J^T, widest axis) against Monte Carlo through forward kinematics."""
    from incremp.web.arm import ArmScene

    scene = ArmScene()
    model = scene.make_model()
    dist = model.predict(np.array([1.5, 2.0]), n_steps=scene.n_steps)
    scale = 1e-4  # small joint spread: the linearization must then be accurate
    cov = np.asarray(dist.cov()) * scale
    mean = np.asarray(dist.mean)
    radii = scene.tube_radii(mean, cov)
    n, nd = mean.shape
    blocks = cov.reshape(n, nd, n, nd)
    rng = np.random.default_rng(0)
    for k in (0, n // 2, n - 1):
        q = rng.multivariate_normal(mean[k], blocks[k, :, k, :], size=2000)
        ee = scene.ee_path(q)
        widest = np.linalg.eigvalsh(np.cov(ee.T))[-1]
        assert radii[k] == pytest.approx(2 * np.sqrt(widest), rel=0.1), k


@pytest.mark.parametrize("context", [None, np.array([1.2, 2.5])])
def test_the_tube_from_per_step_blocks_equals_the_tube_from_the_full_covariance(context):
    """bands() takes each step's covariance alone (eq. 9 / 17's diagonal blocks), not the
    full (n_steps n_dims)^2 matrix: the same radii, to rounding."""
    from incremp.web.arm import ArmScene, step_covariances
    from incremp.web.drawing import prior_distribution

    scene = ArmScene()
    model = scene.make_model()
    rng = np.random.default_rng(3)
    for _ in range(3):  # a few demonstrations: a posterior with correlations across joints
        c = rng.uniform([1.0, 1.0], [2.0, 3.0])
        w = rng.normal(size=model.promp.n_weights) * 0.05
        model.partial_fit_weights(w, c)
    dist = (prior_distribution(model, scene.n_steps) if context is None
            else model.predict(context, n_steps=scene.n_steps))
    full = np.asarray(dist.cov())
    n, nd = dist.mean.shape
    blocks = step_covariances(dist, model.promp.basis_matrix(scene.n_steps))
    np.testing.assert_allclose(blocks, full.reshape(n, nd, n, nd)[np.arange(n), :,
                                                                  np.arange(n), :],
                               rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(scene.tube_radii_of_blocks(dist.mean, blocks),
                               scene.tube_radii(dist.mean, full), rtol=1e-9, atol=1e-13)
    assert scene.bands(model, context)["tube"] == pytest.approx(
        [round(float(r), 4) for r in scene.tube_radii(dist.mean, full)], abs=1e-4)


def test_the_app_hands_the_pages_grab_point_to_the_teacher(tmp_path):
    from starlette.testclient import TestClient

    from incremp.web.app import create_app
    from incremp.web.manager import TeachingManager
    from incremp.web.scenes import ParticleScene

    manager = TeachingManager(ParticleScene(), tmp_path / "s.db", track_speed=0.0)
    app = create_app(manager, hosts=("testserver",))
    with TestClient(app, headers={"X-Incremp-Token": app.state.token}) as client, \
            client.websocket_connect("/ws") as ws:
        assert ws.receive_json()["type"] == "welcome"
        ws.send_json({"type": "drag", "target": [0.1, 0.2, 0.3], "grab": [0.0, 0.0, 0.02],
                      "id": 5})
        ws.send_json({"type": "ping", "t": 1})
        while ws.receive_json()["type"] != "pong":
            pass
        state = manager.teacher.input_state()
    np.testing.assert_array_equal(state.grab, [0.0, 0.0, 0.02])
    np.testing.assert_array_equal(state.target, [0.1, 0.2, 0.3])
    assert state.id == 5 and state.grab_key is not None


@settings(max_examples=15, deadline=None)
@given(q=st.lists(st.floats(-0.8, 0.8), min_size=3, max_size=3),
       body=st.sampled_from(["upper_arm", "forearm", "hand"]),
       local=st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3))
def test_any_link_is_grabbed_where_the_page_says(robot, q, body, local):
    """A grab on any body (MuJoCo's select + localpos): its own effective mass, its push point."""
    law = MujocoPerturbation(robot, max_force=1e6)
    q = np.array(q)
    d = law.state(q)
    b = law.model.body(body).id
    point = d.xpos[b] + d.xmat[b].reshape(3, 3) @ np.array(local)
    jac = np.zeros((3, law.model.nv))
    mujoco.mj_jac(law.model, d, jac, None, point, b)
    assume(np.abs(jac).max() > 1e-3)  # a point on every joint axis cannot be pushed
    obs = Observation(0.0, 0, q, np.zeros(3), d.site_xpos[law.site].copy(), np.zeros(3))
    f = law(InputState(target=point + [0.0, 0.0, 0.01], grab=np.array(local), grab_key=1,
                       body=body), obs)
    where = law.push_point()
    assert where[0] == b
    np.testing.assert_array_equal(where[1], local)
    m_eff = dense_effective_mass(law, law.state(q), point, b)
    np.testing.assert_allclose(f, [0.0, 0.0, law.stiffness * m_eff * 0.01], rtol=1e-9, atol=1e-12)
    law(InputState(target=None), obs)  # let go: no push point
    assert law.push_point() is None


def test_only_bodies_the_taught_joints_move_can_be_grabbed(robot):
    from incremp.errors import UnknownNameError

    law = MujocoPerturbation(robot)
    assert {"upper_arm", "forearm", "hand"} <= set(law.bodies)
    assert "world" not in law.bodies and "ladder" not in law.bodies
    with pytest.raises(UnknownNameError, match="'ladder'.*valid choices:.*forearm"):
        law.check_body("ladder")
    teacher = BrowserTeacher(law, 0.01, decide=lambda: True)
    with pytest.raises(UnknownNameError, match="nonsense"):
        teacher.set_target([0.0, 0.0, 1.0], 1, grab=[0.0, 0.0, 0.0], body="nonsense")
    assert teacher.input_state().target is None  # refused: nothing held
    teacher.set_target([0.0, 0.0, 1.0], 2, grab=[0.0, 0.0, 0.0], body="forearm")
    first = teacher.input_state()
    assert first.body == "forearm"
    teacher.set_target([0.0, 0.0, 1.1], 3, grab=[0.0, 0.0, 0.0], body="hand")  # another body
    assert teacher.input_state().grab_key is not first.grab_key
    assert teacher.input_state().body == "hand"


class _Push:
    """A teacher pushing with a constant force at a named point (or the site: where=None)."""

    def __init__(self, force, where=None):
        self.force, self.where = np.asarray(force, dtype=float), where

    def disturbance(self, observation):
        return self.force

    def push_point(self):
        return self.where


def test_the_robot_applies_the_push_at_the_grabbed_bodys_point():
    """The site named as a push point equals the default push; a push on the upper arm is not it.

    The upper-arm push is checked against MuJoCo's own mj_applyFT: the generalized force of the
    recorded wrench equals that of the force at the world point, at every sample's state.
    """
    from incremp.tasks.ladder import LadderTask
    from incremp.teaching.protocols import Trajectory

    robot = LadderTask().robot(replay_noise=0.0)  # replays repeat exactly
    m = robot.model
    u = robot.track(Trajectory(np.tile(robot.initial_positions, (51, 1)), robot.dt)).commands
    f = np.array([0.0, 3.0, 2.0])
    site_body = int(m.site_bodyid[m.site(robot.site).id])
    site_local = m.site_pos[m.site(robot.site).id].copy()
    default = robot.replay(u, _Push(f))
    named = robot.replay(u, _Push(f, (site_body, site_local)))
    np.testing.assert_allclose(named.trajectory.positions, default.trajectory.positions,
                               atol=1e-12)
    arm = m.body("upper_arm").id
    pushed = robot.replay(u, _Push(f, (arm, np.array([0.0, 0.0, 0.05]))))
    assert np.abs(pushed.trajectory.positions - default.trajectory.positions).max() > 1e-3
    np.testing.assert_array_equal(pushed.disturbance[-1], f)  # the person's force, recorded
    with pytest.raises(ValueError, match="push point"):
        robot.replay(u, _Push(f, (m.nbody, np.zeros(3))))


def test_site_wrench_is_mujocos_force_at_a_point(robot):
    """The xfrc row the robot writes for a push on any body == mj_applyFT's generalized force."""
    from incremp.robots.mujoco import site_wrench

    m = robot.model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(3)
    d.qpos[:] = rng.uniform(-0.5, 0.5, m.nq)
    mujoco.mj_forward(m, d)
    for name in ("upper_arm", "forearm", "hand"):
        b = m.body(name).id
        point = d.xpos[b] + d.xmat[b].reshape(3, 3) @ rng.uniform(-0.05, 0.05, 3)
        f = rng.normal(size=3)
        reference = np.zeros(m.nv)
        mujoco.mj_applyFT(m, d, f, np.zeros(3), point, b, reference)
        d.xfrc_applied[:] = 0.0
        d.xfrc_applied[b] = site_wrench(point, d.xipos[b], f)
        got = np.zeros(m.nv)
        mujoco.mj_applyFT(m, d, d.xfrc_applied[b, :3], d.xfrc_applied[b, 3:], d.xipos[b], b, got)
        np.testing.assert_allclose(got, reference, atol=1e-12)


def test_the_app_hands_the_grabbed_body_to_the_teacher(tmp_path):
    from starlette.testclient import TestClient

    from incremp.web.app import create_app
    from incremp.web.manager import TeachingManager
    from incremp.web.scenes import make_scene

    manager = TeachingManager(make_scene("arm"), tmp_path / "s.db", track_speed=0.0)
    app = create_app(manager, hosts=("testserver",))
    with TestClient(app, headers={"X-Incremp-Token": app.state.token}) as client, \
            client.websocket_connect("/ws") as ws:
        assert ws.receive_json()["type"] == "welcome"
        ws.send_json({"type": "drag", "target": [0.1, 0.2, 0.3], "grab": [0.0, 0.0, 0.02],
                      "body": "forearm", "id": 5})
        ws.send_json({"type": "drag", "target": [0.1, 0.2, 0.3], "grab": [0.0, 0.0, 0.02],
                      "body": "ladder", "id": 6})
        msg = ws.receive_json()
        while msg["type"] != "error":
            msg = ws.receive_json()
        state = manager.teacher.input_state()
    assert "'ladder'" in msg["message"] and "forearm" in msg["message"]
    assert state.body == "forearm" and state.id == 5  # the bad one changed nothing
