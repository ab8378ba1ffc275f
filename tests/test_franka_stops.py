"""Stops in every phase, against franky-sim stepping at wall-clock speed, on loopback.

The bounds here are the console's promises, in wall-clock time: a stop during the approach or
the movement stops the arm within 0.05 rad and ``track`` returns within 0.5 s; a released
deadman or a heartbeat that stops (the page froze) stops a replay within 250 ms. The watchdog
runs in wall-clock time, so the simulator must too (``franky-sim -s mujoco``; the half-speed
simulator of ``test_franka_sim.py`` would double every braking time). This module starts its own
simulator after that module's has stopped, so the two never compete for the CPU. Each test
prints what it measured.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from franka_sim_helpers import require_franky_sim  # skips without franky-control, franky-sim

franky = require_franky_sim()
pytestmark = pytest.mark.timeout(240)

from franka_sim_helpers import (  # noqa: E402
    Q0,
    Nobody,
    Once,
    connector,
    first_measured,
    minimum_jerk,
    simulator,
    time_to_rest,
    wait_at_rest,
    when,
)
from incremp.errors import MotionStopped, SafetyError  # noqa: E402
from incremp.robots.franka import CONVENTION  # noqa: E402
from incremp.teaching.protocols import CommandProfile, Trajectory  # noqa: E402
from incremp.teaching.safety import Deadman, StopSignal  # noqa: E402


@pytest.fixture(scope="module")
def realtime_sim():
    """franky-sim at wall-clock speed, it and this process at a raised priority."""
    with simulator() as s:
        yield s


@pytest.fixture
def connect(realtime_sim):
    """Make a FrankaRobot on the simulator; closed after the test (one client at a time)."""
    yield from connector(realtime_sim.host)


def test_a_stop_during_the_approach_stops_the_arm_and_track_returns(connect):
    """The issue's case: a +0.6 rad approach of joint 1, stopped while the arm moves."""
    stop = StopSignal()
    robot = connect(stop=stop, settle_time=0.2)
    robot.move_to_start(Q0)  # the arm now rests at Q0
    start = Q0 + 0.6 * np.eye(7)[0]  # the next movement starts 0.6 rad away on joint 1
    seen: dict[str, object] = {}

    def moved() -> bool:
        return float(robot._state().q[0] - Q0[0]) > 0.1  # mid-approach, at speed

    def press():
        state = robot._state()
        seen["q"], seen["dq"] = np.array(state.q, dtype=float), np.array(state.dq, dtype=float)
        seen["t"] = time.monotonic()
        stop("stop pressed during the approach")

    done = when(moved, press)
    try:
        with pytest.raises(SafetyError, match="stop pressed"):
            robot.track(Trajectory(np.tile(start, (200, 1)), 0.001))
        returned = time.monotonic()
    finally:
        done.set()
    assert "q" in seen, "the approach finished before the stop was pressed"
    q_rest = wait_at_rest(robot)
    further = float(abs(q_rest[0] - seen["q"][0]))
    took = returned - seen["t"]
    print(f"approach stop at {seen['q'][0] - Q0[0]:.3f} rad, {seen['dq'][0]:.3f} rad/s: "
          f"{further:.4f} rad further; track returned {took:.3f} s after the stop")
    assert abs(seen["dq"][0]) > 0.05  # the stop came while the arm was moving
    assert further <= 0.05
    assert took <= 0.5
    stop.clear()




def _replay_stopped_by(connect, trip, label, attempts=3):
    """:func:`_replay_once` until the event stopped the replay (up to ``attempts`` times)."""
    return first_measured(lambda: _replay_once(connect, trip, label), attempts, label)


def _replay_once(connect, trip, label):
    """Replay a still profile with a held deadman; ``trip(deadman, beating)`` at step 300.

    Returns the seconds from the event (the release, or the page's last heartbeat) until the arm
    is at rest (:func:`~franka_sim_helpers.time_to_rest`), and the error; ``None`` if the
    watchdog stopped the replay before the event.
    """
    stop = StopSignal()
    deadman = Deadman(stop)  # default heartbeat timeout, beats every 20 ms as the page does
    robot = connect(deadman=deadman, settle_time=0.2)
    zero = CommandProfile(np.zeros((3000, 7)), 0.001, CONVENTION)
    still = Trajectory(np.tile(Q0, (3000, 1)), 0.001)
    beating = threading.Event()
    beating.set()
    times: dict[str, float] = {}

    def heartbeat():
        while beating.is_set():
            deadman.heartbeat()
            times["beat"] = time.monotonic()
            time.sleep(0.02)

    deadman.hold()  # the key goes down
    threading.Thread(target=heartbeat, daemon=True).start()

    class Trip(Nobody):
        event = Once(300)

        def disturbance(self, observation):
            if self.event(observation):
                threading.Thread(target=trip, args=(deadman, beating, times)).start()
            # a steady 5 N push: the arm moves, so it has something to stop
            return np.array([0.0, 5.0, 0.0]) if observation.step >= 100 else np.zeros(3)

    try:
        with pytest.raises(MotionStopped, match="deadman") as info:
            robot.replay(zero, Trip(), start=Q0, reference=still)
    finally:
        beating.clear()
        deadman.close()
    err = info.value
    wait_at_rest(robot, speed=0.02)  # it is at rest (with a deadline)
    if "event" not in times:
        print(f"{label}: the watchdog tripped before the event (a starved heartbeat); again")
        return None
    return time_to_rest(err, times["event"], label), err


def test_a_released_deadman_stops_a_replay_within_250_ms(connect):
    def release(deadman, beating, times):
        beating.clear()
        times["event"] = time.monotonic()
        deadman.release()

    took, err = _replay_stopped_by(connect, release, "released deadman")
    assert err.limit == "stop signal" and "released" in str(err)
    assert took <= 0.25


def test_a_stopped_heartbeat_stops_a_replay_within_250_ms(connect):
    def page_freezes(deadman, beating, times):  # no release, no disconnect: the beat stops
        last = times["beat"]
        beating.clear()
        deadline = time.monotonic() + 1.0  # the heartbeat thread may be beating right now
        while time.monotonic() < last + 0.025 and time.monotonic() < deadline:
            time.sleep(0.001)
        times["event"] = times["beat"]  # the page's last heartbeat

    took, err = _replay_stopped_by(connect, page_freezes, "stopped heartbeat")
    assert "no heartbeat" in str(err)
    assert took <= 0.25


def test_a_stop_during_tracking_stops_the_arm_and_track_returns(connect):
    stop = StopSignal()
    robot = connect(stop=stop, settle_time=0.2)
    tau = minimum_jerk(Q0, Q0 + 0.6 * np.eye(7)[0], 1.5)
    seen: dict[str, object] = {}

    def moving() -> bool:
        return float(robot._state().q[0] - Q0[0]) > 0.2  # mid-movement, near peak speed

    def press():
        state = robot._state()
        seen["q"], seen["dq"] = np.array(state.q, dtype=float), np.array(state.dq, dtype=float)
        seen["t"] = time.monotonic()
        stop("stop pressed while tracking")

    robot.connect()
    wait_at_rest(robot)
    done = when(moving, press)
    try:
        with pytest.raises(MotionStopped, match="stop pressed") as info:
            robot.track(tau)
        returned = time.monotonic()
    finally:
        done.set()
    q_rest = wait_at_rest(robot)
    further = float(abs(q_rest[0] - seen["q"][0]))
    took = returned - seen["t"]
    print(f"tracking stop at {seen['q'][0] - Q0[0]:.3f} rad, {seen['dq'][0]:.3f} rad/s: "
          f"{further:.4f} rad further; track returned {took:.3f} s after the stop")
    assert "of the movement" in str(info.value) and abs(seen["dq"][0]) > 0.2
    # braking within the FR3's torque-rate limit takes ~0.1 s (robot clock, see the deadman
    # tests): the arm goes no further than 0.1 s at the speed it had
    assert further <= 0.1 * abs(seen["dq"][0])
    assert took <= 0.5
    stop.clear()
