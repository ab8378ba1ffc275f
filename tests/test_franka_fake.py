"""The Franka adapter's logic against a deterministic fake ``franky`` module.

The fake implements only the part of franky's API the adapter uses, with the same timing
semantics: a callback runs after each 1 ms cycle's command, and a reference, gain or torque set
in it is used from the next cycle on. Its arm is seven decoupled joints ``I qdd = tau - b qd``
(gravity excluded, as a Franka's commands are) with a linear end-effector map, so every result
here is exact and every error path (connection refused, reflex state before and during a motion,
connection lost mid-motion) can be triggered at a chosen step.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
import types

import numpy as np
import pytest

from incremp.errors import (
    ConventionError,
    MotionStopped,
    RobotConnectionError,
    RobotError,
    RobotFaultError,
    SafetyError,
)
from incremp.robots import franka
from incremp.robots.franka import CONVENTION, FrankaRobot, fr3_limits
from incremp.teaching.minjerk import minimum_jerk
from incremp.teaching.protocols import CommandProfile, Observation, Trajectory
from incremp.teaching.refinement import RefinementLoop
from incremp.teaching.safety import StopSignal, check_trajectory

Q0 = np.array([0.0, 0.0, 0.0, -1.57, 0.0, 1.57, 0.785])
GOAL = Q0 + np.array([0.4, 0.3, -0.2, 0.3, 0.2, -0.2, 0.3])
PERIOD = 0.001


# --------------------------------------------------------------------------- the fake


class FakeWorld:
    """Scenario knobs and the simulated arm shared by every fake Robot connection."""

    def __init__(self):
        self.refuse = False
        self.hang = 0.0  # seconds the connection takes (another client holds the robot)
        self.mode = "Idle"
        self.errors: list[str] = []
        self.recover_works = True
        self.reflex_at: int | None = None  # cycle of the next torque motion that trips a reflex
        self.disconnect_at: int | None = None  # cycle at which the connection drops
        self.late: set[int] = set()  # cycles of the next motion whose command arrives late
        self.skip: set[int] = set()  # cycles of the next motion whose state the client misses
        self.q = Q0.copy()
        self.dq = np.zeros(7)
        self.tau_d = np.zeros(7)
        self.tau_ext = np.zeros(7)
        self.pace = 20.0  # motions run 20x faster than real time, but they do take time
        self.stop_time = 0.05  # a TorqueStopMotion brakes the arm for this long (s)
        self.on_cycle = None  # called with the cycle number of every motion cycle
        self.kick: tuple[int, np.ndarray] | None = None  # (cycle, dq added): a sudden bump
        self.inertia = np.ones(7)  # so that franky's critical damping 2 sqrt(K) is critical
        self.friction = np.array([0.5, 0.5, 0.4, 0.4, 0.1, 0.1, 0.05])
        rng = np.random.default_rng(7)
        self.jacobian = rng.normal(scale=0.3, size=(6, 7))
        self.ee0 = np.array([0.3, 0.0, 0.5])
        self.fext = np.zeros(3)
        self.connects = 0
        self.answered = 0  # connections the robot has answered (after `hang`)
        self.moves: list[str] = []
        self.cycles = 0
        self.log: list[tuple[int, float]] = []  # (cycle, fastest joint's speed) of every step
        self.recoveries = 0

    def ee(self, q):
        return self.ee0 + self.jacobian[:3] @ (q - Q0)


class FrankyException(Exception):
    pass


FrankyException.__name__ = "Exception"


class NetworkException(FrankyException):
    pass


class ControlException(FrankyException):
    pass


class RealtimeException(FrankyException):
    pass


class _Enum:
    def __init__(self, name):
        self.name = name

    def __repr__(self):
        return f"RobotMode.{self.name}"


class Duration:
    def __init__(self, s):
        self._s = s

    def to_sec(self):
        return self._s


class JointReference:
    def __init__(self, q=None, dq=None, tau_ff=None):
        z = np.zeros(7)
        self.q = z if q is None else np.array(q, dtype=float)
        self.dq = z if dq is None else np.array(dq, dtype=float)
        self.tau_ff = z if tau_ff is None else np.array(tau_ff, dtype=float)


class JointImpedanceGains:
    def __init__(self, stiffness=None, damping=None):
        self.stiffness = np.full(7, 50.0) if stiffness is None else np.array(stiffness, float)
        self.damping = (2 * np.sqrt(self.stiffness) if damping is None
                        else np.array(damping, float))


class JointImpedanceTrackingMotion:
    """franky's client-side impedance law; a set reference or gain is used from the next cycle,
    and the torque change per cycle is limited to ``max_delta_tau`` from the applied torque."""

    def __init__(self, stiffness=None, damping=None, compensate_coriolis=True,
                 gains_time_constant=0.1, max_delta_tau=1.0, **_):
        self.gains = JointImpedanceGains(stiffness, damping)
        self.pending_gains = self.gains
        self.reference = JointReference()
        self.pending_reference = self.reference
        self.callbacks = []
        self.reactions = []
        self.max_delta_tau = max_delta_tau
        self.compensate_coriolis = compensate_coriolis

    def set_reference(self, reference):
        self.pending_reference = reference

    def set_gains(self, gains):
        self.pending_gains = gains

    def register_callback(self, cb):
        self.callbacks.append(cb)

    def add_reaction(self, reaction):
        self.reactions.append(reaction)

    def command(self, q, dq, tau_prev):
        self.gains, self.reference = self.pending_gains, self.pending_reference
        g, r = self.gains, self.reference
        tau = g.stiffness * (r.q - q) + g.damping * (r.dq - dq) + r.tau_ff
        return tau_prev + np.clip(tau - tau_prev, -self.max_delta_tau, self.max_delta_tau)


class TorqueStopMotion:
    def __init__(self, damping=None, ramp_duration=0.2, **_):
        self.damping, self.ramp_duration = damping, ramp_duration
        self.callbacks = []

    def register_callback(self, cb):
        self.callbacks.append(cb)


class _Condition:
    def __init__(self, f):
        self.f = f


class _Measure:
    def __gt__(self, x):
        return _Condition(lambda t: t > x)


class Reaction:
    def __init__(self, condition, motion):
        self.condition, self.motion = condition, motion


class Torques:
    def __init__(self, tau):
        self.tau_J = list(tau)


class State:
    def __init__(self, w: FakeWorld):
        self.q = w.q.copy()
        self.dq = w.dq.copy()
        self.tau_J_d = w.tau_d.copy()
        self.tau_J = w.tau_d + 9.81 * np.array([0, 3, 0, -2, 0, 0.5, 0])  # + "gravity"
        self.robot_mode = _Enum(w.mode)
        self.current_errors = list(w.errors)
        self.O_T_EE = types.SimpleNamespace(translation=w.ee(w.q))
        self.O_F_ext_hat_K = np.concatenate([w.fext, np.zeros(3)])
        self.tau_ext_hat_filtered = w.tau_ext.copy()
        self.time = Duration(w.cycles * PERIOD)


class Model:
    def __init__(self, world: FakeWorld):
        self.world = world

    def zero_jacobian(self, frame, state):
        return self.world.jacobian.copy()


class FakeRobot:
    """franky.Robot on the fake world: a motion runs in its own thread (paced, so it takes
    time) and owns the robot (``is_in_control``) until it ends; a TorqueStopMotion sent
    meanwhile brakes the running motion to rest and ends it."""

    world: FakeWorld  # set on the subclass made per test

    def __init__(self, host, realtime_config=None, default_torque_threshold=20.0,
                 default_force_threshold=30.0):
        world = self.world
        world.connects += 1
        time.sleep(world.hang)  # the robot answers late (another client holds it)
        world.answered += 1
        if world.refuse:
            raise NetworkException("libfranka: Connection to FCI refused.")
        self.host = host
        self.model = Model(world)
        self._error = None
        self._alive = True
        self._thread = None
        self._stop = threading.Event()
        self._stop_motion = None

    @property
    def state(self):
        if not self._alive:
            raise RuntimeError("Net Exception")
        return State(self.world)

    @property
    def has_errors(self):
        return bool(self.world.errors)

    @property
    def is_in_control(self):  # a motion owns the robot while its thread runs
        return self._thread is not None and self._thread.is_alive()

    def recover_from_errors(self):
        world = self.world
        world.recoveries += 1
        if world.recover_works:
            world.mode, world.errors = "Idle", []
        return world.recover_works

    def move(self, motion, asynchronous=False, limit_rate=False, cutoff_frequency=100.0):
        if not self._alive:
            raise ControlException("libfranka robot: Attempted to start multiple motions!")
        self.world.moves.append(type(motion).__name__)
        if isinstance(motion, TorqueStopMotion):
            self._stop_motion = motion  # its callbacks run while it brakes the arm
            self._stop.set()  # the running motion brakes and ends
            return
        if self.is_in_control:
            raise ControlException("libfranka robot: Attempted to start multiple motions!")
        self._stop.clear()
        self._stop_motion = None
        self._thread = threading.Thread(target=self._guarded, args=(motion, cutoff_frequency),
                                        daemon=True)
        self._thread.start()
        if not asynchronous:
            self.join_motion()

    def _guarded(self, motion, cutoff):
        try:
            self._run(motion, cutoff)
        except FrankyException as e:
            self._error = e

    def _pace(self, t0, k):
        ahead = t0 + k * PERIOD / self.world.pace - time.monotonic()
        if ahead > 0.001:
            time.sleep(ahead)

    def _brake_to_rest(self, motion=None):
        world = self.world
        callbacks = [] if motion is None else motion.callbacks
        for k in range(int(round(world.stop_time / PERIOD))):
            for cb in callbacks:  # a stop motion's own callbacks (a reaction's)
                cb(State(world), Duration(PERIOD), Duration(k * PERIOD), Duration(k * PERIOD),
                   Torques(world.tau_d))
            world.tau_d = -20.0 * world.dq  # the robot's own stop: damping to rest
            self._step()
        world.dq[:] = 0.0
        world.tau_d = np.zeros(7)

    def _run(self, motion, cutoff):
        world = self.world
        late, world.late = world.late, set()
        skip, world.skip = world.skip, set()
        delayed = None
        t0 = time.monotonic()
        k = 0
        while True:
            self._pace(t0, k)
            fired = [r for r in motion.reactions if r.condition.f(k * PERIOD)]
            if self._stop.is_set() or fired:
                # TorqueStopMotion brings the arm to rest (a reaction's runs its callbacks)
                self._brake_to_rest(fired[0].motion if fired else self._stop_motion)
                return
            self._events(k)
            if k in skip:  # the client never sees this state: the robot keeps the old torque
                pass
            elif delayed is not None:  # the client skips this (stale) state; the late
                world.tau_d, delayed = delayed, None  # command is applied now
            else:
                tau = self._cycle(k, motion, cutoff)
                if k in late:  # arrives after this cycle's step: the robot keeps the old torque
                    delayed = tau
                else:
                    world.tau_d = tau
            self._step()
            k += 1

    def _events(self, k):
        """The scenario's knobs: a hook, a bump, a lost connection, at a chosen cycle."""
        world = self.world
        if world.on_cycle is not None:
            world.on_cycle(k)
        if world.kick is not None and k == world.kick[0]:
            world.dq = world.dq + world.kick[1]
        if world.disconnect_at is not None and k == world.disconnect_at:
            world.disconnect_at = None
            self._alive = False
            world.dq[:] = 0.0  # the robot brakes when the connection is lost
            raise NetworkException("libfranka: UDP receive: Timeout")

    def _cycle(self, k, motion, cutoff):
        """One control cycle: the motion's command, the callbacks, maybe a reflex."""
        world = self.world
        state = State(world)
        sent = motion.command(world.q, world.dq, world.tau_d)
        tau = sent
        if cutoff < 1000.0:  # libfranka's first-order low-pass filter on the command
            gain = PERIOD / (PERIOD + 1.0 / (2.0 * np.pi * cutoff))
            tau = gain * sent + (1.0 - gain) * world.tau_d
        t = k * PERIOD
        for cb in motion.callbacks:  # franky's callbacks see the unfiltered command
            cb(state, Duration(PERIOD if k else 0.0), Duration(t), Duration(t), Torques(sent))
        if world.reflex_at is not None and k == world.reflex_at:
            world.reflex_at = None
            world.mode, world.errors = "Reflex", ["joint_velocity_violation"]
            world.dq[:] = 0.0  # a reflex brakes the arm
            raise ControlException(
                'libfranka: Move command aborted: motion aborted by reflex! '
                '["joint_velocity_violation"]'
            )
        return tau

    def _step(self):
        world = self.world
        world.log.append((world.cycles, float(np.max(np.abs(world.dq)))))  # what a cycle sees
        qdd = (world.tau_d - world.friction * world.dq) / world.inertia
        world.dq = world.dq + PERIOD * qdd
        world.q = world.q + PERIOD * world.dq
        world.cycles += 1

    def join_motion(self, timeout=None):
        if self._thread is not None:
            self._thread.join(timeout)
            if self._thread.is_alive():
                return False
        e, self._error = self._error, None
        if e is not None:
            raise e
        return True

    def stop(self):
        pass


def make_fake(world: FakeWorld) -> types.ModuleType:
    """A ``franky`` module whose Robot drives ``world``."""
    fk = types.ModuleType("franky")
    fk.Exception = FrankyException
    fk.NetworkException = NetworkException
    fk.ControlException = ControlException
    fk.RealtimeException = RealtimeException
    fk.RealtimeConfig = types.SimpleNamespace(Enforce=_Enum("Enforce"), Ignore=_Enum("Ignore"))
    fk.Frame = types.SimpleNamespace(EndEffector=_Enum("EndEffector"))
    fk.Measure = types.SimpleNamespace(REL_TIME=_Measure())
    fk.Duration = Duration
    fk.JointReference = JointReference
    fk.JointImpedanceGains = JointImpedanceGains
    fk.JointImpedanceTrackingMotion = JointImpedanceTrackingMotion
    fk.TorqueStopMotion = TorqueStopMotion
    fk.Reaction = Reaction
    fk.Robot = type("Robot", (FakeRobot,), {"world": world})
    return fk


@pytest.fixture
def world(monkeypatch):
    w = FakeWorld()
    monkeypatch.setitem(sys.modules, "franky", make_fake(w))
    return w


def reach(duration=0.5, dt=PERIOD):
    return minimum_jerk(Q0, GOAL, duration, dt)


#: settle cycles at the start: after an approach the critically damped hold (K = 600 Nm/rad on
#: every joint of unit inertia, 24.5 rad/s) shrinks the approach's lag by
#: (1 + 24.5 t) e^(-24.5 t) ~ 6e-10 in 1 s, so a replay starts where its track did to ~1e-11 rad
SETTLE = 1000


def make_robot(**kw):
    kw.setdefault("settle_time", SETTLE * PERIOD)
    kw.setdefault("settle_stiffness", 600.0)
    kw.setdefault("stiffness", 600.0)  # uniform gains for the fake's uniform (unit) inertia
    return FrankaRobot("10.0.0.2", **kw)


def offset(robot, world, start=Q0):
    """Motion cycles before movement step 0 of the next motion: the approach, then settling."""
    q_a, _ = robot._approach_reference(world.q.copy(), np.asarray(start), robot.approach_speed)
    return q_a.shape[0] + robot.settle_steps


class PushTeacher:
    """Pushes with a constant force during a window of steps; never satisfied."""

    def __init__(self, force=(0.0, 0.0, 1.0), steps=(50, 150)):
        self.force = np.asarray(force, dtype=float)
        self.steps = steps
        self.seen: list[Observation] = []

    def watch(self, context, tau_desired, tracked):
        pass

    def satisfied(self, context, execution):
        return False

    def disturbance(self, observation):
        self.seen.append(observation)
        a, b = self.steps
        return self.force if a <= observation.step < b else np.zeros(3)


class Nobody(PushTeacher):
    def __init__(self):
        super().__init__(force=(0.0, 0.0, 0.0))


# --------------------------------------------------------------------------- tracking, replay


def test_track_records_at_robot_rate_with_gravity_excluded_convention(world):
    robot = make_robot()
    tau = reach()
    ex = robot.track(tau)
    assert ex.trajectory.positions.shape == (501, 7)
    assert ex.trajectory.dt == pytest.approx(PERIOD)
    assert ex.commands.convention == CONVENTION == "gravity_excluded"
    assert ex.commands.values.shape == (501, 7)
    # the fake's measured torques are commanded + its gravity: both are recorded, distinctly
    gravity = 9.81 * np.array([0, 3, 0, -2, 0, 0.5, 0])
    np.testing.assert_allclose(ex.extras["tau_measured"][1:] - ex.commands.values[:-1],
                               np.broadcast_to(gravity, (500, 7)), atol=1e-9)
    assert np.max(np.abs(ex.trajectory.positions - tau.positions)) < 0.05
    assert robot.last_recording.n_steps == 501
    assert not robot.last_recording.missed.any()
    assert world.moves == ["JointImpedanceTrackingMotion"]  # already at the start: no approach


def test_replay_reproduces_track_exactly_on_a_deterministic_arm(world):
    robot = make_robot()
    ex = robot.track(reach())
    rp = robot.replay(ex.commands)
    # the fake arm is deterministic and both runs start at rest exactly at the start, so the
    # feedforward replay of the recorded torques must retrace the tracked run to rounding
    np.testing.assert_allclose(rp.trajectory.positions, ex.trajectory.positions, atol=1e-11)
    np.testing.assert_allclose(rp.extras["tau_commanded"], ex.commands.values, atol=1e-11)
    assert rp.commands is ex.commands
    assert rp.disturbance is None  # neither a teacher nor a push threshold
    # the replay approached the start (and settled there) inside its own torque motion
    assert world.moves == ["JointImpedanceTrackingMotion", "JointImpedanceTrackingMotion"]


def test_late_commands_are_recorded_as_applied_so_the_replay_still_matches(world):
    robot = make_robot()
    world.late = {SETTLE + 100, SETTLE + 250}  # two commands of the track arrive a cycle late
    ex = robot.track(reach())
    rec = robot.last_recording
    assert np.flatnonzero(rec.missed).tolist() == [101, 251]  # the stale states were skipped
    # the profile holds what the robot applied: the old torque in the late cycles
    np.testing.assert_array_equal(ex.commands.values[100], ex.commands.values[99])
    assert not np.array_equal(rec.tau_sent[100], rec.tau_commanded[100])
    rp = robot.replay(ex.commands)  # no late cycles this time
    seen = ~rec.missed
    np.testing.assert_allclose(rp.trajectory.positions[seen], ex.trajectory.positions[seen],
                               atol=1e-11)
    # the skipped states were interpolated in the track's record
    np.testing.assert_allclose(rp.trajectory.positions, ex.trajectory.positions, atol=1e-4)


@pytest.mark.parametrize("missed", [[1], [1, 0]], ids=["last", "last-and-after"])
def test_a_missed_last_cycle_does_not_cut_a_finished_movement_short(world, missed):
    """Without a real-time kernel the client may miss any cycle's state, the last ones too.

    The motion still ran to its end (its closing stop motion ran), so the movement is
    complete: its last samples are interpolated as any missed one, not reported as a motion
    "stopped externally" (which ended the context)."""
    robot = make_robot()
    tau = reach()
    n = tau.n_steps
    world.skip = {SETTLE + n - m for m in missed}  # movement step n - 1 (and the one after)
    ex = robot.track(tau)
    rec = robot.last_recording
    assert ex.trajectory.n_steps == n and rec.n_steps == n
    assert np.flatnonzero(rec.missed).tolist() == [n - 1]
    assert np.max(np.abs(ex.trajectory.positions[-1] - tau.positions[-1])) < 0.05
    np.testing.assert_allclose(ex.trajectory.positions[-1], ex.trajectory.positions[-2],
                               atol=1e-3)  # the arm comes to rest at the end of a reach


def test_no_garbage_collection_pauses_the_control_loop_during_a_motion(world):
    """The callback runs in Python: a cyclic collection (30-1000 ms for a console's heap)
    would hold every cycle meanwhile. While a motion runs the collector stays off, even if
    cyclic garbage piles up; it is back on when the motion ends (also a stopped one)."""
    import gc

    during: list[int] = []
    moving = threading.Event()  # set while the callback's cycle makes garbage

    def collected(phase, info):
        if phase == "start" and moving.is_set():
            during.append(info["generation"])

    def garbage(k):  # cyclic garbage, far past the collector's first threshold, every cycle
        moving.set()
        for _ in range(50):
            a: list = []
            a.append(a)
        moving.clear()

    robot = make_robot()
    world.on_cycle = garbage
    gc.callbacks.append(collected)
    try:
        assert gc.isenabled()
        robot.track(reach())
        assert gc.isenabled()
    finally:
        gc.callbacks.remove(collected)
        world.on_cycle = None
    assert during == []


def test_teacher_force_enters_through_the_jacobian_and_is_recorded(world):
    robot = make_robot()
    ex = robot.track(reach())
    teacher = PushTeacher(force=(0.0, 0.0, 1.0), steps=(50, 150))
    rp = robot.replay(ex.commands, teacher)
    assert rp.disturbance.shape == (501, 3)
    assert rp.disturbed
    np.testing.assert_array_equal(rp.disturbance[50:150], np.broadcast_to([0, 0, 1.0], (100, 3)))
    assert not rp.disturbance[:50].any() and not rp.disturbance[150:].any()
    # torque J_v^T f was added (one cycle later) on top of the recorded profile
    push = world.jacobian[:3].T @ np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(rp.extras["tau_commanded"][51:151] - ex.commands.values[51:151],
                               np.broadcast_to(push, (100, 7)), atol=1e-9)
    # the pushed arm moved the end effector up (+z) relative to the tracked run
    dz = rp.extras["ee"][:, 2] - ex.extras["ee"][:, 2]
    assert dz[150] > 1e-3
    assert len(teacher.seen) == 501 and teacher.seen[10].step == 10
    np.testing.assert_allclose(teacher.seen[10].point, ex.extras["ee"][10], atol=1e-9)


def test_refinement_iteration_with_nobody_leaves_tau_D_unchanged(world):
    robot = make_robot()
    tau = reach()
    result = RefinementLoop(robot, Nobody(), alpha=1.0, max_iterations=1).run(np.zeros(1), tau)
    assert len(result.iterations) == 2
    first = result.iterations[0]
    assert first.replayed is not None and not first.updated
    np.testing.assert_array_equal(result.tau_desired.positions, tau.positions)
    assert result.n_refinements == 0


def test_refinement_with_a_push_moves_tau_D_by_the_replay_difference(world):
    robot = make_robot()
    tau = reach()
    result = RefinementLoop(robot, PushTeacher(), alpha=1.0, max_iterations=1).run(
        np.zeros(1), tau)
    it = result.iterations[0]
    assert it.updated
    expected = tau.positions + (it.replayed.trajectory.positions - it.tracked.trajectory.positions)
    np.testing.assert_allclose(it.tau_desired_next.positions, expected)


def test_coarser_dt_is_interpolated_and_replayed_from_the_full_rate_record(world):
    robot = make_robot(dt=0.01)
    tau = reach(duration=0.5, dt=0.01)
    ex = robot.track(tau)
    assert ex.trajectory.positions.shape == (51, 7) and ex.commands.dt == pytest.approx(0.01)
    assert robot.last_recording.n_steps == 501
    np.testing.assert_array_equal(ex.trajectory.positions, robot.last_recording.q[::10])
    rp = robot.replay(ex.commands)  # the adapter kept the 1 kHz torques of this very profile
    np.testing.assert_allclose(rp.trajectory.positions, ex.trajectory.positions, atol=1e-11)
    # a copy is not known to the adapter: it is interpolated, needs a reference for the
    # deviation bound, and retraces the run only approximately
    copy = CommandProfile(ex.commands.values, ex.commands.dt, ex.commands.convention)
    with pytest.raises(SafetyError, match="no reference trajectory") as info:
        robot.replay(copy)
    assert info.value.limit == "deviation"
    approx = robot.replay(copy, reference=ex.trajectory)
    gap = np.max(np.abs(approx.trajectory.positions - ex.trajectory.positions))
    assert 0 < gap < 0.02


def test_dt_must_be_a_multiple_of_the_control_period(world):
    with pytest.raises(ValueError, match="whole multiple"):
        make_robot(dt=0.0015)
    robot = make_robot()
    with pytest.raises(ValueError, match="whole multiple"):
        robot.track(reach(dt=0.0025))


# --------------------------------------------------------------------------- safety refusals


def test_each_limit_refuses_before_anything_is_sent(world):
    robot = make_robot(limits=fr3_limits().replace(acceleration=[30.0] * 7,
                                                         torque_rate=[1500.0] * 7))
    far = Trajectory(np.linspace(Q0, Q0 + [0, 0, 0, 1.5, 0, 0, 0], 200), PERIOD)  # j4 > -0.1518
    fast = minimum_jerk(Q0, Q0 + 0.5, 0.2, PERIOD)  # peak 1.875 * 0.5 / 0.2 = 4.7 rad/s on joint 0
    kink = Q0 + np.outer(np.clip(np.arange(200) - 100, 0, None) * 0.001, np.eye(7)[6])
    cases = [  # the kink: joint 6 starts moving at 1 rad/s at step 100 (500 rad/s^2)
        (far, "joint position", 3, 0),
        (fast, "joint velocity", 0, 1),
        (Trajectory(kink, PERIOD), "joint acceleration", 6, 99),
    ]
    for tau, limit, joint, step in cases:
        with pytest.raises(SafetyError) as info:
            robot.track(tau)
        err = info.value
        assert (err.limit, err.joint) == (limit, joint)
        assert err.excess > 0 and err.step >= step
        assert f"joint {joint} at step {err.step}" in str(err) and "nothing was sent" in str(err)
    ok = robot.track(reach())
    big = CommandProfile(ok.commands.values + [0, 0, 0, 0, 0, 0, 20.0], PERIOD, CONVENTION)
    steep = ok.commands.values.copy()
    steep[100:, 0] += 5.0  # a 5 Nm step in one cycle: 5000 Nm/s
    for profile, limit in [(big, "joint torque"),
                           (CommandProfile(steep, PERIOD, CONVENTION), "torque rate")]:
        with pytest.raises(SafetyError) as info:
            robot.replay(profile, reference=ok.trajectory)
        assert info.value.limit == limit
    assert world.moves == ["JointImpedanceTrackingMotion"]  # only the one good track ran


def test_other_torque_conventions_are_refused(world):
    robot = make_robot()
    ex = robot.track(reach())
    total = CommandProfile(ex.commands.values, ex.commands.dt, "total")
    with pytest.raises(ConventionError, match="'gravity_excluded'.*'total'"):
        robot.replay(total)
    assert isinstance(ConventionError("x"), ValueError)
    assert world.moves == ["JointImpedanceTrackingMotion"]


def test_approach_bound_refuses_a_far_start(world):
    robot = make_robot(max_approach=0.1)
    with pytest.raises(SafetyError, match="approach limit") as info:
        robot.track(minimum_jerk(Q0 + 0.3, GOAL, 1.0, PERIOD))
    assert info.value.limit == "approach"
    assert world.moves == []


def test_deviation_bound_stops_a_pushed_replay_and_keeps_the_data(world):
    robot = make_robot(limits=fr3_limits(max_deviation=0.002))
    ex = robot.track(reach())
    with pytest.raises(MotionStopped) as info:
        robot.replay(ex.commands, PushTeacher(force=(0.0, 0.0, 5.0), steps=(20, 500)))
    err = info.value
    assert err.limit == "deviation" and err.excess > 0 and 20 < err.step < 500
    assert isinstance(err, SafetyError)
    assert err.partial is not None and err.partial.trajectory.n_steps == err.step + 1
    assert "beyond the bound" in str(err)


def test_stop_signal_stops_a_running_motion_and_blocks_the_next(world):
    stop = StopSignal()
    robot = make_robot(stop=stop)
    ex = robot.track(reach())

    class Stopper(Nobody):
        def disturbance(self, observation):
            if observation.step == 120:
                stop("operator pressed stop")
            return np.zeros(3)

    with pytest.raises(MotionStopped, match="operator pressed stop") as info:
        robot.replay(ex.commands, Stopper())
    assert info.value.limit == "stop signal"
    assert info.value.partial.trajectory.n_steps in (121, 122)
    n_moves = len(world.moves)
    with pytest.raises(SafetyError, match="stop signal"):
        robot.track(reach())
    assert len(world.moves) == n_moves  # nothing was sent while the signal is raised
    stop.clear()
    robot.track(reach())



def test_partial_data_is_sampled_like_the_movement(world):
    # a robot exchanging 1 ms data stopped during a 10 ms trajectory: the partial record has
    # the trajectory's sample time, as the execution a finished run returns would have
    stop = StopSignal()
    robot = make_robot(stop=stop)
    ex = robot.track(reach(duration=0.5, dt=0.01))
    assert ex.trajectory.dt == pytest.approx(0.01)

    class Stopper(Nobody):
        def disturbance(self, observation):
            if observation.step == 200:
                stop("operator pressed stop")
            return np.zeros(3)

    with pytest.raises(MotionStopped) as info:
        robot.replay(ex.commands, Stopper())
    partial = info.value.partial
    assert partial.trajectory.dt == pytest.approx(0.01)
    assert partial.commands.dt == pytest.approx(0.01)
    assert partial.trajectory.n_steps in (21, 22)
    np.testing.assert_array_equal(partial.trajectory.positions,
                                  robot.last_recording.q[::10])

def test_measured_velocity_limit_stops_a_motion(world):
    limits = fr3_limits(max_deviation=None).replace(velocity=[1.0] * 7)
    robot = make_robot(limits=limits)
    ex = robot.track(reach(duration=1.0))  # desired peak 1.875 * 0.4 / 1.0 = 0.75 rad/s
    with pytest.raises(MotionStopped) as info:
        robot.replay(ex.commands, PushTeacher(force=(5.0, 5.0, 5.0), steps=(0, 1000)))
    err = info.value
    assert err.limit == "joint velocity" and err.excess > 0
    assert "measured velocity" in str(err) and f"at step {err.step}" in str(err)
    assert err.partial.trajectory.n_steps == err.step + 1


# --------------------------------------------------------------------------- robot errors


def test_connection_refused_is_a_clear_error(world):
    world.refuse = True
    robot = make_robot()
    with pytest.raises(RobotConnectionError, match="could not connect to the Franka at '10.0.0.2'"
                       ) as info:
        robot.track(reach())
    assert isinstance(info.value, ConnectionError)
    assert info.value.partial is None
    assert world.moves == []


def test_a_robot_busy_with_another_client_times_out(world):
    world.hang = 1.0
    robot = make_robot(connect_timeout=0.1)
    with pytest.raises(RobotConnectionError, match="another client may be connected"):
        robot.connect()
    assert not robot.connected
    deadline = time.monotonic() + 5.0
    while world.answered < 1:  # wait until the robot answers the abandoned connection
        assert time.monotonic() < deadline, "the robot never answered"
        time.sleep(0.01)
    assert not robot.connected  # the late connection is dropped, not adopted
    world.hang = 0.0
    robot.connect()  # the next call opens a connection of its own
    assert robot.connected and world.connects == 2


def test_two_threads_connecting_at_once_open_one_connection(world):
    """The console's state reader and the teaching thread may both reach the robot first;
    it serves one client, so a second connection would wait for the first and time out."""
    world.hang = 0.3  # the robot takes a while to answer
    robot = make_robot(connect_timeout=2.0)
    errors: list[BaseException] = []

    def connect():
        try:
            robot.connect()
        except BaseException as e:  # noqa: BLE001 (reported below)
            errors.append(e)

    threads = [threading.Thread(target=connect) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(5.0)
    assert errors == [] and robot.connected
    assert world.connects == 1


def test_reflex_state_before_a_motion_refuses_it(world):
    world.mode, world.errors = "Reflex", ["cartesian_reflex"]
    robot = make_robot()
    with pytest.raises(RobotFaultError, match="reflex.*cartesian_reflex.*recover") as info:
        robot.track(reach())
    assert info.value.mode == "Reflex" and "cartesian_reflex" in info.value.errors
    assert world.moves == [] and world.recoveries == 0
    robot.recover()
    assert world.recoveries == 1
    robot.track(reach())


def test_auto_recover_clears_a_reflex_before_moving(world):
    world.mode, world.errors = "Reflex", ["cartesian_reflex"]
    robot = make_robot(auto_recover=True)
    robot.track(reach())
    assert world.recoveries == 1


def test_failed_recovery_and_user_stop_are_reported(world):
    world.mode, world.errors, world.recover_works = "Reflex", ["power_limit_violation"], False
    robot = make_robot(auto_recover=True)
    with pytest.raises(RobotFaultError, match="power_limit_violation"):
        robot.track(reach())
    world.mode, world.errors = "UserStopped", []
    with pytest.raises(RobotFaultError, match="user-stopped") as info:
        robot.track(reach())
    assert info.value.mode == "UserStopped"


def test_reflex_mid_motion_keeps_the_recorded_data(world):
    robot = make_robot()
    ex = robot.track(reach())
    world.reflex_at = offset(robot, world) + 200  # 200 cycles into the movement
    with pytest.raises(RobotFaultError, match="reflex") as info:
        robot.replay(ex.commands)
    err = info.value
    assert err.mode == "Reflex" and "joint_velocity_violation" in err.errors
    assert err.partial is not None
    assert err.partial.trajectory.n_steps == 201
    np.testing.assert_allclose(err.partial.trajectory.positions,
                               ex.trajectory.positions[:201], atol=1e-11)
    with pytest.raises(RobotFaultError):  # still in reflex: refused until recovered
        robot.track(reach())
    robot.recover()
    robot.track(reach())


def test_lost_connection_mid_motion_keeps_data_and_reconnects(world):
    robot = make_robot()
    world.disconnect_at = SETTLE + 120
    with pytest.raises(RobotConnectionError, match="lost the connection") as info:
        robot.track(reach())
    assert info.value.partial.trajectory.n_steps == 120
    assert info.value.partial.commands.convention == CONVENTION
    assert not robot.connected
    assert world.connects == 1
    robot.track(reach())  # the next call reconnects
    assert world.connects == 2


def test_bad_teacher_output_stops_the_motion(world):
    robot = make_robot()
    ex = robot.track(reach())

    class Bad(Nobody):
        def disturbance(self, observation):
            return np.zeros(2) if observation.step == 30 else np.zeros(3)

    with pytest.raises(RobotError, match="teacher's disturbance at step 30") as info:
        robot.replay(ex.commands, Bad())
    assert info.value.partial.trajectory.n_steps == 31


def test_push_threshold_records_a_measured_push_as_the_disturbance(world):
    robot = make_robot(push_threshold=5.0)
    ex = robot.track(reach())
    world.fext = np.array([0.0, 3.0, 0.0])  # below the threshold: not a push
    quiet = robot.replay(ex.commands)
    assert quiet.disturbance is not None and not quiet.disturbed
    world.fext = np.array([0.0, 8.0, 0.0])
    pushed = robot.replay(ex.commands)
    assert pushed.disturbed
    np.testing.assert_allclose(pushed.disturbance, np.broadcast_to([0, 8.0, 0], (501, 3)))
    np.testing.assert_allclose(pushed.extras["external_force"][:, 1], 8.0)


# --------------------------------------------------------------------------- import


def test_missing_franky_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "franky", None)
    with pytest.raises(ImportError, match="franky-control"):
        franka.import_franky()
    robot = FrankaRobot("10.0.0.2")  # constructing does not need franky
    assert robot.dt == PERIOD
    with pytest.raises(ImportError, match="incremp\\[franka\\]"):
        robot.connect()


def test_unrelated_franky_package_is_detected(monkeypatch):
    monkeypatch.setitem(sys.modules, "franky", types.ModuleType("franky"))
    with pytest.raises(ImportError, match="unrelated"):
        franka.import_franky()


def test_importing_the_adapter_does_not_import_franky():
    code = ("import sys; import incremp.robots.franka, incremp.teaching.safety; "
            "assert 'franky' not in sys.modules, 'franky was imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


# --------------------------------------------------------------------------- stops in every phase


def test_a_stop_during_the_approach_brakes_the_arm_and_ends_the_motion(world):
    stop = StopSignal()
    robot = make_robot(stop=stop)
    ex = robot.track(reach())  # the arm ends at GOAL; the replay approaches Q0 first
    n_a = offset(robot, world) - robot.settle_steps
    seen = {}

    def press(k):  # the operator presses stop a third of the way through the approach
        if k == n_a // 3:
            seen["q"] = world.q.copy()
            seen["moving"] = float(np.max(np.abs(world.dq)))
            stop("stop pressed during the approach")

    world.on_cycle = press
    with pytest.raises(MotionStopped, match="during the approach to the start") as info:
        robot.replay(ex.commands)
    world.on_cycle = None
    assert info.value.limit == "stop signal"
    assert info.value.partial is None  # the movement never started
    assert seen["moving"] > 0.1  # the arm was moving when the stop came
    # the torque motion owned the robot, so the adapter sent franky's torque stop
    assert world.moves[-1] == "TorqueStopMotion"
    assert not robot._robot.is_in_control
    further = float(np.max(np.abs(world.q - seen["q"])))
    assert further <= 0.05, further  # damping 2 sqrt(600) = 49 Nms/rad: ~v/49 rad
    # the error says how the arm came to rest, on the robot's clock: from the tripping cycle to
    # the end of the fake's torque stop (its 50 ms brake), and how far it went meanwhile. The
    # adapter notices the trip within its 5 ms poll of the motion; the fake runs 20x faster than
    # real time, so ~100 ms of robot time (more on a loaded machine) pass before the stop
    err = info.value
    assert err.braking_time >= world.stop_time
    assert err.braking_distance == pytest.approx(further, abs=0.02)


def _stopped_mid_track(world, monkeypatch, *, late_read=0, late_poll=False):
    """Track ``reach()``, Stop at movement step 200; returns the error and the trip's cycle.

    ``late_read``: robot cycles that pass before the adapter's first state read after the
    motion (a loaded client reads late; the robot's clock runs on). ``late_poll``: the
    adapter's first wait for the motion returns only once the motion has ended (its own stop
    motion would come after the movement's end, whose closing reaction fires first).
    """
    stop = StopSignal()
    robot = make_robot(stop=stop)
    robot.connect()
    start = offset(robot, world)
    cls, plain_state, plain_join = type(robot._robot), FakeRobot.state, FakeRobot.join_motion
    delays = {"read": 0, "poll": late_poll}

    def state(self):
        if not self.is_in_control and delays["read"]:
            world.cycles += delays["read"]
            delays["read"] = 0
        return plain_state.fget(self)

    def join_motion(self, timeout=None):
        if delays["poll"] and self._thread is not None:
            delays["poll"] = False
            self._thread.join(10.0)
        return plain_join(self, timeout)

    monkeypatch.setattr(cls, "state", property(state))
    monkeypatch.setattr(cls, "join_motion", join_motion)
    seen = {}

    def press(k):
        if k == start + 200:
            seen["cycle"] = world.cycles
            delays["read"] = late_read
            stop("stop pressed while tracking")

    world.on_cycle = press
    with pytest.raises(MotionStopped, match="stop pressed") as info:
        robot.track(reach())
    world.on_cycle = None
    return info.value, seen["cycle"]


def test_braking_time_runs_to_the_cycle_at_rest_not_to_the_adapters_late_read(
        world, monkeypatch):
    """The moment of rest is timestamped in the control thread: the first braking cycle with
    every joint slower than REST_SPEED (where franky's TorqueStopMotion ends), on the robot's
    clock; a client that reads the robot 0.5 s later (a loaded machine) changes nothing."""
    err, trip = _stopped_mid_track(world, monkeypatch, late_read=500)
    braking = [(c, v) for c, v in world.log if c >= trip]
    rest = next((c for c, v in braking if v < franka.REST_SPEED), braking[-1][0])
    assert err.braking_time == pytest.approx((rest - trip) * PERIOD, abs=1e-9)
    assert 0 < err.braking_time < 0.5  # (the late read's 0.5 s is not in it)
    assert err.braking_distance > 0


def test_a_stop_sent_after_the_movements_end_keeps_the_partial_data_of_the_trip(
        world, monkeypatch):
    """A loaded adapter whose own stop motion comes after the movement's end: the movement's
    closing reaction fires on a tripped motion; the partial data still ends at the trip (it
    did not claim the whole movement) and the braking figures are kept."""
    err, _ = _stopped_mid_track(world, monkeypatch, late_poll=True)
    assert world.moves[-1] == "JointImpedanceTrackingMotion"  # no stop sent: it had ended
    assert err.step == 200
    assert err.partial is not None and err.partial.trajectory.n_steps == err.step + 1
    assert err.braking_time is not None and err.braking_distance is not None


def test_a_torque_above_the_limit_during_tracking_stops_it_cycle_by_cycle(world):
    robot = make_robot()
    # real-time pace: after the trip the motion still runs long enough for the adapter's
    # join loop (5 ms polls) to see it and send the torque stop, even on a loaded machine;
    # at the default 20x the motion can end on its own first and nothing would be tested
    world.pace = 1.0
    world.kick = (SETTLE + 100, np.eye(7)[4] * 1.0)  # a bump: 1 rad/s on joint 4 at step 100
    with pytest.raises(MotionStopped, match="torque sent of joint 4 at step") as info:
        robot.track(reach())
    # damping 49 Nms/rad x 1 rad/s asks for > 12 Nm; franky's 1 Nm/cycle ramp reaches 12 Nm
    # some cycles later, and the cycle that first sends more is the one that stops
    assert info.value.limit == "joint torque" and 100 < info.value.step < 200
    assert world.moves[-1] == "TorqueStopMotion"
    assert info.value.partial.trajectory.n_steps == info.value.step + 1


def test_a_contact_force_above_the_threshold_stops_a_replay(world):
    robot = make_robot()
    ex = robot.track(reach())
    start = offset(robot, world)

    def contact(k):
        if k == start + 150:
            world.fext = np.array([0.0, 0.0, 30.0])  # above fr3_limits' 25 N

    world.on_cycle = contact
    with pytest.raises(MotionStopped, match="contact force") as info:
        robot.replay(ex.commands)
    assert info.value.step in (150, 151)


def test_leaving_the_workspace_box_stops_a_motion(world):
    box = franka.Workspace((-1.0, -1.0, 0.45), (1.0, 1.0, 1.0))
    robot = make_robot(limits=fr3_limits(workspace=box))
    with pytest.raises(MotionStopped, match="workspace limit") as info:
        robot.track(reach())  # the fake's hand moves down below z = 0.45 m on the way
    assert info.value.limit == "workspace"


def test_a_deadman_must_be_held_and_its_release_stops_tracking(world):
    stop = StopSignal()
    deadman = franka.Deadman(stop, timeout=10.0)  # no watchdog timing in this test
    robot = make_robot(deadman=deadman)
    with pytest.raises(SafetyError, match="deadman not held"):
        robot.track(reach())
    assert world.moves == []
    deadman.hold()

    def let_go(k):
        if k == SETTLE + 200:
            deadman.release()

    world.on_cycle = let_go
    with pytest.raises(MotionStopped, match="deadman: the deadman was released") as info:
        robot.track(reach())
    assert info.value.step in (200, 201)
    world.on_cycle = None
    deadman.hold()  # pressing again allows the next motion
    robot.track(reach())
    deadman.close()
    with pytest.raises(ValueError, match="same StopSignal"):
        make_robot(deadman=deadman, stop=StopSignal())


# --------------------------------------------------------------------------- alignment, status


def test_alignment_bound_refuses_then_move_to_start_goes_there_slowly(world):
    robot = make_robot()  # default max_approach: 1 rad
    far = Q0 + 1.2 * np.eye(7)[0]
    tau = minimum_jerk(far, far + 0.1, 0.5, PERIOD)
    with pytest.raises(SafetyError, match="approach limit.*joint 0") as info:
        robot.track(tau)
    assert info.value.limit == "approach" and world.moves == []
    assert robot.alignment(far) == pytest.approx(1.2)
    robot.move_to_start(far)
    assert robot.alignment(far) < 1e-3
    assert robot.last_recording is None  # a move to the start is not a recorded run
    robot.track(tau)


def test_approach_speed_is_a_fraction_of_the_velocity_limit(world):
    robot = make_robot(approach_speed=0.2)
    q_a, dq_a = robot._approach_reference(Q0, Q0 + 0.6 * np.eye(7)[0], 0.2)
    peak = np.max(np.abs(dq_a[:, 0]))
    assert peak <= 0.2 * 2.62 + 1e-9 and peak > 0.9 * 0.2 * 2.62  # the velocity bound binds
    slow_q, _ = robot._approach_reference(Q0, Q0 + 0.6 * np.eye(7)[0], 0.1)
    assert slow_q.shape[0] > 1.9 * q_a.shape[0]


def test_status_reports_the_error_state_and_recover_clears_it(world):
    robot = make_robot()
    assert robot.status().ready and robot.status().mode == "Idle"
    world.mode, world.errors = "Reflex", ["cartesian_reflex"]
    status = robot.status()
    assert not status.ready and status.mode == "Reflex"
    assert "cartesian_reflex" in status.errors and "Recover" in status.message
    robot.recover()
    assert robot.status().ready


def test_fr3_preset_checks_the_documented_limits():
    lim = fr3_limits()
    np.testing.assert_array_equal(lim.velocity, franka.FR3_VELOCITY)
    np.testing.assert_array_equal(lim.acceleration, [10.0] * 7)  # libfranka rate_limiting.h
    np.testing.assert_array_equal(lim.jerk, [5000.0] * 7)
    np.testing.assert_array_equal(lim.torque, [87, 87, 87, 87, 12, 12, 12])
    np.testing.assert_array_equal(lim.torque_rate, [1000.0] * 7)
    np.testing.assert_allclose(lim.position_upper, np.array(franka.FR3_POSITION_UPPER) - 0.05)
    assert lim.external_force == 25.0 and lim.workspace is not None
    panda = franka.panda_limits()
    np.testing.assert_array_equal(panda.acceleration, [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
    for preset in (lim, panda):  # franky-sim's ready pose is inside both
        check_trajectory(Trajectory(np.vstack([Q0, Q0]), PERIOD), preset)


def test_live_state_is_one_whole_cycle_read_from_another_thread_during_a_motion(world):
    """The page's view of a moving arm: what the control callback saw, never a mixed state."""
    robot = make_robot(settle_time=0.2)
    robot.connect()
    world.q = Q0 + 0.05 * np.eye(7)[0]  # the track starts with an approach
    world.pace = 2.0  # about 0.5 s in all: the reading thread gets its turns in every phase
    idle = robot.live_state()
    assert idle.phase == "idle" and np.array_equal(idle.q, world.q)
    seen = []
    done = threading.Event()

    def read():
        while not done.is_set():
            state = robot.live_state()
            if state is not None and state.phase != "idle":
                seen.append(state)
            time.sleep(0.0005)

    reader = threading.Thread(target=read)
    reader.start()
    try:
        robot.track(reach())
    finally:
        done.set()
        reader.join()
    rec = robot.last_recording
    phases = {s.phase for s in seen}
    assert {"approach", "settle", "track"} <= phases, phases
    # (the motion's last cycle, step n, only reports the torque applied before: not recorded)
    moving = [s for s in seen if s.phase == "track" and s.step < rec.n_steps]
    for s in moving:  # the snapshot's q, ee and step belong to the same cycle
        np.testing.assert_array_equal(s.q, rec.q[s.step])
        np.testing.assert_allclose(s.ee, world.ee(s.q), atol=1e-12)
    assert len({s.step for s in moving}) > 5


@pytest.mark.parametrize("auto_recover", [False, True])
@pytest.mark.parametrize("mode, errors", [("Idle", []), ("Reflex", ["cartesian_reflex"]),
                                          ("UserStopped", []), ("Idle", ["joint_reflex"])])
def test_resume_says_recover_first_for_every_robot_state_that_would_refuse_the_motion(
        world, mode, errors, auto_recover):
    """The console's Resume refuses exactly when the next motion's own check would (an error
    or reflex state, unless auto_recover clears it first; a user stop always), names the
    state, and puts it in the banner with its Recover button; Recover then lets it resume."""
    pytest.importorskip("mujoco")
    from incremp.web.franka_scene import FrankaScene

    scene = FrankaScene("10.0.0.2", robot_options={"auto_recover": auto_recover})
    try:
        franka = scene.robot.driver.robot
        assert scene.resume_refusal() is None  # idle, no errors
        world.mode, world.errors = mode, list(errors)
        refusal = scene.resume_refusal()
        assert world.recoveries == 0  # asking changes nothing
        try:
            franka._ensure_ready()  # the motion's own check, before anything is sent
            refused = False
        except RobotFaultError:
            refused = True
        assert (refusal is not None) == refused
        if not refused:
            return
        status = franka.status()
        assert status.message in refusal and "then Resume" in refusal  # the state, named
        assert mode == "UserStopped" or all(e in refusal for e in errors)
        banner = scene.safety.state()["banner"]
        assert banner["recover"] and banner["level"] == "error" and banner["text"] == status.message
        assert scene.resume_refusal() == refusal  # until the person does something about it
        assert scene.robot.command("recover") is None  # (the fake clears a user stop too)
        assert scene.resume_refusal() is None and scene.safety.state()["banner"] is None
    finally:
        scene.close()


def test_resume_says_when_the_robot_cannot_be_reached(world):
    pytest.importorskip("mujoco")
    from incremp.web.franka_scene import FrankaScene

    scene = FrankaScene("10.0.0.2")
    try:
        world.refuse = True
        refusal = scene.resume_refusal()
        assert refusal is not None and "10.0.0.2" in refusal and "then Resume" in refusal
    finally:
        scene.close()
