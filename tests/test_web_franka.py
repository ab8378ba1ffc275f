"""``incremp teach fr3-sim`` over the websocket: plan preview and confirm, the deadman, Stop,
Recover, the first run's rehearsal, and the console's new messages (no robot needed).

The franky-sim tests of the same console (a real FrankaRobot behind it) are in
``test_web_franka_sim.py`` (teaching end to end) and ``test_web_franka_stops.py`` (how fast a
released deadman or a closed page stops a replay).
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np
import pytest

pytest.importorskip("mujoco")

from websockets.exceptions import ConnectionClosed  # noqa: E402

from incremp.cli import main  # noqa: E402
from incremp.errors import MotionStopped, ProtocolError  # noqa: E402
from incremp.store import open_store  # noqa: E402
from incremp.web.app import create_app  # noqa: E402
from incremp.web.franka_scene import FrankaScene  # noqa: E402
from incremp.web.manager import TeachingManager  # noqa: E402
from incremp.web.protocol import parse_message  # noqa: E402
from incremp.web.server import ServerThread  # noqa: E402
from test_web import Client  # noqa: E402

pytestmark = pytest.mark.timeout(120)


class Page(Client):
    """A websocket client that holds the deadman as the page does (a beat every 20 ms)."""

    def __init__(self, server, **kwargs):
        super().__init__(server, **kwargs)
        self.lock = threading.Lock()
        self.beating = threading.Event()
        self.beats = 0

    def send(self, message) -> None:
        with self.lock:
            super().send(message)

    def hold(self) -> None:
        self.send({"type": "deadman", "down": True})
        self.beating.set()

        def beat():
            while self.beating.is_set():
                try:
                    self.send({"type": "heartbeat"})
                except ConnectionClosed:  # the page was closed
                    return
                self.beats += 1
                time.sleep(0.02)

        threading.Thread(target=beat, daemon=True).start()

    def release(self) -> None:
        self.beating.clear()
        self.send({"type": "deadman", "down": False})

    def close(self) -> None:
        self.beating.clear()
        super().close()

    def find(self, match, timeout: float = 20.0) -> dict:
        """The first message (seen already, or to come) that ``match`` accepts."""
        for m in self.seen:
            if match(m):
                return m
        return self.until(match, timeout)

    def safety(self, **fields) -> dict:
        """The first ``safety`` message (seen or to come) whose fields match."""
        return self.find(lambda m: m["type"] == "safety"
                         and all(m.get(k) == v for k, v in fields.items()))

    def error_with(self, text: str) -> dict:
        """The first error message containing ``text`` (seen or to come)."""
        return self.find(lambda m: m["type"] == "error" and text in m["message"])


@pytest.fixture
def console(tmp_path):
    """A served fr3-sim console (1 s movements, rehearsal at half speed) and its scene."""
    # the heartbeat timeout is 0.5 s, not 80 ms: this test's heartbeat thread may starve on a
    # loaded machine, and these tests are not about how fast a stop is
    # (test_web_franka_stops.py measures that)
    scene = FrankaScene(None, duration=1.0, first_speed=0.5, deadman_timeout=0.5)
    manager = TeachingManager(scene, tmp_path / "fr3.db", track_speed=0.0)
    with ServerThread(create_app(manager)) as srv:
        srv.scene, srv.manager, srv.store = scene, manager, tmp_path / "fr3.db"
        yield srv
    scene.close()


def start_of(page: Client) -> np.ndarray:
    return np.array(page.welcome["scene"]["rest"][-1])


def plan_shown(console, offset=(0.0, 0.05, 0.0)) -> tuple[Page, np.ndarray]:
    """A page holding the deadman, a target ``offset`` from the hand, its plan waiting."""
    page = Page(console)
    target = start_of(page) + np.asarray(offset)
    page.hold()
    page.safety(deadman=True)
    page.send({"type": "run", "context": target.tolist()})
    page.until_status(waiting_for="confirm")
    return page, target


def test_the_new_messages_parse_and_bad_ones_say_what_is_expected():
    assert parse_message('{"type": "deadman", "down": true}', n_context=3).down is True
    for kind in ("heartbeat", "stop", "confirm", "cancel", "recover", "move_to_start"):
        assert parse_message(f'{{"type": "{kind}"}}', n_context=3).type == kind
    with pytest.raises(ProtocolError, match='"deadman", "down": true|false'):
        parse_message('{"type": "deadman"}', n_context=3)
    with pytest.raises(ProtocolError, match="unknown message type.*move_to_start"):
        parse_message('{"type": "estop"}', n_context=3)


def test_fr3_sim_teaches_a_context_with_the_plan_confirmed_and_the_deadman_held(console):
    page = Page(console)
    info = page.welcome["scene"]
    assert info["robot"] == "fr3-sim" and info["context_names"] == ["x", "y", "z"]
    assert info["safety"]["first_speed"] == 0.5 and info["safety"]["deadman"] is False
    assert len(info["geometry"]["bodies"]) >= 7  # the FR3's links, drawn from its MJCF
    target = start_of(page) + [0.08, 0.0, 0.0]
    page.send({"type": "run", "context": target.tolist()})
    page.until_status(waiting_for="confirm")
    plan = next(m for m in page.seen if m["type"] == "plan")
    assert plan["aligned"] and plan["rehearsal"] and plan["speed"] == 0.5
    assert plan["rehearsal_duration"] == pytest.approx(2.0)
    ghost = next(m for m in page.seen if m["type"] == "context")  # the plan's ghost and path
    assert len(ghost["tau_inferred"]["poses"]) > 1 and len(ghost["tau_inferred"]["ee"]) == 101
    page.send({"type": "confirm"})  # the deadman is not held: refused, nothing moves
    assert "hold the deadman" in page.error()["message"]
    assert console.manager.status()["waiting_for"] == "confirm"

    page.hold()
    page.safety(deadman=True)
    page.send({"type": "confirm"})
    page.until_status(phase="rehearsing")
    page.until_status(phase="tracking")
    status = page.until_status(waiting_for="decision", timeout=30)
    first = status["score"]["distance"]
    page.send({"type": "drag", "target": (target + [0.05, 0, 0]).tolist(), "id": 1})
    page.send({"type": "run"})
    page.until_status(phase="replaying")
    page.until_status(waiting_for="confirm", timeout=30)  # eq. 1's new plan, shown first
    page.send({"type": "drag", "target": None, "id": 2})
    plan2 = [m for m in page.seen if m["type"] == "plan"][-1]
    assert not plan2["rehearsal"]  # the context's second run goes at full speed
    page.send({"type": "confirm"})
    status = page.until_status(waiting_for="decision", timeout=30)
    assert status["refinements"] == 1 and status["score"]["distance"] < first - 0.01
    page.send({"type": "accept"})
    update = page.until(lambda m: m["type"] == "update")
    page.close()
    assert update["n_samples"] == 1.0
    phases = {m["phase"] for m in page.seen if m["type"] == "status"}
    assert {"rehearsing", "tracking", "replaying"} <= phases
    with open_store(console.store, read_only=True) as s:
        demo = s.demonstrations("fr3-sim")[-1]
        assert demo.complete
        assert s.iterations(demo.id)[0].updated


def test_stop_latches_until_recover_and_a_stopped_context_waits_to_be_resumed_or_ended(
        console, caplog):
    caplog.set_level(logging.WARNING, logger="incremp.web.manager")
    page, target = plan_shown(console)
    page.send({"type": "stop"})  # Stop while the plan waits: nothing moved, the context waits
    status = page.until_status(waiting_for="resume")
    assert status["context"] == pytest.approx(target.tolist(), abs=1e-4)
    page.error_with("Stop was pressed while the plan waited; nothing moved")
    banner = page.safety(stopped="Stop pressed on the page (browser 1)")["banner"]
    assert banner["recover"] and "Recover" in banner["text"]
    page.send({"type": "run"})  # the stop is latched: no resume before Recover
    assert "press Recover first" in page.error_with("latched")["message"]
    page.until_status(waiting_for="resume")  # it takes commands again
    page.send({"type": "run", "context": (target + 0.01).tolist()})  # nor another context
    page.error_with("before choosing another")
    page.until_status(waiting_for="resume")
    page.seen.clear()
    page.send({"type": "recover"})
    page.safety(stopped=None, banner=None)
    page.send({"type": "cancel"})  # End context
    page.until_status(waiting_for="context")
    page.error_with("the stopped context was ended on the page")

    page.send({"type": "run", "context": target.tolist()})
    page.until_status(waiting_for="confirm")
    page.send({"type": "cancel"})  # Cancel a plan: that context ends at once
    page.until_status(waiting_for="context")
    page.error_with("the plan was cancelled on the page; nothing moved")
    page.close()
    # a stop and a cancel are expected ends: one line each, no traceback
    ends = [r for r in caplog.records if r.name == "incremp.web.manager"]
    assert [" interrupted: " in r.getMessage() for r in ends] == [True, False]
    assert "Stop was pressed" in ends[0].getMessage()
    assert "PlanCancelled: the plan was cancelled" in ends[1].getMessage()
    assert all(r.levelno == logging.WARNING and r.exc_info is None for r in ends)


def _teach_to_a_second_decision(page, target) -> dict:
    """Run, confirm, replay with a drag (eq. 1 changes tau_D), confirm: waits at iteration 1."""
    page.send({"type": "run", "context": target.tolist()})
    page.until_status(waiting_for="confirm")
    page.send({"type": "confirm"})
    page.until_status(waiting_for="decision", timeout=30)
    page.send({"type": "drag", "target": (target + [0.05, 0, 0]).tolist(), "id": 1})
    page.send({"type": "run"})
    page.until_status(waiting_for="confirm", timeout=30)
    page.send({"type": "drag", "target": None, "id": 2})
    page.send({"type": "confirm"})
    return page.until_status(waiting_for="decision", timeout=30)


@pytest.mark.parametrize("how", ["stop", "release"])
def test_a_context_stopped_mid_replay_is_resumed_after_recover_with_its_iterations(
        console, how):
    """A person stops (or lets go of the deadman) mid-replay to reposition: after Recover the
    same context goes on, same iteration count, tau_D as eq. 1 left it, nothing moving
    before the plan is shown again and confirmed with the deadman held."""
    page = Page(console)
    target = start_of(page) + [0.06, 0.0, 0.0]
    page.hold()
    page.safety(deadman=True)
    before = _teach_to_a_second_decision(page, target)
    assert before["iteration"] == 1 and before["refinements"] == 1
    kept = [m for m in page.seen if m["type"] == "iteration"][-1]  # iteration 0: eq. 1's tau_D
    page.send({"type": "run"})
    page.until(lambda m: m["type"] == "step" and m["phase"] == "replaying" and m["k"] >= 20)
    if how == "stop":
        page.send({"type": "stop"})
    else:
        page.release()
    status = page.until_status(waiting_for="resume", timeout=10)
    assert status["iteration"] == 1 and status["refinements"] == 1
    err = console.scene.robot.last_error
    assert isinstance(err, MotionStopped) and 20 <= err.step < 100
    page.seen.clear()
    if how == "stop":
        page.send({"type": "recover"})
        page.safety(stopped=None)
        page.until_status(waiting_for="resume")
        page.seen.clear()
    page.send({"type": "run"})  # Resume (the deadman may be up: nothing moves yet)
    status = page.until_status(waiting_for="confirm", timeout=30)
    assert status["iteration"] == 1 and status["context"] == before["context"]
    assert not [m for m in page.seen if m["type"] in ("step", "tracked")]  # nothing ran
    resumed = next(m for m in page.seen if m["type"] == "context")
    assert resumed["resumed"] is True
    last = next(m for m in page.seen if m["type"] == "iteration")  # the page redraws it
    assert last["index"] == 0 and last["tau_desired_next"] == kept["tau_desired_next"]
    if how == "release":
        page.send({"type": "confirm"})  # a fresh press is needed
        assert "hold the deadman" in page.error_with("hold the deadman")["message"]
        page.hold()
        page.safety(deadman=True)
    page.send({"type": "confirm"})
    tracked = page.until(lambda m: m["type"] == "tracked", timeout=30)
    assert tracked["index"] == 1  # the same iteration, tracked again: tau_D as eq. 1 left it
    assert tracked["tau_desired"] == kept["tau_desired_next"]
    _accept_one_demonstration(page, console.store, indices=[0, 1])


def _accept_one_demonstration(page, store, indices) -> None:
    """Accept: the store holds one complete demonstration with these iterations."""
    page.until_status(waiting_for="decision", timeout=30)
    page.send({"type": "accept"})
    update = page.until(lambda m: m["type"] == "update")
    page.close()
    assert update["n_samples"] == 1.0
    with open_store(store, read_only=True) as s:
        demos = s.demonstrations("fr3-sim")
        assert len(demos) == 1 and demos[0].complete  # one demonstration, not a second start
        assert [it.index for it in s.iterations(demos[0].id)] == indices
        assert s.iterations(demos[0].id)[0].updated


def test_a_resumed_context_has_only_what_is_left_of_its_iteration_budget(tmp_path):
    """max_iterations 1: stopped at iteration 1 (its one replay done), the resumed context has
    no replay left: the page is told so, and Run after the last track ends it at the limit
    (stored with iterations 0 and 1), as it would have without the stop."""
    scene = FrankaScene(None, duration=1.0, first_speed=0.5, deadman_timeout=0.5)
    manager = TeachingManager(scene, tmp_path / "fr3.db", track_speed=0.0, max_iterations=1)
    with ServerThread(create_app(manager)) as srv:
        srv.store = tmp_path / "fr3.db"
        page = Page(srv)
        target = start_of(page) + [0.06, 0.0, 0.0]
        page.hold()
        page.safety(deadman=True)
        page.send({"type": "run", "context": target.tolist()})
        status = page.until_status(waiting_for="confirm")
        assert status["iterations_left"] == 1
        page.send({"type": "confirm"})
        page.until_status(waiting_for="decision", timeout=30)
        page.send({"type": "drag", "target": (target + [0.05, 0, 0]).tolist(), "id": 1})
        page.send({"type": "run"})
        page.until_status(waiting_for="confirm", timeout=30)  # iteration 1's plan
        page.send({"type": "drag", "target": None, "id": 2})
        page.send({"type": "stop"})
        status = page.until_status(waiting_for="resume")
        assert status["iteration"] == 1 and status["iterations_left"] == 0
        page.error_with("refinement iterations are used up")
        page.send({"type": "recover"})
        page.safety(stopped=None)
        page.until_status(waiting_for="resume")
        page.send({"type": "run"})  # Resume
        page.until_status(waiting_for="confirm", timeout=30)
        page.send({"type": "confirm"})
        page.until_status(waiting_for="decision", timeout=30)
        page.seen.clear()
        page.send({"type": "run"})  # no replay left: the context ends at the limit
        update = page.until(lambda m: m["type"] == "update", timeout=30)
        assert update["stopped_by"] == "max_iterations"
        assert not [m for m in page.seen if m.get("phase") == "replaying"]
        page.close()
        with open_store(srv.store, read_only=True) as s:
            demo = s.demonstrations("fr3-sim")[-1]
            assert demo.complete and [it.index for it in s.iterations(demo.id)] == [0, 1]
    scene.close()


@pytest.mark.parametrize("how", ["release", "disconnect"])
def test_a_released_deadman_or_a_closed_page_stops_a_replay(console, how):
    page, target = plan_shown(console)
    page.send({"type": "confirm"})
    page.until_status(waiting_for="decision", timeout=30)
    page.send({"type": "run"})
    page.until(lambda m: m["type"] == "step" and m["phase"] == "replaying" and m["k"] >= 30)
    if how == "release":
        page.release()
    else:
        page.close()
    deadline = time.monotonic() + 10
    while console.manager.status()["waiting_for"] != "resume":  # the context waits
        assert time.monotonic() < deadline, "the replay did not end"
        time.sleep(0.01)
    err = console.scene.robot.last_error
    assert isinstance(err, MotionStopped), err
    assert ("released" if how == "release" else "disconnected") in str(err)
    assert 30 <= err.step < 100
    if how == "release":
        page.close()


def test_a_viewer_may_stop_but_not_hold_the_deadman(console):
    page = Page(console)
    viewer = Page(console)
    assert viewer.welcome["role"] == "viewer"
    viewer.send({"type": "deadman", "down": True})
    assert viewer.error()["read_only"] is True
    assert not console.scene.safety.deadman.held
    viewer.send({"type": "stop"})
    page.safety(stopped="Stop pressed on the page (browser 2)")
    viewer.close()
    page.close()


def test_consoles_without_a_robot_refuse_the_robot_messages(tmp_path):
    from incremp.web.scenes import make_scene

    manager = TeachingManager(make_scene("particle"), tmp_path / "p.db", track_speed=0.0)
    with ServerThread(create_app(manager)) as srv:
        page = Client(srv)
        for kind in ("stop", "recover", "confirm"):
            page.send({"type": kind})
            assert "no robot" in page.error()["message"]
        page.send({"type": "deadman", "down": True})
        assert "no robot safety panel" in page.error()["message"]
        page.close()


def test_the_cli_needs_a_robot_ip_for_franka_and_none_for_fr3_sim(tmp_path, capsys):
    code = main(["teach", "franka", "--port", "0", "--store", str(tmp_path / "s.db")])
    assert code != 0 and "--robot-ip" in capsys.readouterr().err
    code = main(["teach", "fr3-sim", "--robot-ip", "10.0.0.2", "--port", "0",
                 "--store", str(tmp_path / "s.db")])
    assert code != 0 and "drop --robot-ip" in capsys.readouterr().err


def test_a_franka_in_an_error_state_shows_in_the_banner_and_recover_clears_it(tmp_path,
                                                                              monkeypatch):
    """teach franka on the test fake of franky (tests/test_franka_fake.py): a reflex, Recover."""
    import sys

    from test_franka_fake import FakeWorld, make_fake

    world = FakeWorld()
    world.mode, world.errors = "Reflex", ["joint_position_limits_violation"]
    monkeypatch.setitem(sys.modules, "franky", make_fake(world))
    scene = FrankaScene("10.0.0.2", duration=1.0)
    manager = TeachingManager(scene, tmp_path / "f.db", track_speed=0.0)
    try:
        with ServerThread(create_app(manager)) as srv:
            page = Page(srv)
            banner = page.welcome["scene"]["safety"]["banner"] or page.find(
                lambda m: m["type"] == "safety" and m["banner"] is not None)["banner"]
            assert banner["level"] == "error" and "reflex" in banner["text"]
            assert banner["recover"]
            robot = page.find(lambda m: m["type"] == "robot")  # the measured pose, drawn idle
            assert len(robot["poses"]) == 7 * len(page.welcome["scene"]["geometry"]["bodies"])
            page.seen.clear()
            page.send({"type": "recover"})
            page.safety(banner=None)
            assert world.recoveries == 1 and world.mode == "Idle"
            page.close()
    finally:
        scene.close()


@pytest.mark.slow
def test_incremp_teach_fr3_sim_serves_the_console_behind_the_guard(tmp_path):
    """The command line as a person runs it: the address, the panel, the guard, Ctrl+C."""
    import json
    import os
    import signal
    import subprocess
    import sys

    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    env = {**os.environ, "PYTHONUNBUFFERED": "1", "MUJOCO_GL": "egl"}
    cmd = [sys.executable, "-c", "import sys; from incremp.cli import main; sys.exit(main())",
           "teach", "fr3-sim", "--port", "0", "--store", str(tmp_path / "cli.db"),
           "--duration", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline()
        assert line.startswith("incremp teach fr3-sim: http://127.0.0.1:"), line
        url, token = line.split()[3].split("/?token=")
        ws_url = url.replace("http", "ws", 1) + "/ws"
        for headers in ({}, {"X-Incremp-Token": token, "Origin": "http://attacker.example"}):
            with pytest.raises(InvalidStatus):  # no token, another site: refused at the door
                connect(ws_url, additional_headers=headers, open_timeout=10).close()
        with connect(ws_url, additional_headers={"X-Incremp-Token": token}) as ws:
            welcome = json.loads(ws.recv(timeout=20))
            assert welcome["scene"]["robot"] == "fr3-sim"
            assert welcome["scene"]["safety"]["deadman"] is False
            ws.send(json.dumps({"type": "stop"}))
            while True:
                msg = json.loads(ws.recv(timeout=20))
                if msg["type"] == "safety" and msg["stopped"]:
                    break
            assert "Stop pressed" in msg["stopped"] and msg["banner"]["recover"]
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "stopped" in out


class _Driver:
    """A robot that records what it is asked; the arm ends each track at the plan's end."""

    dt = 0.01
    position_limits = np.tile([-1.0, 1.0], (7, 1))

    def __init__(self):
        self.calls, self.q = [], np.zeros(7)

    def track(self, tau):
        self.calls.append(("track", tau.n_steps))
        self.q = tau.positions[-1].copy()
        return "tracked"

    def replay(self, commands, teacher=None):
        self.calls.append(("replay",))
        return "replayed"

    def alignment(self, start):
        return float(np.max(np.abs(self.q - start)))

    def move_to_start(self, start):
        self.calls.append(("move_to_start", float(np.max(np.abs(self.q - start)))))
        self.q = np.array(start, dtype=float)


def test_a_plan_longer_than_the_alignment_bound_goes_back_to_its_start_before_its_replay():
    from incremp.teaching.protocols import Trajectory
    from incremp.web.franka_scene import ConsoleRobot, SafetyPanel

    driver = _Driver()
    safety = SafetyPanel(first_speed=0.5)
    robot = ConsoleRobot(driver, safety, np.zeros(7), max_approach=0.3)
    q = np.linspace(0.0, 0.5, 11)[:, None] * np.eye(7)[0]  # joint 1 moves 0.5 rad
    # the teaching loop keeps tau_D inside the robot's limits: the console passes them on
    assert robot.position_limits is driver.position_limits and len(robot.joints) == 7
    try:
        robot.track(Trajectory(q, 0.01))  # no console: no confirm, no rehearsal
        robot.replay(None)
        assert driver.calls == [("track", 11), ("move_to_start", 0.5), ("replay",)]
        driver.calls.clear()
        robot.track(Trajectory(q[:3], 0.01))  # 0.1 rad: within the bound, straight on
        robot.replay(None)
        assert driver.calls == [("track", 3), ("replay",)]

        class Manager:  # confirms at once, for context [0, 0, 0]
            def __init__(self):
                self.messages, self.phases = [], []

            def active_context(self):
                return np.zeros(3)

            await_confirm = active_context

            def publish(self, message, **kw):
                self.messages.append(message)

            def announce(self, phase):
                self.phases.append(phase)

            def status(self):
                return {"phase": self.phases[-1] if self.phases else "tracking"}

        robot.manager = manager = Manager()
        driver.calls.clear()
        driver.q = np.zeros(7)
        robot.track(Trajectory(q, 0.01))  # the context's first run: a rehearsal at half speed
        assert driver.calls == [("track", 21), ("move_to_start", 0.5), ("track", 11)]
        assert manager.phases == ["rehearsing", "tracking", "moving", "tracking"]
        assert manager.messages[0]["type"] == "plan" and manager.messages[0]["rehearsal"]
        driver.calls.clear()
        driver.q = np.zeros(7)
        robot.track(Trajectory(q, 0.01))  # its second run: full speed at once
        assert driver.calls == [("track", 11)]
    finally:
        safety.close()


def test_a_robot_console_keeps_what_it_was_built_from_out_of_the_collector(tmp_path):
    """A full cyclic collection stalls every thread while it traverses the heap (30-80 ms for
    a console's ~100k objects idle, up to 1 s under load: longer than the deadman's 80 ms
    timeout, so heartbeats were read late and the watchdog stopped the robot). While a robot
    console serves, what it was built from is frozen out of the collector; closing it gives
    them back."""
    import gc

    scene = FrankaScene(None, duration=1.0)
    manager = TeachingManager(scene, tmp_path / "gc.db", track_speed=0.0)
    try:
        assert gc.get_freeze_count() > 10_000
        young = {id(o) for o in gc.get_objects()}
        for kept in (scene, scene.sim, scene.safety, manager, manager.teacher):
            assert id(kept) not in young
    finally:
        scene.close()
    assert gc.get_freeze_count() == 0
    assert any(o is scene for o in gc.get_objects())


def test_fr3_sim_keeps_the_arm_where_it_stopped_and_move_to_start_brings_it_back(tmp_path):
    """On fr3-sim the arm stays where its last motion left it (here: where the mouse pulled it
    in a replay); a plan further from it than the alignment bound is refused until Move to
    start (deadman held) glides it there, streamed to the page as the real Franka's is."""
    scene = FrankaScene(None, duration=1.0, first_speed=1.0, deadman_timeout=0.5,
                        max_approach=0.05)
    manager = TeachingManager(scene, tmp_path / "far.db", track_speed=0.0)
    try:
        with ServerThread(create_app(manager)) as srv:
            page = Page(srv)
            start = scene.robot.start
            target = start_of(page) + [0.08, 0.0, 0.0]
            page.hold()
            page.safety(deadman=True)
            page.send({"type": "run", "context": target.tolist()})
            page.until_status(waiting_for="confirm")
            assert page.find(lambda m: m["type"] == "plan")["aligned"]
            page.send({"type": "confirm"})
            page.until_status(waiting_for="decision", timeout=30)
            page.send({"type": "drag", "target": (target + [0.1, 0, 0]).tolist(), "id": 1})
            page.send({"type": "run"})  # the replay: the mouse pulls the hand away
            page.until_status(waiting_for="confirm", timeout=30)  # eq. 1's plan
            page.send({"type": "drag", "target": None, "id": 2})
            away = scene.robot.driver.alignment(start)
            assert away > 0.05  # the arm stays where the replay left it
            plan = [m for m in page.seen if m["type"] == "plan"][-1]  # eq. 1's plan
            assert not plan["aligned"] and plan["start_distance"] == pytest.approx(away, abs=0.02)
            page.seen.clear()
            robot = page.until(lambda m: m["type"] == "robot", timeout=10)  # drawn there
            np.testing.assert_allclose(robot["ee"], scene.sim.forward_kinematics(
                scene.robot.driver.q), atol=1e-3)
            page.send({"type": "confirm"})
            page.error_with("press Move to start")
            page.until_status(waiting_for="confirm")
            page.seen.clear()
            page.send({"type": "move_to_start"})
            page.until_status(phase="moving")
            plan = page.until(lambda m: m["type"] == "plan", timeout=30)
            assert plan["aligned"] and plan["start_distance"] < 1e-3
            moving = [m for m in page.seen if m["type"] == "step" and m["phase"] == "moving"]
            assert len(moving) > 5  # the page saw the arm glide back
            dist = [float(np.linalg.norm(np.array(m["ee"]) - robot["ee"])) for m in moving]
            assert dist[-1] > dist[0]  # away from where it was
            page.send({"type": "confirm"})
            page.until_status(waiting_for="decision", timeout=30)
            page.close()
    finally:
        scene.close()
