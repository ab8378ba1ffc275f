"""The Franka adapter against franky-sim: an FR3 in MuJoCo behind libfranka's network protocol.

The module's simulator is franky-sim's MuJoCo server started as a subprocess, stepping at half
wall-clock speed (simulated time is unchanged) so that the non-real-time client answers every
1 ms cycle in time on a loaded CI machine; the lost-connection test runs the plain
``franky-sim -s mujoco`` command line. libfranka always uses TCP port 1337, so the simulator picks
the first loopback *address* (127.0.0.1, 127.0.0.2, ...) whose port is free and prints it; the
client connects with ``RealtimeConfig.Ignore`` (no real-time kernel here). The simulated arm has
joint friction (MuJoCo ``frictionloss`` 0.25 to 1.1 Nm), so where it comes to rest at the start
of a movement depends on where it came from; the replay bound below is therefore stated relative
to the measured start offset. Stops and the deadman, whose bounds are wall-clock times, are in
``test_franka_stops.py`` (a simulator at wall-clock speed). Runtime: about 25 s, plus 35 s for
the two slow refinement tests.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from franka_sim_helpers import require_franky_sim  # skips without franky-control, franky-sim

franky = require_franky_sim()
pytestmark = pytest.mark.timeout(240)  # a hung control loop fails the test instead of CI

from franka_sim_helpers import (  # noqa: E402
    HALF_SPEED,
    Q0,
    Nobody,
    Once,
    Sim,
    connector,
    minimum_jerk,
    sim_limits,
    simulator,
    wait_at_rest,
)
from incremp.errors import (  # noqa: E402
    ConventionError,
    MotionStopped,
    RobotConnectionError,
    SafetyError,
)
from incremp.robots.franka import CONVENTION, FrankaRobot  # noqa: E402
from incremp.teaching.protocols import CommandProfile, Trajectory  # noqa: E402
from incremp.teaching.refinement import RefinementLoop  # noqa: E402
from incremp.teaching.safety import StopSignal  # noqa: E402

GOAL = Q0 + np.array([0.4, 0.3, -0.2, 0.3, 0.2, -0.2, 0.3])
DURATION = 1.0


@pytest.fixture(scope="module")
def sim():
    with simulator(HALF_SPEED) as s:  # it and this process at a raised priority
        yield s


@pytest.fixture(scope="module")
def connect(sim):
    """Make a FrankaRobot on the module's simulator, closing the previous one first.

    franky-sim (like a real Franka) serves one client at a time: a second connection waits
    until the first is closed.
    """
    yield from connector(sim.host)


@pytest.fixture
def robot(connect, request):
    """The shared robot of the module (reconnected if a test made another one)."""
    shared = getattr(request.module, "_shared", None)
    if shared is None or not shared.connected:
        shared = connect()
        request.module._shared = shared
    return shared


@pytest.fixture
def tracked(robot, request):
    cached = getattr(request.module, "_tracked", None)
    if cached is None or cached[0] is not robot:
        tau = minimum_jerk(Q0, GOAL, DURATION)
        cached = (robot, tau, robot.track(tau))
        request.module._tracked = cached
    return cached[1:]


class OnePush(Nobody):
    """Pushes the end effector up with ``force`` N during the first replay, then is satisfied."""

    def __init__(self, force=3.0, steps=(200, 400)):
        self.force, self.steps, self.start = force, steps, Once(0)

    @property
    def replays(self) -> int:
        return self.start.motions

    def satisfied(self, context, execution):
        return self.replays > 0

    def disturbance(self, observation):
        self.start(observation)  # counts the motions (a replay's first cycle may be skipped)
        a, b = self.steps
        # a hand's push ramps up and down over ~50 ms (a raised cosine), not a step: a step force
        # puts ~10 rad/s^2 kinks into tau_HR, and so into the refined tau_D, which the FR3's
        # acceleration limit (10 rad/s^2) then rightly refuses to track
        k = observation.step
        if not a <= k < b:
            return np.zeros(3)
        ramp = min(1.0, (k - a) / 50, (b - 1 - k) / 50)
        return np.array([0.0, 0.0, self.force * 0.5 * (1 - np.cos(np.pi * ramp))])


def test_track_follows_a_reach_and_records_both_torques(tracked, robot):
    tau, ex = tracked
    n = int(DURATION / 0.001) + 1
    assert ex.trajectory.positions.shape == (n, 7) and ex.trajectory.dt == pytest.approx(0.001)
    err = np.max(np.abs(ex.trajectory.positions - tau.positions))
    print(f"tracking error {err:.4f} rad")
    assert err < 0.015  # measured: 0.007 rad on the 1 s reach, joint impedance K of libfranka
    assert ex.commands.convention == CONVENTION
    # commanded torques exclude gravity; the measured tau_J include it. Joint 2 holds the arm
    # against gravity (about -30 Nm at the start pose), so the two differ by that much.
    gap = ex.extras["tau_measured"][:, 1] - ex.commands.values[:, 1]
    assert np.median(np.abs(gap)) > 10.0
    assert np.max(np.abs(ex.commands.values)) < 87.0
    rec = robot.last_recording
    assert rec.kind == "track" and rec.n_steps == n
    print(f"missed cycles: {rec.missed.mean():.1%}")
    assert rec.missed.mean() < 0.05  # the control loop kept (almost) every 1 ms cycle
    assert np.linalg.norm(ex.extras["ee"][-1] - ex.extras["ee"][0]) > 0.05  # it reached


def test_replay_reproduces_the_tracked_motion(tracked, robot):
    _, ex = tracked
    rp = robot.replay(ex.commands)
    q_r, q_hr = ex.trajectory.positions, rp.trajectory.positions
    start_offset = float(np.max(np.abs(q_hr[0] - q_r[0])))
    deviation = float(np.max(np.abs(q_hr - q_r)))
    print(f"replay vs track: start offset {start_offset:.2e} rad, max deviation "
          f"{deviation:.2e} rad, per joint {np.max(np.abs(q_hr - q_r), axis=0).round(5)}")
    # friction band of the settled start (0.25 Nm / 200 Nm/rad on joint 7, each side)
    assert start_offset < 5e-3
    # open loop, the replay adds less than 2 mrad to the offset it started with
    assert deviation < start_offset + 2e-3
    assert rp.disturbance is None
    assert np.max(rp.extras["deviation"]) == pytest.approx(deviation, abs=1e-9)


def test_each_limit_refuses_a_violating_motion_before_it_is_sent(tracked, robot):
    _, ex = tracked
    before = robot.last_recording
    q_before = robot.q
    far = Trajectory(np.linspace(Q0, Q0 + np.eye(7)[3] * 1.5, 500), 0.001)
    fast = minimum_jerk(Q0, GOAL, 0.2)
    kink = Q0 + np.outer(np.clip(np.arange(400) - 200, 0, None) * 0.001, np.eye(7)[6])
    strict = FrankaRobot(robot.host, limits=sim_limits().replace(acceleration=[30.0] * 7))
    # (strict and rate never connect: their motions are refused first)
    torque = CommandProfile(ex.commands.values + np.eye(7)[4] * 13.0, 0.001, CONVENTION)
    steep = ex.commands.values.copy()
    steep[300:, 1] += 10.0  # 10 Nm in one cycle; the tracked profile itself changes < 2 Nm
    rate = FrankaRobot(robot.host, limits=sim_limits().replace(torque_rate=[5000.0] * 7))
    attempts = [
        ("joint position", lambda: robot.track(far)),
        ("joint velocity", lambda: robot.track(fast)),
        ("joint acceleration", lambda: strict.track(Trajectory(kink, 0.001))),
        ("joint torque", lambda: robot.replay(torque, reference=ex.trajectory)),
        ("torque rate", lambda: rate.replay(CommandProfile(steep, 0.001, CONVENTION),
                                            reference=ex.trajectory, start=Q0)),
        ("deviation", lambda: robot.replay(CommandProfile(ex.commands.values, 0.001,
                                                          CONVENTION))),
    ]
    for limit, attempt in attempts:
        with pytest.raises(SafetyError) as info:
            attempt()
        assert info.value.limit == limit, str(info.value)
        assert "nothing was sent" in str(info.value).lower()
    with pytest.raises(ConventionError):
        robot.replay(CommandProfile(ex.commands.values, 0.001, "total"))
    assert robot.last_recording is before  # no motion ran
    assert np.max(np.abs(robot.q - q_before)) < 5e-3  # the arm stayed put (idle hold)


def test_stop_signal_from_another_thread_brakes_the_arm(connect):
    stop = StopSignal()
    robot = connect(stop=stop, settle_time=0.2)
    zero = CommandProfile(np.zeros((1500, 7)), 0.001, CONVENTION)
    still = Trajectory(np.tile(Q0, (1500, 1)), 0.001)

    class Button(Nobody):
        press = Once(300)

        def disturbance(self, observation):
            if self.press(observation):  # someone presses stop in another thread
                threading.Thread(target=stop, args=("stop button",)).start()
            return np.zeros(3)

    with pytest.raises(MotionStopped, match="stop button") as info:
        robot.replay(zero, Button(), start=Q0, reference=still)
    assert info.value.limit == "stop signal"
    assert info.value.partial.trajectory.n_steps >= 300
    with pytest.raises(SafetyError, match="stop signal"):
        robot.replay(zero, start=Q0, reference=still)
    stop.clear()
    wait_at_rest(robot, speed=0.1)  # braked to rest (within a deadline)


def test_deviation_bound_stops_a_pushed_replay(connect):
    robot = connect(settle_time=0.2, limits=sim_limits(max_deviation=0.02))
    zero = CommandProfile(np.zeros((1500, 7)), 0.001, CONVENTION)
    still = Trajectory(np.tile(Q0, (1500, 1)), 0.001)

    class Shove(Nobody):
        def disturbance(self, observation):
            return np.array([0.0, 40.0, 0.0]) if observation.step >= 100 else np.zeros(3)

    with pytest.raises(MotionStopped, match="deviation limit") as info:
        robot.replay(zero, Shove(), start=Q0, reference=still)
    err = info.value
    assert err.limit == "deviation" and 100 < err.step < 1500 and err.excess > 0
    dev = np.max(np.abs(err.partial.trajectory.positions - Q0), axis=1)
    assert dev[-1] > 0.02 and np.all(dev[:-1] <= 0.02 + 1e-12)


@pytest.mark.slow
def test_one_refinement_iteration_without_a_person_leaves_tau_D_unchanged(robot):
    tau = minimum_jerk(Q0, GOAL, DURATION)
    result = RefinementLoop(robot, Nobody(), alpha=1.0, max_iterations=1).run(np.zeros(2), tau)
    first = result.iterations[0]
    assert first.replayed is not None and not first.replayed.disturbed and not first.updated
    np.testing.assert_array_equal(result.tau_desired.positions, tau.positions)
    assert result.n_refinements == 0 and result.stopped_by == "max_iterations"


@pytest.mark.slow
def test_a_push_during_replay_refines_tau_D_by_eq_1(robot):
    tau = minimum_jerk(Q0, GOAL, DURATION)
    result = RefinementLoop(robot, OnePush(), alpha=1.0, max_iterations=2).run(np.zeros(2), tau)
    first = result.iterations[0]
    assert first.updated and first.replayed.disturbed
    np.testing.assert_allclose(
        first.tau_desired_next.positions,
        tau.positions + first.replayed.trajectory.positions - first.tracked.trajectory.positions,
    )
    lift = first.replayed.extras["ee"][:, 2] - first.tracked.extras["ee"][:, 2]
    assert lift[400] > 0.005  # the 3 N upward push raised the hand by more than 5 mm
    assert result.stopped_by == "teacher" and len(result.iterations) == 2


def test_lost_connection_mid_motion_keeps_the_recorded_data():
    sim = Sim()
    try:
        robot = FrankaRobot(sim.host, settle_time=0.2, limits=sim_limits())
        zero = CommandProfile(np.zeros((2000, 7)), 0.001, CONVENTION)
        still = Trajectory(np.tile(Q0, (2000, 1)), 0.001)

        class Unplug(Nobody):
            unplug = Once(400)

            def disturbance(self, observation):
                if self.unplug(observation):
                    sim.kill()  # the robot's controller goes away mid-motion
                return np.zeros(3)

        with pytest.raises(RobotConnectionError, match="lost the connection") as info:
            robot.replay(zero, Unplug(), start=Q0, reference=still)
        partial = info.value.partial
        assert partial is not None and 400 <= partial.trajectory.n_steps < 2000
        assert partial.commands.convention == CONVENTION
        assert not robot.connected
        with pytest.raises(RobotConnectionError, match="could not connect"):
            robot.connect()
    finally:
        sim.stop()


