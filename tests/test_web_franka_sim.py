"""``incremp teach franka`` end to end on franky-sim: the console teaches one context.

A real :class:`~incremp.robots.franka.FrankaRobot` behind the console's websocket, connected to
franky-sim on loopback (stepping at half wall-clock speed, as in ``test_franka_sim.py``, so that
the non-real-time client answers every 1 ms cycle on a loaded CI machine). The page's part is
played by a websocket client that holds the deadman with a 20 ms heartbeat, confirms each plan,
and presses Run and Accept; the person's push during the replay is scripted (an upward force at
the hand that ramps like a hand's, applied by the adapter through the Jacobian), because
franky-sim takes no external force.
"""

from __future__ import annotations

import gc

import numpy as np
import pytest

from franka_sim_helpers import require_franky_sim  # skips without franky-control, franky-sim

franky = require_franky_sim()
pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

from franka_sim_helpers import HALF_SPEED, SETTLE_STIFFNESS, Once, sim_limits, simulator  # noqa: E402
from incremp.store import open_store  # noqa: E402
from incremp.web.app import create_app  # noqa: E402
from incremp.web.franka_scene import FrankaScene  # noqa: E402
from incremp.web.manager import TeachingManager  # noqa: E402
from incremp.web.server import ServerThread  # noqa: E402
from test_web_franka import Page  # noqa: E402

FORCE = 5.0  # N, upward, at the hand


class UpwardPush:
    """Pushes the hand up by FORCE N during the first replay (0.2-0.6 s), ramped like a hand."""

    def __init__(self):
        self.start = Once(0)

    def watch(self, context, tau_desired, tracked):
        pass

    def satisfied(self, context, execution):
        return False

    def disturbance(self, observation):
        self.start(observation)  # counts the replays (a first cycle may be skipped)
        k, (a, b) = observation.step, (200, 600)
        if self.start.motions != 1 or not a <= k < b:
            return np.zeros(3)
        ramp = min(1.0, (k - a) / 100, (b - 1 - k) / 100)
        return np.array([0.0, 0.0, FORCE * 0.5 * (1 - np.cos(np.pi * ramp))])


@pytest.fixture(scope="module")
def sim():
    with simulator(HALF_SPEED) as s:  # it and this process at a raised priority
        yield s


@pytest.fixture(autouse=True)
def one_client_at_a_time():
    """franky-sim serves one client at a time: the previous test's franky.Robot (garbage once
    its test returned) is collected, which closes its connection, before this test connects."""
    gc.collect()
    yield
    gc.collect()


def test_the_console_teaches_one_context_on_the_simulated_fr3_with_a_scripted_push(sim, tmp_path):
    scene = FrankaScene(
        sim.host, duration=1.0, first_speed=0.5, limits=sim_limits(), push=UpwardPush(),
        push_threshold=None,  # franky-sim estimates no external force
        deadman_timeout=0.5,  # what is tested here is teaching; the 250 ms stops are elsewhere
        robot_options={"settle_stiffness": SETTLE_STIFFNESS, "settle_time": 0.2},
    )
    store = tmp_path / "franka.db"
    manager = TeachingManager(scene, store, track_speed=0.0)
    try:
        with ServerThread(create_app(manager)) as srv:
            page = Page(srv)
            info = page.welcome["scene"]
            assert info["robot"] == "franka" and info["safety"]["real"] is True
            start = np.array(info["rest"][-1])  # where the arm is (measured), not a preset
            target = start + [0.0, 0.0, 0.05]  # 5 cm above the hand
            page.hold()
            page.send({"type": "run", "context": target.tolist()})
            page.until_status(waiting_for="confirm")
            plan = page.find(lambda m: m["type"] == "plan")
            assert plan["aligned"] and plan["start_distance"] < 0.01 and plan["rehearsal"]
            page.send({"type": "confirm"})
            page.until_status(phase="rehearsing")
            first = page.until_status(waiting_for="decision", timeout=90)["score"]["distance"]
            page.send({"type": "run"})  # the replay: the scripted person pushes the hand up
            page.until_status(waiting_for="confirm", timeout=90)
            page.send({"type": "confirm"})
            status = page.until_status(waiting_for="decision", timeout=90)
            page.send({"type": "accept"})
            update = page.until(lambda m: m["type"] == "update", timeout=30)
            page.close()
    finally:
        scene.close()
    print(f"closest approach: {100 * first:.1f} cm before the push, "
          f"{100 * status['score']['distance']:.1f} cm after")
    assert first == pytest.approx(0.05, abs=0.01)  # the untaught model holds the start
    assert status["refinements"] == 1 and status["score"]["distance"] < first - 0.01
    assert update["n_samples"] == 1.0

    steps = [m for m in page.seen if m["type"] == "step"]
    phases = {m["phase"] for m in steps}
    assert {"approach", "tracking", "replaying"} <= phases, phases
    replay = [m for m in steps if m["phase"] == "replaying"]
    assert len(replay) > 20  # streamed while it ran (100 per second; droppable)
    # the force arrow: the push, as the robot applied it, in the frames of the push
    pushed = [m for m in replay if 0.3 <= m["t"] <= 0.5]
    assert pushed and max(m["force"][2] for m in pushed) > 0.8 * FORCE
    assert max(np.linalg.norm(m["force"]) for m in replay if m["t"] < 0.15) < 0.5
    # the 3D view is drawn from the measured joints: the FR3 model's hand at the streamed q
    # is where franky-sim reports its end effector (O_T_EE)
    for m in replay[:: max(1, len(replay) // 10)]:
        np.testing.assert_allclose(scene.ee_path(np.array(m["q"]))[0], m["ee"], atol=2e-3)
    rise = max(m["ee"][2] for m in replay) - replay[0]["ee"][2]
    assert rise > 0.01  # the arm was pushed up while it replayed

    with open_store(store, read_only=True) as s:
        demo = s.demonstrations("franka")[-1]
        it = s.iterations(demo.id)[0]
    assert demo.complete and it.updated
    tracked, replayed = it.extras["tracked"]["ee"], it.extras["replayed"]["ee"]
    assert np.max(replayed[:, 2] - tracked[:, 2]) > 0.01


def test_a_far_start_is_refused_with_move_to_start_offered_and_then_reached(sim, tmp_path):
    """The alignment bound through the console: the plan box says how far, Move to start goes."""
    scene = FrankaScene(
        sim.host, duration=1.0, first_speed=1.0, limits=sim_limits(), push_threshold=None,
        max_approach=0.3, deadman_timeout=0.5,
        robot_options={"settle_stiffness": SETTLE_STIFFNESS, "settle_time": 0.2},
    )
    franka = scene.robot.driver.robot
    manager = TeachingManager(scene, tmp_path / "far.db", track_speed=0.0)
    try:
        with ServerThread(create_app(manager)) as srv:
            page = Page(srv)
            page.hold()
            page.safety(deadman=True)
            start = scene.robot.start
            franka.move_to_start(start + 0.4 * np.eye(7)[0])  # someone left the arm there
            target = np.array(page.welcome["scene"]["rest"][-1]) + [0.0, 0.0, 0.03]
            page.send({"type": "run", "context": target.tolist()})
            page.until_status(waiting_for="confirm")
            plan = page.find(lambda m: m["type"] == "plan")
            assert not plan["aligned"] and plan["start_distance"] == pytest.approx(0.4, abs=0.02)
            page.send({"type": "confirm"})
            assert "press Move to start" in page.error_with("from the plan's start")["message"]
            page.until_status(waiting_for="confirm")
            assert franka.alignment(start) == pytest.approx(0.4, abs=0.02)  # nothing moved
            page.seen.clear()
            page.send({"type": "move_to_start"})
            page.until_status(phase="moving")
            plan = page.until(lambda m: m["type"] == "plan", timeout=90)
            assert plan["aligned"] and plan["start_distance"] < 0.01
            moving = [m for m in page.seen if m["type"] == "step" and m["phase"] == "moving"]
            assert moving  # the page saw the arm go there
            page.send({"type": "confirm"})
            page.until_status(waiting_for="decision", timeout=90)
            page.close()
    finally:
        scene.close()
