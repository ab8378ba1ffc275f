"""Robot-independent safety checks: a refusal names the limit, the step, the joint, the excess."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from incremp import errors
from incremp.errors import IncrempError, SafetyError, ShapeError
from incremp.teaching import safety
from incremp.teaching.minjerk import minimum_jerk
from incremp.teaching.protocols import CommandProfile, Trajectory
from incremp.teaching.safety import (
    ConventionError,
    Deadman,
    DeviationMonitor,
    MotionMonitor,
    MotionStopped,
    RobotConnectionError,
    RobotError,
    RobotFaultError,
    SafetyLimits,
    SpeedRamp,
    StopSignal,
    Workspace,
    check_alignment,
    check_commands,
    check_convention,
    check_trajectory,
    time_scaled,
)

DT = 0.01


def limits3(**kw):
    base = dict(
        position_lower=[-1.0, -2.0, -3.0],
        position_upper=[1.0, 2.0, 3.0],
        velocity=[1.0, 2.0, 3.0],
        acceleration=[10.0, 10.0, 10.0],
        torque=[5.0, 5.0, 1.0],
        torque_rate=[100.0, 100.0, 100.0],
    )
    base.update(kw)
    return SafetyLimits(**base)


# --------------------------------------------------------------------------- SafetyLimits


def test_limits_validate_their_values():
    with pytest.raises(ShapeError, match="one length"):
        SafetyLimits(position_lower=[0, 0], velocity=[1, 1, 1])
    with pytest.raises(ValueError, match="velocity limits must be positive"):
        SafetyLimits(velocity=[1.0, 0.0])
    with pytest.raises(ValueError, match="below position_upper; joint 1"):
        SafetyLimits(position_lower=[0.0, 1.0], position_upper=[1.0, 1.0])
    with pytest.raises(ValueError, match="NaN"):
        SafetyLimits(torque=[np.nan])


def test_scalars_broadcast_to_the_number_of_joints():
    lim = SafetyLimits(velocity=2.0, max_deviation=0.1)
    assert lim.n_joints is None
    seven = lim.for_joints(7)
    assert seven.n_joints == 7
    np.testing.assert_array_equal(seven.velocity, np.full(7, 2.0))
    with pytest.raises(ShapeError, match="7 values"):
        limits3().for_joints(7)
    assert lim.replace(velocity=None).velocity is None
    assert limits3().replace(max_deviation=0.2).max_deviation[0] == 0.2


def test_limit_arrays_are_read_only():
    lim = limits3()
    with pytest.raises(ValueError):
        lim.velocity[0] = 99.0


# --------------------------------------------------------------------------- check_trajectory


def still(n=20, q=(0.0, 0.0, 0.0)):
    return np.tile(np.asarray(q, dtype=float), (n, 1))


def test_a_trajectory_within_limits_passes():
    q = still(200)
    q[:, 0] = np.linspace(-0.5, 0.5, 200)  # 0.5 rad/s, no acceleration
    check_trajectory(Trajectory(q, DT), limits3())


def test_position_violation_names_joint_step_and_excess():
    q = still()
    q[7:, 2] = 3.25  # 0.25 above joint 2's upper limit from step 7 on
    q[9, 1] = -2.5  # a larger violation, but later
    with pytest.raises(SafetyError) as info:
        check_trajectory(Trajectory(q, DT), limits3(velocity=None, acceleration=None))
    err = info.value
    assert (err.limit, err.step, err.joint) == ("joint position", 7, 2)
    assert err.excess == pytest.approx(0.25)
    msg = str(err)
    assert "joint 2 at step 7 (t = 0.070 s)" in msg and "above the upper limit 3" in msg
    assert "13 step(s)" in msg and "nothing was sent" in msg


def test_lower_position_limit():
    q = still()
    q[3, 0] = -1.5
    with pytest.raises(SafetyError, match="below the lower limit -1") as info:
        check_trajectory(Trajectory(q, DT), limits3(velocity=None, acceleration=None))
    assert (info.value.step, info.value.joint, info.value.excess) == (3, 0, pytest.approx(0.5))


def test_velocity_violation_is_measured_by_finite_differences():
    q = still(50)
    q[:, 1] = np.arange(50) * DT * 2.5  # 2.5 rad/s on joint 1 (limit 2) from the first step
    with pytest.raises(SafetyError) as info:
        check_trajectory(Trajectory(q, DT), limits3(position_upper=[9, 9, 9]))
    err = info.value
    assert (err.limit, err.step, err.joint) == ("joint velocity", 0, 1)
    assert err.excess == pytest.approx(0.5)
    assert "rad/s" in str(err)


def test_acceleration_violation():
    q = still(40)
    q[:, 0] = 0.5 * 20.0 * (np.arange(40) * DT) ** 2  # 20 rad/s^2 on joint 0 (limit 10)
    with pytest.raises(SafetyError) as info:
        check_trajectory(Trajectory(q, DT), limits3(velocity=None, position_upper=[9, 9, 9]))
    # numpy.gradient twice: the first two samples see 10 and 15 of the 20 rad/s^2, later all 20
    assert (info.value.limit, info.value.joint, info.value.step) == ("joint acceleration", 0, 1)
    assert info.value.excess == pytest.approx(5.0)
    interior = still(40)
    interior[:, 0] = q[:, 0]
    with pytest.raises(SafetyError) as info:
        check_trajectory(
            Trajectory(interior[10:], DT),
            limits3(velocity=None, position_upper=[9, 9, 9], acceleration=[16.0, 10.0, 10.0]),
        )
    assert (info.value.step, info.value.excess) == (2, pytest.approx(4.0))


def test_disabled_limits_are_not_checked():
    q = still()
    q[:, 0] = np.linspace(0, 50, 20)
    check_trajectory(Trajectory(q, DT), SafetyLimits())


def test_joint_count_mismatch_is_a_shape_error():
    with pytest.raises(ShapeError, match="3 joints but the trajectory has 2"):
        check_trajectory(Trajectory(np.zeros((5, 2)), DT), limits3())


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3), min_size=2, max_size=30),
)
def test_position_check_refuses_exactly_the_trajectories_that_leave_the_box(rows):
    q = np.array(rows)
    lim = SafetyLimits(position_lower=[-1.0, -1.5, -0.5], position_upper=[1.0, 0.5, 1.5])
    over = np.maximum(q - lim.position_upper, lim.position_lower - q)
    if not np.any(over > 0):
        check_trajectory(Trajectory(q, DT), lim)
        return
    with pytest.raises(SafetyError) as info:
        check_trajectory(Trajectory(q, DT), lim)
    step = int(np.flatnonzero((over > 0).any(axis=1))[0])
    assert info.value.step == step
    assert info.value.excess == pytest.approx(over[step].max())
    assert info.value.joint == int(np.argmax(over[step]))


# --------------------------------------------------------------------------- check_commands


def test_torque_violation():
    u = np.zeros((10, 3))
    u[4, 2] = -1.5
    with pytest.raises(SafetyError) as info:
        check_commands(CommandProfile(u, DT), limits3())
    err = info.value
    assert (err.limit, err.step, err.joint) == ("joint torque", 4, 2)
    assert err.excess == pytest.approx(0.5)
    assert "Nm" in str(err)


def test_torque_rate_violation_is_reported_at_the_later_sample():
    u = np.zeros((10, 3))
    u[6:, 0] = 2.0  # 2 Nm in 10 ms = 200 Nm/s (limit 100)
    with pytest.raises(SafetyError) as info:
        check_commands(CommandProfile(u, DT), limits3())
    err = info.value
    assert (err.limit, err.step, err.joint) == ("torque rate", 6, 0)
    assert err.excess == pytest.approx(100.0)


def test_commands_within_limits_pass():
    u = np.full((10, 3), 0.5)
    check_commands(CommandProfile(u, DT, "gravity_excluded"), limits3())


def test_conventions_must_match():
    p = CommandProfile(np.zeros((3, 2)), DT, "total")
    check_convention(p, "total")
    with pytest.raises(
        ConventionError,
        match="a Franka replays .*'gravity_excluded' convention.*'total' convention",
    ):
        check_convention(p, "gravity_excluded", robot="a Franka")
    assert issubclass(ConventionError, ValueError) and issubclass(ConventionError, IncrempError)


# --------------------------------------------------------------------------- run-time monitors


def test_stop_signal_is_raised_from_another_thread():
    stop = StopSignal()
    assert not stop.is_set and stop.reason == ""
    stop.check(3)  # not raised: nothing happens
    t = threading.Thread(target=stop, args=("button",))
    t.start()
    assert stop.wait(5.0)
    t.join()
    stop.stop("second reason")  # the first reason is kept
    assert stop.is_set and stop.reason == "button"
    with pytest.raises(SafetyError, match="stop signal at step 12: button") as info:
        stop.check(12)
    assert (info.value.limit, info.value.step) == ("stop signal", 12)
    stop.clear()
    assert not stop.is_set
    stop.check(13)


def test_deviation_monitor_bounds_each_joint():
    ref = np.zeros((5, 2))
    mon = DeviationMonitor(ref, [0.1, 0.2], dt=0.5)
    mon.check(0, [0.09, -0.19])
    with pytest.raises(SafetyError) as info:
        mon.check(2, [0.0, 0.25])
    err = info.value
    assert (err.limit, err.step, err.joint) == ("deviation", 2, 1)
    assert err.excess == pytest.approx(0.05)
    assert "t = 1.000 s" in str(err) and "the motion was stopped" in str(err)
    assert mon.largest == pytest.approx(0.25)
    mon.check(99, [0.0, 0.0])  # steps past the end compare with the last row
    with pytest.raises(ValueError, match="positive"):
        DeviationMonitor(ref, 0.0)


def test_motion_monitor_checks_stop_then_limits_then_deviation():
    lim = limits3(max_deviation=0.1)
    stop = StopSignal()
    mon = MotionMonitor(
        lim, deviation=DeviationMonitor(np.zeros((10, 3)), 0.1), stop=stop, dt=0.001
    )
    mon.check(0, np.zeros(3), np.zeros(3))
    with pytest.raises(SafetyError) as info:
        mon.check(5, [0.0, 0.0, 0.0], [0.0, 2.5, 0.0])
    assert (info.value.limit, info.value.step, info.value.joint) == ("joint velocity", 5, 1)
    assert "measured velocity of joint 1 at step 5" in str(info.value)
    with pytest.raises(SafetyError) as info:
        mon.check(6, [1.2, 0.0, 0.0], np.zeros(3))
    assert (info.value.limit, info.value.step) == ("joint position", 6)
    with pytest.raises(SafetyError) as info:
        mon.check(7, [0.5, 0.0, 0.0], np.zeros(3))
    assert info.value.limit == "deviation"
    stop.stop("halt")
    with pytest.raises(SafetyError) as info:
        mon.check(8, [1.2, 0.0, 0.0], np.zeros(3))
    assert info.value.limit == "stop signal"



def test_motion_monitor_stops_on_a_nan_reading():
    """NaN compares False with every bound, so it must be caught explicitly."""
    for lim in (limits3(), SafetyLimits()):
        mon = MotionMonitor(lim, dt=0.001)
        with pytest.raises(SafetyError) as info:
            mon.check(3, [0.0, np.nan, 0.0], np.zeros(3))
        assert (info.value.limit, info.value.step, info.value.joint) == ("joint position", 3, 1)
        assert "nan" in str(info.value)
        with pytest.raises(SafetyError) as info:
            mon.check(4, np.zeros(3), [0.0, 0.0, np.nan])
        assert (info.value.limit, info.value.joint) == ("joint velocity", 2)

def test_errors_that_carry_partial_data():
    err = MotionStopped("stopped", limit="deviation", step=4, excess=0.1, partial=None)
    assert isinstance(err, SafetyError) and err.partial is None and err.step == 4
    conn = RobotConnectionError("lost", partial=None)
    assert isinstance(conn, ConnectionError) and isinstance(conn, RobotError)
    fault = RobotFaultError("reflex", mode="Reflex", errors="[cartesian_reflex]")
    assert fault.mode == "Reflex" and isinstance(fault, IncrempError)


# --------------------------------------------------------------------------- errors live in errors


def test_error_classes_live_in_incremp_errors_and_are_re_exported():
    for name in ("ConventionError", "MotionStopped", "RobotError", "RobotConnectionError",
                 "RobotFaultError"):
        cls = getattr(errors, name)
        assert cls.__module__ == "incremp.errors"
        assert getattr(safety, name) is cls


# --------------------------------------------------------------------------- jerk, alignment


def test_jerk_violation_is_found_by_third_differences():
    # a minimum-jerk reach of 1 rad in 0.5 s has peak jerk 60 / 0.5^3 = 480 rad/s^3 at t = 0
    q = np.zeros((501, 3))
    q[:, 0] = minimum_jerk([0.0], [1.0], 0.5, 0.001).positions[:, 0]
    loose = limits3(velocity=None, acceleration=None, position_lower=None, position_upper=None)
    check_trajectory(Trajectory(q, 0.001), loose.replace(jerk=[500.0] * 3))
    with pytest.raises(SafetyError) as info:
        check_trajectory(Trajectory(q, 0.001), loose.replace(jerk=[400.0] * 3))
    assert info.value.limit == "joint jerk" and info.value.joint == 0
    assert 0 < info.value.excess <= 480.0 - 400.0 + 1.0


def test_alignment_refuses_a_far_start_and_names_the_joint():
    q = np.zeros(3)
    assert check_alignment(q, [0.01, -0.02, 0.0], 0.05) == pytest.approx(0.02)
    with pytest.raises(SafetyError, match="joint 1.*alignment bound 0.05") as info:
        check_alignment(q, [0.01, -0.3, 0.0], 0.05)
    assert info.value.limit == "approach" and info.value.excess == pytest.approx(0.25)
    assert check_alignment(q, [5.0, 0.0, 0.0], None) == 5.0  # no bound


# --------------------------------------------------------------------------- speed


@settings(max_examples=30, deadline=None)
@given(st.floats(0.1, 1.0))
def test_time_scaling_slows_velocity_by_the_fraction(fraction):
    tau = minimum_jerk(np.zeros(2), np.array([0.5, -0.3]), 0.5, 0.001)
    slow = time_scaled(tau, fraction)
    assert slow.dt == tau.dt
    np.testing.assert_allclose(slow.positions[[0, -1]], tau.positions[[0, -1]], atol=1e-12)
    v = np.abs(np.gradient(tau.positions, tau.dt, axis=0)).max(axis=0)
    v_slow = np.abs(np.gradient(slow.positions, slow.dt, axis=0)).max(axis=0)
    np.testing.assert_allclose(v_slow, fraction * v, rtol=0.02)


def test_speed_ramp_starts_each_context_slow():
    ramp = SpeedRamp()
    assert ramp.fraction([0.1, 0.2]) == 0.25
    ramp.completed([0.1, 0.2])
    assert ramp.fraction([0.1, 0.2]) == 1.0 and ramp.fraction([0.3, 0.2]) == 0.25
    three = SpeedRamp((0.1, 0.5, 1.0))
    fractions = []
    for _ in range(4):
        fractions.append(three.fraction([1.0]))
        three.completed([1.0])
    assert fractions == [0.1, 0.5, 1.0, 1.0]
    with pytest.raises(ValueError, match="speed fractions"):
        SpeedRamp((0.0, 1.0))
    with pytest.raises(ValueError, match="speed fraction"):
        time_scaled(Trajectory(still(), DT), 1.5)


# --------------------------------------------------------------------------- per-cycle checks


def test_sent_torque_and_its_rate_are_checked_each_cycle():
    m = MotionMonitor(limits3(), dt=0.001)  # torque 5, 5, 1 Nm; rate 100 Nm/s = 0.1 Nm/cycle
    m.check_sent(3, [4.0, -4.0, 0.5], [4.0, -4.0, 0.45])
    with pytest.raises(SafetyError, match="torque sent of joint 2 at step 3") as info:
        m.check_sent(3, [0.0, 0.0, 1.5])
    assert info.value.limit == "joint torque"
    with pytest.raises(SafetyError) as info:
        m.check_sent(7, [0.0, 0.3, 0.0], [0.0, 0.0, 0.0])  # 300 Nm/s on joint 1
    assert info.value.limit == "torque rate" and info.value.joint == 1
    assert info.value.excess == pytest.approx(200.0, rel=1e-3)


def test_contact_and_workspace_checks():
    box = Workspace((-0.5, -0.5, 0.0), (0.5, 0.5, 1.0))
    m = MotionMonitor(limits3(external_force=20.0, external_torque=[5.0, 5.0, 2.0],
                              workspace=box), dt=0.001)
    m.check_contact(0, [10.0, 10.0, 10.0], [1.0, -1.0, 1.0])  # 17.3 N
    with pytest.raises(SafetyError, match="contact force") as info:
        m.check_contact(4, [15.0, 15.0, 0.0])
    assert info.value.excess == pytest.approx(np.hypot(15, 15) - 20.0)
    with pytest.raises(SafetyError) as info:
        m.check_contact(4, None, [0.0, 0.0, -2.5])
    assert info.value.limit == "contact torque" and info.value.joint == 2
    m.check_point(0, [0.4, -0.4, 0.5])
    with pytest.raises(SafetyError, match="outside the box.*on z by 0.1") as info:
        m.check_point(9, [0.0, 0.0, -0.1])
    assert info.value.limit == "workspace"
    MotionMonitor(limits3()).check_point(0, [9.0, 9.0, 9.0])  # no box: nothing checked
    with pytest.raises(ValueError, match="lower bound must lie below"):
        Workspace((0.0, 0.0, 1.0), (1.0, 1.0, 1.0))


# --------------------------------------------------------------------------- deadman


def _wait_for(condition, timeout=2.0):
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "condition not met before the deadline"
        time.sleep(0.002)


def test_deadman_release_and_disconnect_trip_the_stop_signal_at_once():
    stop = StopSignal()
    with Deadman(stop, timeout=0.5) as dm:
        with pytest.raises(SafetyError, match="deadman not held") as info:
            dm.check()
        assert info.value.limit == "deadman"
        dm.hold()
        assert dm.held and not stop.is_set
        dm.check()
        dm.release()
        assert stop.is_set and "released" in stop.reason and not dm.held
        dm.hold()  # holding again lowers the signal this deadman raised
        assert not stop.is_set and dm.held
        dm.disconnect()
        assert stop.is_set and "disconnected" in stop.reason
        assert dm.trips == ["the deadman was released", "the teaching page disconnected"]


def test_deadman_watchdog_trips_when_the_heartbeat_stops():
    stop = StopSignal()
    timeout = 0.3  # 30 heartbeat periods: a loaded machine's late sleep does not trip it
    with Deadman(stop, timeout=timeout) as dm:
        dm.hold()
        for _ in range(10):  # a steady heartbeat keeps it held
            time.sleep(0.01)
            dm.heartbeat()
        assert not stop.is_set
        last = time.monotonic()
        _wait_for(lambda: stop.is_set)
        assert "no heartbeat" in stop.reason
        assert time.monotonic() - last >= timeout  # not before the timeout


def test_deadman_never_lowers_a_stop_it_did_not_raise():
    stop = StopSignal()
    with Deadman(stop) as dm:
        dm.hold()
        stop("stop button")
        dm.release()
        dm.hold()
        assert stop.is_set and stop.reason == "stop button"


def test_a_disconnect_after_a_release_still_lets_the_next_hold_lower_the_signal():
    """The console's page: the key goes up (a trip), then the page closes (a second trip)."""
    stop = StopSignal()
    with Deadman(stop) as dm:
        dm.hold()
        dm.release()
        dm.disconnect()
        assert stop.is_set and "released" in stop.reason  # the first reason is kept
        dm.hold()  # the next page's press
        assert not stop.is_set and dm.held


def test_a_late_heartbeat_after_the_release_does_not_re_arm_the_deadman():
    stop = StopSignal()
    with Deadman(stop) as dm:
        dm.hold()
        dm.release()
        dm.heartbeat()  # in flight when the key went up
        assert stop.is_set and not dm.held


def test_a_motion_stops_on_a_stop_that_was_cleared_before_it_looked():
    stop = StopSignal()
    m = MotionMonitor(limits3(), stop=stop)
    m.check(0, np.zeros(3))
    stop("brief stop")
    stop.clear()  # lowered again before the next control cycle
    with pytest.raises(SafetyError, match="brief stop"):
        m.check(1, np.zeros(3))
    MotionMonitor(limits3(), stop=stop).check(0, np.zeros(3))  # a new motion may run
