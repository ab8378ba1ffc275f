"""Shared by the franky-sim tests: start franky-sim, the FR3 limits it can honour, helpers.

libfranka always uses TCP port 1337, so the simulator picks the first loopback *address*
(127.0.0.1, 127.0.0.2, ...) whose port is free and prints it; the client connects with
``RealtimeConfig.Ignore`` (no real-time kernel here).
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from incremp.robots.franka import DEFAULT_STIFFNESS, FrankaRobot, default_start, fr3_limits
from incremp.teaching.minjerk import minimum_jerk as _minimum_jerk

Q0 = default_start()
#: a stiffer hold while settling at the start shrinks the friction band there
SETTLE_STIFFNESS = 4.0 * np.array(DEFAULT_STIFFNESS)
#: franky-sim's own command line (``franky-sim -s mujoco``): steps at wall-clock speed
CLI = "import sys; from franky_sim.run_server import main; sys.exit(main())"
#: the same server, stepping every 2 ms of wall-clock time instead of 1 ms (simulated time still
#: advances 1 ms per step): the client, on a loaded machine without a real-time kernel, then
#: answers every cycle in time, as it does on a real-time kernel next to a real robot
HALF_SPEED = """
import franky_sim
from franky_sim.mujoco_simulator import MujocoSimulator
with MujocoSimulator() as sim:
    robot = sim.add_robot()
    with franky_sim.SimulationServer(sim) as server:
        print(f"Connect to the server using '{robot.hostname}' as the robot IP address")
        server.run_forever(realtime=2.0)
"""


#: Scheduling priority (nice) of the simulator and of the test process while franky-sim tests
#: run: a real Franka's controller is never starved by the workstation's other work, and
#: libfranka gives its control thread real-time priority on a real-time kernel
#: (RealtimeConfig.Enforce), so on a shared machine both processes get a higher priority here
#: (only if allowed: root; otherwise they run at normal priority).
PRIORITY = -10


@contextlib.contextmanager
def raised_priority(nice: int = PRIORITY):
    """This process at ``nice`` (if allowed) while the block runs; back to normal after."""
    raised = 0
    try:
        os.nice(nice)
        raised = nice
    except OSError:  # not allowed (not root): run at normal priority
        pass
    try:
        yield raised
    finally:
        if raised:
            os.nice(-raised)


@contextlib.contextmanager
def simulator(code: str = CLI):
    """A franky-sim process (``code``: :data:`CLI` or :data:`HALF_SPEED`) and this process,
    both at :data:`PRIORITY`; stopped after the block."""
    sim = Sim(code, nice=PRIORITY)
    try:
        with raised_priority():
            yield sim
    finally:
        sim.stop()


def require_franky_sim():
    """Skip the calling test module unless franky-control >= 2.0 and franky-sim are installed.

    Call it at the top of a module, before importing this helper's franky users; returns
    the ``franky`` module.
    """
    franky = pytest.importorskip(
        "franky", reason="franky-control is not installed (pip install 'incremp[franka]')")
    if not hasattr(franky, "JointImpedanceTrackingMotion"):
        pytest.skip("the installed 'franky' is not franky-control >= 2.0",
                    allow_module_level=True)
    pytest.importorskip("franky_sim",
                        reason="franky-sim is not installed (pip install franky-sim)")
    return franky


def minimum_jerk(start, goal, duration, dt=0.001):
    """A minimum-jerk trajectory at the Franka's 1 ms control period."""
    return _minimum_jerk(start, goal, duration, dt)


def sim_limits(**kw):
    """The FR3 preset without the contact-torque stop.

    franky-sim 1.0.4 reports the measured ``tau_J`` (gravity included) as
    ``tau_ext_hat_filtered`` (``base_simulator.py``), not an estimate of external torques, so
    that check would trip on gravity alone.
    """
    return fr3_limits(external_torque=None, **kw)


def connector(host: str):
    """Yield ``make(**kw) -> FrankaRobot`` on ``host``, closing the previous robot first.

    franky-sim (like a real Franka) serves one client at a time: a second connection waits
    until the first is closed, so ``make`` closes and collects the previous one (dropping the
    franky.Robot closes its socket). The last one is closed when the generator ends (use it
    as a fixture body: ``yield from connector(sim.host)``).
    """
    active: list[FrankaRobot] = []

    def make(**kw) -> FrankaRobot:
        while active:
            active.pop().close()
        gc.collect()
        kw.setdefault("settle_stiffness", SETTLE_STIFFNESS)
        kw.setdefault("limits", sim_limits())
        r = FrankaRobot(host, **kw)
        active.append(r)
        return r

    yield make
    while active:
        active.pop().close()
    gc.collect()


class Once:
    """Fires once per motion, at the first observed step at or past ``step``.

    Without a real-time kernel the control loop can skip a 1 ms cycle (franky reports the next
    cycle's time), so ``observation.step == n`` may never be seen: a trigger on an exact step
    then silently never fires. A step lower than the last one seen starts a new motion.
    """

    def __init__(self, step: int):
        self.step, self.last, self.fired, self.motions = step, None, False, 0

    def __call__(self, observation) -> bool:
        k = observation.step
        if self.last is None or k < self.last:
            self.fired, self.motions = False, self.motions + 1
        self.last = k
        if not self.fired and k >= self.step:
            self.fired = True
            return True
        return False


class Nobody:
    """No person: never satisfied, never pushes."""

    def watch(self, context, tau_desired, tracked):
        pass

    def satisfied(self, context, execution):
        return False

    def disturbance(self, observation):
        return np.zeros(3)


try:  # looked up here: the child of a fork should not import anything
    _prctl = ctypes.CDLL("libc.so.6", use_errno=True).prctl
except (OSError, AttributeError):  # not glibc Linux
    _prctl = None


def _start_child(nice: int) -> None:
    """In the simulator's process before it runs: die with the parent, take its priority."""
    _die_with_parent()
    if nice:
        try:
            os.nice(nice)
        except OSError:  # not allowed (not root): run at normal priority
            pass


def _die_with_parent() -> None:
    """Linux: kill the simulator if the test process dies without tearing it down."""
    if _prctl is not None:
        _prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


class Sim:
    """A running franky-sim process and the loopback address it serves."""

    def __init__(self, code: str = CLI, timeout: float = 60.0, nice: int = 0):
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-c", code, "-s", "mujoco"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
            preexec_fn=lambda: _start_child(nice),
        )
        lines: queue.Queue[str] = queue.Queue()
        self.output: list[str] = []

        def pump():
            for line in self.proc.stdout:
                lines.put(line)
                self.output.append(line)

        threading.Thread(target=pump, daemon=True).start()
        deadline = time.monotonic() + timeout
        self.host = None
        while self.host is None:
            try:
                line = lines.get(timeout=max(0.1, deadline - time.monotonic()))
            except queue.Empty:
                self.stop()
                pytest.fail(f"franky-sim did not start within {timeout} s: {''.join(self.output)}")
            match = re.search(r"using '([\d.]+)' as the robot IP", line)
            if match:
                self.host = match.group(1)
            elif self.proc.poll() is not None:
                pytest.fail(f"franky-sim exited: {''.join(self.output)}")

    def kill(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=10)

    def stop(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.kill()




def wait_at_rest(robot, deadline_s=5.0, speed=0.01):
    """Wait (with a deadline) until every joint moves slower than ``speed`` rad/s; return q."""
    deadline = time.monotonic() + deadline_s
    while True:
        state = robot._state()
        if np.max(np.abs(state.dq)) < speed:
            return np.array(state.q, dtype=float)
        assert time.monotonic() < deadline, f"the arm did not come to rest: dq = {state.dq}"
        time.sleep(0.01)


def when(condition, action, deadline_s=20.0):
    """Run ``action()`` in a thread as soon as ``condition()`` holds (polled every 1 ms)."""
    done = threading.Event()

    def watch():
        deadline = time.monotonic() + deadline_s
        while not done.is_set() and time.monotonic() < deadline:
            if condition():
                action()
                return
            time.sleep(0.001)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return done




def time_to_rest(err, event: float, label: str) -> float:
    """Seconds from ``event`` (``time.monotonic()``) until the arm rested after the stop.

    The wall-clock time until the control cycle that tripped (``err.tripped_at``) plus the
    robot-clock time from that cycle to the first cycle at rest (``err.braking_time``, taken in
    the control thread; on a real robot both clocks are the wall clock), printed; the arm must
    have braked within 0.05 rad.
    """
    detected = err.tripped_at - event
    took = detected + err.braking_time
    print(f"{label}: replay stopped at step {err.step}; tripped {1000 * detected:.0f} ms after "
          f"the event, at rest {1000 * err.braking_time:.0f} ms (robot clock) and "
          f"{err.braking_distance:.4f} rad later: {1000 * took:.0f} ms in all")
    assert err.braking_distance < 0.05
    return took


def first_measured(attempt, attempts: int, label: str):
    """``attempt()`` until it measures something (not ``None``), at most ``attempts`` times.

    An attempt measures nothing when the arm was stopped before the event (on a loaded machine
    the test's own heartbeat thread can starve past the deadman's timeout: the safe outcome).
    """
    for _ in range(attempts):
        result = attempt()
        if result is not None:
            return result  # (an attempt that measured nothing has said why)
    raise AssertionError(f"{label}: the arm was stopped before the event on every attempt")
