"""The arm scene: the elastic arm reaching a ball on the ladder (Sec. IV-B), pushed with the mouse.

The page draws the MuJoCo model in one perspective 3D view (three.js) from the model's own
geometry (:func:`~incremp.web.geometry.scene_geometry`, sent once in ``info()``) and the body
poses the server computes with MuJoCo's kinematics (``poses`` in every frame; ``poses`` of a
plan, every :data:`POSE_STRIDE` samples, for its ghost). During a replay the person grabs the
end effector's body with the mouse; MuJoCo's perturbation spring
(:class:`~incremp.web.perturbation.MujocoPerturbation`) pulls the grab point toward the mouse's
target point and that force is the teacher's disturbance applied at the end-effector site. An
untaught context's model holds the start pose, so its first replay is a kinesthetic
demonstration: the person guides the arm to the ball.
"""

from __future__ import annotations

import threading

import mujoco
import numpy as np
from numpy.typing import NDArray

from incremp.core.model import ContextualModel
from incremp.teaching.protocols import Execution, Observation, Trajectory
from incremp.web.drawing import prior_distribution, rounded
from incremp.web.geometry import body_poses, moving_bodies, scene_geometry
from incremp.web.perturbation import DEFAULT_MAX_FORCE, MujocoPerturbation

#: Bodies whose origins are drawn as the arm's joints, from the base out (when present).
CHAIN = ("base", "upper_arm", "forearm", "hand")
#: Stiffness k of the drag spring on the arm, 1/s^2. MuJoCo's default (100) gives 16 N/m at the
#: hand (effective mass 0.16 kg): the elastic drives' rotors, which hold the links through their
#: springs, are not in the links' J M^-1 J^T, so the arm resists far more than m_eff says. 2000
#: gives ~330 N/m at the hand, what the founding console's hand spring had (300 N/m).
ARM_STIFFNESS = 2000.0
#: Replay modes of the console -> the robot's command convention.
REPLAY_MODES = {"hold": "gravity_excluded", "literal": "total"}
#: Samples between the poses of a plan sent for its ghost.
POSE_STRIDE = 2


class ArmScene:
    """The BioRob-like arm on the ladder task.

    Args:
        task: the ladder task (default: the experiment's :class:`~incremp.tasks.ladder.LadderTask`).
        stiffness: ``k`` of MuJoCo's perturbation spring in 1/s^2; the force is ``k`` times the
            grab point's effective mass times the stretch, plus damping ``sqrt(k) m_eff v``.
            Default :data:`ARM_STIFFNESS` (``None``: the model's ``visual/map stiffness``).
        max_force: the largest drag force in N.
        replay: ``"hold"`` (default): the replay holds gravity at the measured configuration
            (``u_R - g(q_R) + g(q)``; the arm stays where the person lets go, as a Franka in
            guiding mode); ``"literal"``: the paper's feedforward replay of ``u_R`` (the arm
            sags when let go; what ``incremp reproduce`` uses).
    """

    name = "arm"
    context_names = ("height", "left_right")

    def __init__(self, task=None, *, stiffness: float | None = ARM_STIFFNESS,
                 max_force: float = DEFAULT_MAX_FORCE, replay: str = "hold"):
        from incremp import suite

        self._setup(suite.load("ladder", task=task), stiffness, max_force, replay)

    def _setup(self, scenario, stiffness, max_force, replay) -> None:
        """Take the robot, task and untaught model of ``scenario``; build the drag law."""
        if replay not in REPLAY_MODES:
            raise ValueError(f"unknown replay mode {replay!r}; valid: {', '.join(REPLAY_MODES)}")
        self.task, self.robot, self._untaught = scenario.task, scenario.robot, scenario.model
        self._n_steps = scenario.n_steps
        self.replay_mode = replay
        self.robot.command_convention = REPLAY_MODES[replay]
        self.law = MujocoPerturbation(self.robot, stiffness=stiffness, max_force=max_force)
        robot = self.robot
        m = robot.model
        self._model = m
        # Drawing runs in the teaching thread and in the server's event loop, while the robot
        # simulates: it must not share MjData with the robot or between threads. Link geometry
        # depends on the link joints only; the held joints stay at their hold angles.
        self._local = threading.local()
        self._qbase = robot.qpos(robot.hold_positions)
        self._qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in robot.joints])
        self._dofadr = np.array([m.jnt_dofadr[m.joint(j).id] for j in robot.joints])
        self._bodies = [m.body(b).id for b in CHAIN if _has(m, mujoco.mjtObj.mjOBJ_BODY, b)]
        self._site = m.site(robot.site).id
        self._moving = moving_bodies(m)
        self._boxes = self._ladder_boxes()

    @property
    def n_steps(self) -> int:
        """Samples of a desired trajectory (the scenario's; 3.2 s at 10 ms on the ladder)."""
        return self._n_steps

    def make_model(self) -> ContextualModel:
        """The ladder scenario's untrained model (the start pose held, for every context)."""
        return self._untaught.copy()

    def check_context(self, context) -> NDArray[np.float64]:
        """``[height, left_right]`` inside ``[1, 2] x [1, 3]``, or ``ValueError``."""
        return self.task.check_context(context)

    def random_context(self, rng: np.random.Generator) -> NDArray[np.float64]:
        """A context uniform over the task's bounds (``[height, left_right]`` on the ladder)."""
        b = self.task.context_bounds
        return rng.uniform(b[:, 0], b[:, 1])

    def _kinematics(self, q) -> mujoco.MjData:
        """This thread's MjData after forward kinematics at taught joint angles ``q``."""
        d = getattr(self._local, "data", None)
        if d is None:
            d = self._local.data = mujoco.MjData(self._model)
        d.qpos[:] = self._qbase
        d.qpos[self._qadr] = q
        mujoco.mj_kinematics(self._model, d)
        return d

    def ee_path(self, positions) -> NDArray[np.float64]:
        """``(n, 3)`` end-effector positions for joint positions ``(n, n_dims)``."""
        p = np.atleast_2d(np.asarray(positions, dtype=float))
        out = np.empty((p.shape[0], 3))
        for k, q in enumerate(p):
            out[k] = self._kinematics(q).site_xpos[self._site]
        return out

    def _ladder_boxes(self) -> list[dict]:
        m = self._model
        d = self._kinematics(self.robot.hold_positions)
        if not _has(m, mujoco.mjtObj.mjOBJ_BODY, "ladder"):
            return []
        body = m.body("ladder").id
        out = []
        for g in range(m.ngeom):
            if m.geom_bodyid[g] == body and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
                out.append({"center": rounded(d.geom_xpos[g]), "half": rounded(m.geom_size[g])})
        return out

    def info(self) -> dict:
        """The ladder, the six ball positions, the arm at rest, the drag spring and the timing."""
        from incremp.tasks.ladder import CONTEXT_RANGE, CONTEXTS

        task = self.task
        return {
            "robot": "arm",
            "input": "drag",
            "context_names": list(self.context_names),
            "context_range": [list(r) for r in CONTEXT_RANGE],
            "ball_radius": task.radius,
            "success_distance": task.success_distance,
            "spots": [rounded(task.ball_position(c)) for c in CONTEXTS],
            "boxes": self._boxes,
            "rest": self._points(self.robot.initial_positions, self.robot.initial_point),
            "rest_poses": self._poses(self.robot.initial_positions),
            "geometry": scene_geometry(self._model, self._kinematics(self.robot.initial_positions),
                                       hide=("ball",)),
            "grab_body": self._model.body(self.law.body).name,
            "drag": self.law.describe(),
            "replay": self.replay_mode,
            "pose_stride": POSE_STRIDE,
            "dt": self.robot.dt,
            "n_steps": self.n_steps,
        }

    def _points(self, q, ee=None) -> list:
        """``[[x, y, z], ...]``: the floor under the base, the chain's bodies, the end effector."""
        d = self._kinematics(np.asarray(q, dtype=float))
        pts = [d.xpos[b].copy() for b in self._bodies]
        floor = pts[0].copy() if pts else np.zeros(3)
        floor[2] = 0.0
        tip = d.site_xpos[self._site].copy() if ee is None else np.asarray(ee, dtype=float)
        return rounded(np.vstack([floor[None], *[p[None] for p in pts], tip[None]]))

    def _poses(self, q) -> list[float]:
        """The moving bodies' poses at taught joint angles ``q`` (see ``body_poses``)."""
        return body_poses(self._kinematics(np.asarray(q, dtype=float)), self._moving)

    def trajectory(self, tau: Trajectory) -> dict:
        """``{"ee": end-effector path, "poses": body poses every POSE_STRIDE samples}``."""
        q = np.atleast_2d(tau.positions)
        return {"ee": rounded(self.ee_path(q)),
                "poses": [self._poses(qk) for qk in q[::POSE_STRIDE]]}

    def execution(self, execution: Execution) -> dict:
        """``{"ee": path, "poses": every POSE_STRIDE samples, "force": per step (replays)}``.

        The page moves its drag plane with a tracked run's poses (what the replay repeats).
        """
        q = np.atleast_2d(execution.trajectory.positions)
        out = {"ee": rounded(execution.extras["ee"]),
               "poses": [self._poses(qk) for qk in q[::POSE_STRIDE]]}
        if execution.disturbance is not None:
            out["force"] = rounded(execution.disturbance)
        return out

    def frame(self, execution: Execution, step: int) -> dict:
        """The arm's points at ``step`` of a recorded run."""
        ee = execution.extras["ee"][step]
        q = execution.trajectory.positions[step]
        return {"points": self._points(q, ee), "ee": rounded(ee), "poses": self._poses(q)}

    def live_frame(self, observation: Observation) -> dict:
        """The arm's points now (end effector as measured)."""
        return {"points": self._points(observation.q, observation.point),
                "ee": rounded(observation.point), "poses": self._poses(observation.q)}

    def score(self, execution: Execution, context) -> dict:
        """``{"distance": closest approach to the ball (m), "success": bool}``."""
        outcome = self.task.outcome(context, execution)
        return {"distance": outcome.min_distance, "success": outcome.success}

    def bands(self, model: ContextualModel, context) -> dict:
        """``{"ee": mean end-effector path, "tube": +-2 sigma radii}`` of p(tau) or p(tau | c)."""
        if context is None:
            dist = prior_distribution(model, self.n_steps)
        else:
            dist = model.predict(context, n_steps=self.n_steps)
        out = {"ee": rounded(self.ee_path(dist.mean)),
               "tube": rounded(self.tube_radii_of_blocks(dist.mean, step_covariances(
                   dist, model.promp.basis_matrix(self.n_steps))))}
        if context is not None:
            out["ball"] = rounded(self.ball(context))
        return out

    def ball(self, context) -> NDArray[np.float64]:
        """Where the target of ``context`` is drawn (m, world frame)."""
        return self.task.ball_position(context)

    def tube_radii(self, mean, cov) -> NDArray[np.float64]:
        """Radius of the +-2 sigma tube of the end effector at each step, in metres.

        The joint covariance of each step (the diagonal block of eq. 9 / 17's covariance) is
        mapped to the end effector through the site Jacobian at the mean,
        ``Sigma_ee = J Sigma_q J^T``; the radius is two standard deviations along its widest
        axis (``2 sqrt(lambda_max)``).
        """
        mean = np.atleast_2d(mean)
        n, nd = mean.shape
        blocks = np.asarray(cov).reshape(n, nd, n, nd)
        return self.tube_radii_of_blocks(mean, blocks[np.arange(n), :, np.arange(n), :])

    def tube_radii_of_blocks(self, mean, blocks) -> NDArray[np.float64]:
        """:meth:`tube_radii` from the ``(n_steps, n_dims, n_dims)`` per-step covariances."""
        mean = np.atleast_2d(mean)
        n = mean.shape[0]
        m = self._model
        jac = np.zeros((3, m.nv))
        out = np.empty(n)
        for k in range(n):
            d = self._kinematics(mean[k])
            mujoco.mj_comPos(m, d)
            mujoco.mj_jacSite(m, d, jac, None, self._site)
            j = jac[:, self._dofadr]
            s_ee = j @ blocks[k] @ j.T
            out[k] = 2.0 * np.sqrt(max(0.0, float(np.linalg.eigvalsh(s_ee)[-1])))
        return out


def step_covariances(dist, psi) -> NDArray[np.float64]:
    """The diagonal blocks of eq. 9 / 17's covariance: ``(n_steps, n_dims, n_dims)``.

    ``Sigma_t = sigma^2 I + Psi_t Sigma_w Psi_t^T`` for each step ``t`` alone, with ``psi`` the
    ``(n_steps, N)`` basis matrix, without forming the full ``(n_steps n_dims)^2`` matrix of
    ``dist.cov()``: for 301 steps of 7 joints that is a 2107 x 2107 product which took
    220-530 ms of both cores at every context start, and starved the console's other threads
    (the heartbeat's, the event loop) under load.
    """
    nd = dist.n_dims
    n = psi.shape[1]
    w = np.asarray(dist.weight_cov).reshape(nd, n, nd, n)
    blocks = np.einsum("tn,dnem,tm->tde", psi, w, psi, optimize=True)
    blocks += dist.noise_var * np.eye(nd)
    return blocks


def _has(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> bool:
    return mujoco.mj_name2id(model, kind, name) >= 0
