"""Through the console: a released deadman, a closed page and STOP each stop a replay in 250 ms.

The whole path is measured: the websocket message (or the closed connection) reaches the
console's server, the :class:`~incremp.teaching.safety.Deadman` (or the Stop button's handler)
trips the stop signal, the FrankaRobot's 1 kHz callback brakes the arm, franky's
TorqueStopMotion ends once the arm rests. The figure is the wall-clock time from the event in
the test (the deadman message sent, the websocket closed, the stop sent) to the control cycle
that tripped, plus the robot-clock time from that cycle until the arm was at rest
(``MotionStopped.braking_time``), as in ``test_franka_stops.py``, whose simulator set-up
(franky-sim at wall-clock speed, raised priority) this module shares. On a loaded machine the
test's own heartbeat thread may starve for longer than the 80 ms timeout; the watchdog then
stops the motion before the event (the safe outcome, which measures nothing), and the attempt
is repeated (up to four times); so is one that a late control cycle (a gap over 50 ms, which
also stops the arm) ended early.
"""

from __future__ import annotations

import gc
import threading
import time

import numpy as np
import pytest

from franka_sim_helpers import require_franky_sim  # skips without franky-control, franky-sim

franky = require_franky_sim()
pytestmark = [pytest.mark.slow, pytest.mark.timeout(400)]

from franka_sim_helpers import (  # noqa: E402
    SETTLE_STIFFNESS,
    Once,
    first_measured,
    sim_limits,
    simulator,
    time_to_rest,
)
from incremp.errors import MotionStopped  # noqa: E402
from incremp.web.app import create_app  # noqa: E402
from incremp.web.franka_scene import FrankaScene  # noqa: E402
from incremp.web.manager import TeachingManager  # noqa: E402
from incremp.web.server import ServerThread  # noqa: E402
from test_web_franka import Page  # noqa: E402

#: what the stop's message says, per trigger
EXPECTED = {"release": "released", "disconnect": "disconnected", "stop": "Stop pressed"}
#: attempts before giving up when the replay was stopped before the event (see above)
ATTEMPTS = 4
BOUND = 0.25  # s: the console's promise


class Trip:
    """A steady 5 N push from step 100 (the arm moves); at step 300 ``event()`` in a thread."""

    def __init__(self):
        self.at, self.event = Once(300), None

    def watch(self, context, tau_desired, tracked):
        pass

    def satisfied(self, context, execution):
        return False

    def disturbance(self, observation):
        if self.at(observation) and self.event is not None:
            threading.Thread(target=self.event, daemon=True).start()
        return np.array([0.0, 5.0, 0.0]) if observation.step >= 100 else np.zeros(3)


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    with simulator() as sim:
        yield from _served(sim, tmp_path_factory)


def _served(sim, tmp_path_factory):
    trip = Trip()
    scene = FrankaScene(sim.host, duration=3.0, first_speed=1.0, limits=sim_limits(), push=trip,
                        push_threshold=None,
                        robot_options={"settle_stiffness": SETTLE_STIFFNESS, "settle_time": 0.2})
    manager = TeachingManager(scene, tmp_path_factory.mktemp("stops") / "f.db", track_speed=0.0)
    try:
        with ServerThread(create_app(manager)) as srv:
            srv.scene, srv.manager, srv.trip = scene, manager, trip
            yield srv
    finally:
        scene.close()
        gc.collect()


def _wait_context(manager, waiting=("context",), deadline_s=30.0) -> str:
    deadline = time.monotonic() + deadline_s
    while (now := manager.status()["waiting_for"]) not in waiting:
        assert time.monotonic() < deadline, f"the console did not end the context: " \
                                            f"{manager.status()}"
        time.sleep(0.005)
    return now


def _controlling_page(console) -> Page:
    """A page that controls the console, with no stopped context left waiting."""
    page = Page(console)
    if page.welcome["role"] != "controller":  # the previous page's close is still on its way
        page.until(lambda m: m["type"] == "role" and m["role"] == "controller")
    if console.manager.status()["waiting_for"] == "resume":  # stopped by a closed page: end it
        page.send({"type": "cancel"})
        _wait_context(console.manager)
    return page


def _attempt(console, how: str):
    """Teach up to a replay, trip it by ``how`` at step 300; the seconds to rest, or None."""
    page = _controlling_page(console)
    times: dict[str, float] = {}

    def event():
        times["event"] = time.monotonic()
        if how == "release":
            page.release()
        elif how == "stop":
            page.send({"type": "stop"})
        else:
            page.beating.clear()
            page.close()

    console.trip.event = None
    page.hold()
    page.safety(deadman=True)
    page.send({"type": "run", "context": (np.array(page.welcome["scene"]["rest"][-1])
                                          + [0.0, 0.05, 0.0]).tolist()})
    reply = page.until(lambda m: m["type"] == "error" or (
        m["type"] == "status" and m["waiting_for"] == "confirm"))
    if reply["type"] == "error":  # e.g. busy: the previous attempt is still winding down
        print(f"{how}: run refused ({reply['message']}); again")
        page.close()
        return None
    page.send({"type": "confirm"})
    status = page.until(lambda m: m["type"] == "error" or (
        m["type"] == "status" and m["waiting_for"] in ("decision", "context")), timeout=60)
    if status["type"] == "error":  # the watchdog tripped before the confirm arrived
        print(f"{how}: confirm refused ({status['message']}); again")
        page.send({"type": "cancel"})
        _wait_context(console.manager)
        page.close()
        return None
    if status["waiting_for"] == "decision":
        console.trip.event = event
        page.send({"type": "run"})
    waiting = _wait_context(console.manager, ("context", "resume"))  # a stop: it waits
    err = console.scene.robot.last_error
    if how == "stop" and "event" in times:  # STOP stays latched until Recover
        page.seen.clear()
        page.send({"type": "recover"})
        page.safety(stopped=None)
    if waiting == "resume" and how != "disconnect":  # end the stopped context
        page.send({"type": "cancel"})
        _wait_context(console.manager)
    page.close()  # (again, after a disconnect): the next attempt's page takes control
    if "event" not in times or not isinstance(err, MotionStopped):
        print(f"{how}: stopped before the event ({err}); again")
        return None
    assert EXPECTED[how] in str(err), err
    return time_to_rest(err, times["event"], how)


@pytest.mark.parametrize("how", ["release", "disconnect", "stop"])
def test_a_released_deadman_a_closed_page_or_stop_stops_a_replay_within_250_ms(console, how):
    took = first_measured(lambda: _attempt(console, how), ATTEMPTS, how)
    assert took <= BOUND
