"""The teaching web app without a browser: protocol, teacher, session manager, server, CLI.

The particle here is shortened to 1 s (x runs 0..4 at v_x = 4, so both via points are on the
path) to keep real-time replays short; the dynamics and the teacher are the experiment's.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import httpx
import numpy as np
import pytest
from starlette.testclient import TestClient
from starlette.websockets import WebSocketDisconnect
from websockets.sync.client import connect

from incremp.errors import StoreError
from incremp.robots.particle import ParticleParams
from incremp.store import open_store
from incremp.store.models import state_difference, state_of
from incremp.teaching.protocols import Observation, Trajectory
from incremp.web.app import create_app
from incremp.web.manager import TeachingManager
from incremp.web.protocol import MAX_MESSAGE_CHARS, ProtocolError, parse_message
from incremp.web.scenes import ParticleScene, make_scene
from incremp.web.server import ServerThread
from incremp.web.teacher import BrowserTeacher, DragSpring, InputState, KeyAcceleration, Stopped

pytestmark = pytest.mark.timeout(120)

SHORT = ParticleParams(duration=1.0, vx=4.0)  # 101 steps, 1 s of real time per replay
CONTEXT = [3.0, -2.0]


def short_scene() -> ParticleScene:
    return ParticleScene(SHORT)


def make_manager(store, **kwargs) -> TeachingManager:
    kwargs.setdefault("track_speed", 0.0)
    return TeachingManager(short_scene(), store, **kwargs)


def local_app(manager, **kwargs):
    """The app as starlette's TestClient reaches it (Host ``testserver``), and its token header."""
    app = create_app(manager, hosts=("testserver",), **kwargs)
    return app, {"X-Incremp-Token": app.state.token}


def local_client(manager, **kwargs) -> TestClient:
    app, headers = local_app(manager, **kwargs)
    return TestClient(app, headers=headers)


class Client:
    """A websocket client (with the server's token) that reads messages until one matches."""

    def __init__(self, server, **kwargs):
        url = server.url.replace("http", "ws", 1) + "ws"
        kwargs.setdefault("additional_headers", server.headers)
        self._cm = connect(url, **kwargs)
        self.ws = self._cm.__enter__()
        self.welcome = self.recv()
        assert self.welcome["type"] == "welcome"
        self.seen: list[dict] = []

    def recv(self, timeout: float = 20.0) -> dict:
        return json.loads(self.ws.recv(timeout=timeout))

    def send(self, message) -> None:
        self.ws.send(message if isinstance(message, str) else json.dumps(message))

    def until(self, predicate, timeout: float = 20.0) -> dict:
        end = time.monotonic() + timeout
        while True:
            msg = self.recv(timeout=max(0.01, end - time.monotonic()))
            self.seen.append(msg)
            if predicate(msg):
                return msg

    def until_status(self, timeout: float = 20.0, **fields) -> dict:
        return self.until(
            lambda m: m["type"] == "status" and all(m.get(k) == v for k, v in fields.items()),
            timeout,
        )

    def error(self, timeout: float = 10.0) -> dict:
        return self.until(lambda m: m["type"] == "error", timeout)

    def close(self) -> None:
        self._cm.__exit__(None, None, None)


@pytest.fixture
def store_path(tmp_path):
    return tmp_path / "skills.db"


@pytest.fixture
def server(store_path):
    manager = make_manager(store_path)
    with ServerThread(create_app(manager)) as srv:
        srv.manager = manager
        yield srv


def wait_for(predicate, timeout: float = 20.0, what: str = "condition"):
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


def teach_one_push(client: Client, context=CONTEXT, hold: float | None = None) -> None:
    """Start ``context``, then one replay with ArrowUp held (all of it, or ``hold`` seconds)."""
    client.send({"type": "run", "context": list(context)})
    client.until_status(waiting_for="decision")
    client.send({"type": "key", "key": "ArrowUp", "down": True, "id": 1})
    client.send({"type": "run"})
    if hold is not None:
        client.until(lambda m: m["type"] == "step" and m["phase"] == "replaying")
        time.sleep(hold)
        client.send({"type": "key", "key": "ArrowUp", "down": False, "id": 2})
    client.until_status(waiting_for="decision")
    if hold is None:
        client.send({"type": "key", "key": "ArrowUp", "down": False, "id": 2})


# -- protocol ------------------------------------------------------------------------------


def test_parse_valid_messages():
    m = parse_message('{"type": "key", "key": "ArrowUp", "down": true, "id": 7}', n_context=2)
    assert (m.type, m.key, m.down, m.id) == ("key", "ArrowUp", True, 7)
    m = parse_message('{"type": "run", "context": [1, -2.5]}', n_context=2)
    np.testing.assert_array_equal(m.context, [1.0, -2.5])
    assert parse_message('{"type": "run"}', n_context=2).context is None
    m = parse_message('{"type": "drag", "target": [0.1, 0.2, 0.3]}', n_context=2)
    np.testing.assert_array_equal(m.target, [0.1, 0.2, 0.3])
    assert parse_message('{"type": "drag", "target": null}', n_context=2).target is None
    assert parse_message(b'{"type": "ping", "t": 12.5}', n_context=2).t == 12.5


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("not json", "not JSON"),
        ("[1, 2]", "Expected `object`, got `array`"),
        ('{"type": "dance"}', "unknown message type"),
        ('{"key": "ArrowUp"}', "unknown message type"),
        ('{"type": "key", "key": "Space", "down": true}', "unknown key"),
        ('{"type": "key", "key": "ArrowUp", "down": 1}',
         r"Expected `bool`, got `int` - at `\$.down`"),
        ('{"type": "key", "key": "ArrowUp", "down": true, "id": -1}', "'id'"),
        ('{"type": "run", "context": [1]}', "2 numbers"),
        ('{"type": "run", "context": "1, 2"}', r"got `str` - at `\$.context`"),
        ('{"type": "run", "context": [1, "a"]}', r"got `str` - at `\$.context\[1\]`"),
        ('{"type": "run", "context": [1, true]}', r"got `bool` - at `\$.context\[1\]`"),
        ('{"type": "run", "context": [1, NaN]}', "not JSON"),
        ('{"type": "run", "context": [1, 1e999]}', "out of range"),
        ('{"type": "preview"}', "missing required field `context`"),
        ('{"type": "drag"}', "missing required field `target`"),
        ('{"type": "drag", "target": [1, 2]}', "3 numbers"),
        (b"\xff\xfe", "UTF-8"),
        ('{"type": "run", "pad": "' + "x" * MAX_MESSAGE_CHARS + '"}', "longer than"),
        ('{"type": "accept", "extra": 1}',
         r"unknown field `extra`; expected \{\"type\": \"accept\"\}"),
        ('{"type": "ping", "t": "now"}', r"expected \{\"type\": \"ping\", \"t\": number\}"),
    ],
)
def test_malformed_messages_say_what_is_wrong(text, expected):
    with pytest.raises(ProtocolError, match=expected):
        parse_message(text, n_context=2)


# -- input laws and the browser teacher ----------------------------------------------------------


def obs(step=0, point=(0.0, 0.0), velocity=(0.0, 0.0)) -> Observation:
    p, v = np.asarray(point, float), np.asarray(velocity, float)
    return Observation(step * 0.01, step, p, v, p, v)


def test_keys_give_the_papers_acceleration():
    law = KeyAcceleration(20.0)
    assert law(InputState(frozenset({"ArrowUp"})), obs())[0] == 20.0
    assert law(InputState(frozenset({"ArrowDown"})), obs())[0] == -20.0
    assert law(InputState(frozenset({"ArrowUp", "ArrowDown"})), obs())[0] == 0.0
    assert law(InputState(), obs())[0] == 0.0


def test_drag_spring_pulls_toward_the_target_and_is_limited():
    law = DragSpring(stiffness=100.0, damping=10.0, max_force=5.0)
    here = obs(point=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0))
    near = law(InputState(target=np.array([0.0, 0.0, 0.01])), here)
    np.testing.assert_allclose(near, [0, 0, 1.0])
    far = law(InputState(target=np.array([1.0, 0.0, 0.0])), here)
    np.testing.assert_allclose(far, [5.0, 0, 0])  # clipped to max_force, direction kept
    moving = obs(point=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.1))
    np.testing.assert_allclose(law(InputState(target=np.zeros(3)), moving), [0, 0, -1.0])
    np.testing.assert_array_equal(law(InputState(), here), np.zeros(3))  # nothing held


class FakeClock:
    def __init__(self):
        self.now = 100.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.now += s


def test_browser_teacher_paces_steps_to_wall_clock_and_measures_input_latency():
    clock = FakeClock()
    steps = []
    teacher = BrowserTeacher(KeyAcceleration(20.0), 0.01, decide=lambda: True, clock=clock,
                             sleep=clock.sleep, on_step=lambda o, d: steps.append((o.step, d[0])))
    assert teacher.disturbance(obs(0))[0] == 0.0
    clock.now += 0.003  # the simulation took 3 ms
    teacher.set_key("ArrowUp", True, input_id=1)
    clock.now += 0.001
    assert teacher.disturbance(obs(1))[0] == 20.0
    np.testing.assert_allclose(clock.slept, [0.006])  # slept until start + 1 * dt
    clock.now += 0.05  # the simulation fell 4 steps behind: no sleep, catch up
    teacher.disturbance(obs(2))
    assert len(clock.slept) == 1
    timing = teacher.finish_run()
    np.testing.assert_allclose(timing.input_latency, [0.007])  # arrived at 100.003, applied 100.010
    np.testing.assert_allclose(timing.lateness, [0.0, 0.0, 0.04], atol=1e-12)
    assert steps == [(0, 0.0), (1, 20.0), (2, 20.0)]
    assert teacher.applied_id == 1
    s = timing.summary()
    assert s["steps"] == 3 and s["target_rate_hz"] == 100.0


def test_browser_teacher_release_and_stop():
    teacher = BrowserTeacher(KeyAcceleration(), 0.01, decide=lambda: False)
    teacher.set_key("ArrowDown", True, 3)
    teacher.set_target([1.0, 2.0, 3.0], 4)
    teacher.release()
    state = teacher.input_state()
    assert state.keys == frozenset() and state.target is None
    assert teacher.satisfied(None, None) is False
    stop = threading.Event()
    stop.set()
    stopped = BrowserTeacher(KeyAcceleration(), 0.01, decide=lambda: True, stop=stop)
    with pytest.raises(Stopped):
        stopped.disturbance(obs(0))


def test_scenes_by_name():
    assert make_scene("particle").name == "particle"
    with pytest.raises(KeyError, match="valid choices: arm, particle"):
        make_scene("submarine")


# -- the app through starlette's TestClient --------------------------------------------------


def test_status_page_and_static_files(store_path):
    with local_client(make_manager(store_path)) as client:
        status = client.get("/api/status").json()
        assert status["skill"] == "particle"
        assert status["n_samples"] == 0
        assert status["iteration"] == 0
        assert status["phase"] == "idle"
        assert status["waiting_for"] == "context"
        page = client.get("/")
        assert page.status_code == 200
        for testid in ("run", "accept", "undo", "context", "status"):
            assert f'data-testid="{testid}"' in page.text
        assert "http" not in page.text.replace("http-equiv", "")  # no CDN, no external URL
        for name in ("app.js", "particle.js", "style.css"):
            assert client.get(f"/static/{name}").status_code == 200
        state = client.get("/api/state").json()
        assert state["status"]["skill"] == "particle"
        assert len(state["prior"]["mean"]) == SHORT.n_steps


def test_malformed_messages_get_an_error_and_the_connection_stays(store_path):
    with local_client(make_manager(store_path)) as client, client.websocket_connect("/ws") as ws:
        welcome = ws.receive_json()
        assert welcome["type"] == "welcome" and welcome["role"] == "controller"
        for bad in ("{", '{"type": "key", "key": "Enter", "down": true}', '{"type": 3}',
                    '{"type": "run", "context": [1, 2, 3]}'):
            ws.send_text(bad)
            reply = ws.receive_json()
            while reply["type"] == "status":
                reply = ws.receive_json()
            assert reply["type"] == "error"
            assert reply["message"].startswith("malformed message:")
        ws.send_bytes(b"\x00\x01")
        assert ws.receive_json()["type"] == "error"
        ws.send_text('{"type": "ping", "t": 5}')
        assert ws.receive_json() == {"type": "pong", "t": 5.0}
        ws.send_text('{"type": "accept"}')  # valid but nothing to accept
        reply = ws.receive_json()
        while reply["type"] == "status":
            reply = ws.receive_json()
        assert reply["type"] == "error" and "nothing to accept" in reply["message"]


def test_second_browser_is_read_only_until_the_first_leaves(store_path):
    with local_client(make_manager(store_path)) as client:
        with client.websocket_connect("/ws") as first:
            assert first.receive_json()["role"] == "controller"
            with client.websocket_connect("/ws") as second:
                welcome = second.receive_json()
                assert welcome["role"] == "viewer"
                assert welcome["state"]["status"]["skill"] == "particle"  # it sees the session
                for msg in ({"type": "run", "context": CONTEXT}, {"type": "undo"},
                            {"type": "key", "key": "ArrowUp", "down": True}):
                    second.send_json(msg)
                    reply = second.receive_json()
                    assert reply["type"] == "error" and reply["read_only"] is True
                    assert "read-only" in reply["message"]
                second.send_json({"type": "preview", "context": CONTEXT})  # looking is allowed
                preview = second.receive_json()
                assert preview["type"] == "preview" and preview["novelty"] > 0
                first.close()
                assert second.receive_json() == {"type": "role", "role": "controller"}
        assert client.get("/api/status").json()["phase"] == "idle"


def test_websocket_from_another_site_is_refused(store_path):
    with local_client(make_manager(store_path)) as client:
        with pytest.raises(WebSocketDisconnect) as err:
            with client.websocket_connect("/ws", headers={"origin": "http://evil.example"}) as ws:
                ws.receive_json()
        assert err.value.code == 1008
        with client.websocket_connect("/ws", headers={"origin": "http://testserver"}) as ws:
            assert ws.receive_json()["type"] == "welcome"


def test_random_contexts_come_from_the_seeded_generator(store_path):
    manager = make_manager(store_path, seed=3)
    with local_client(manager) as client, client.websocket_connect("/ws") as ws:
        ws.receive_json()
        ws.send_json({"type": "random"})
        msg = ws.receive_json()
    expected = np.random.default_rng(3).uniform(-10, 10, size=2)
    np.testing.assert_allclose(msg["context"], expected, atol=1e-4)
    assert msg["random"] is True and len(msg["posterior"]["std"]) == SHORT.n_steps


# -- teaching through the real server (uvicorn), in real time ----------------------------------


def iterations_of_last_demo(store_path):
    with open_store(store_path, read_only=True) as store:
        demo = store.demonstrations("particle")[-1]
        return demo, store.iterations(demo.id)


def test_holding_arrow_up_lifts_tau_hr_above_tau_r_and_is_recorded(server, store_path):
    client = Client(server)
    teach_one_push(client, hold=0.3)
    demo, its = iterations_of_last_demo(store_path)
    assert not demo.complete and len(its) == 1
    it = its[0]
    lift = it.tau_human[:, 1] - it.tau_robot[:, 1]
    assert np.all(lift[1:] > 0), "a held ArrowUp must lift the particle from the first step on"
    assert lift[-1] > 1.0
    d = it.disturbance[:, 0]
    assert set(np.unique(d)) <= {0.0, 20.0} and d[0] == 20.0 and d[-1] == 0.0  # held, released
    assert it.updated
    np.testing.assert_allclose(it.tau_desired_next, it.tau_desired + it.tau_human - it.tau_robot)
    status = server.manager.status()
    assert status["iteration"] == 1 and status["refinements"] == 1
    timing = server.manager.timing()
    assert timing["steps"] == SHORT.n_steps and timing["achieved_rate_hz"] > 0
    client.close()


def test_accept_adds_a_snapshot_and_undo_takes_it_back(server, store_path):
    with open_store(store_path, read_only=True) as store:
        prior_state = store.state(store.head("particle").id)
    client = Client(server)
    teach_one_push(client)
    client.send({"type": "accept"})
    update = client.until(lambda m: m["type"] == "update")
    assert update["n_samples"] == 1
    status = client.until_status(waiting_for="context")
    assert status["n_samples"] == 1 and status["can_undo"] and status["n_demonstrations"] == 1
    with open_store(store_path, read_only=True) as store:
        snaps = store.snapshots("particle")
        assert [s.kind for s in snaps] == ["prior", "update"]
        assert store.verify("particle") == 0.0
        demo = store.demonstrations("particle")[-1]
        assert demo.complete
        np.testing.assert_allclose(demo.tau_final, store.iterations(demo.id)[-1].tau_desired_next)
        taught = store.model("particle")
    # the taught context is now predicted near its final tau_D
    assert server.manager.model.n_samples_ == 1
    assert state_difference(state_of(server.manager.model), state_of(taught)) == 0.0

    client.send({"type": "undo"})
    undo = client.until(lambda m: m["type"] == "undo")
    assert undo["n_samples"] == 0 and undo["demonstration"] == demo.id
    client.until_status(waiting_for="context", n_samples=0.0)
    with open_store(store_path, read_only=True) as store:
        assert [s.kind for s in store.snapshots("particle")] == ["prior", "update", "undo"]
        head_state = store.state(store.head("particle").id)
    assert state_difference(head_state, prior_state) < 1e-12
    assert state_difference(state_of(server.manager.model), prior_state) < 1e-12
    client.send({"type": "undo"})  # nothing left
    assert "nothing to undo" in client.error()["message"]
    client.close()


def test_discard_teaches_the_context_again_from_the_models_guess(server, store_path):
    client = Client(server)
    client.send({"type": "discard"})  # between contexts: nothing to discard
    assert "nothing to discard" in client.error()["message"]
    client.until_status(waiting_for="context")

    def context_message(m):
        return m["type"] == "context"

    client.send({"type": "run", "context": CONTEXT})
    first = client.until(context_message)
    client.until_status(waiting_for="decision")
    client.send({"type": "key", "key": "ArrowUp", "down": True, "id": 1})
    client.send({"type": "run"})  # a push moves tau_D (eq. 1)
    iteration = client.until(lambda m: m["type"] == "iteration")
    client.until_status(waiting_for="decision")
    client.send({"type": "key", "key": "ArrowUp", "down": False, "id": 2})
    moved = np.asarray(iteration["tau_desired_next"]["path"])
    guess = np.asarray(first["tau_inferred"]["path"])
    assert np.abs(moved - guess).max() > 0.05  # the push changed tau_D
    client.send({"type": "discard"})
    assert client.until(lambda m: m["type"] in ("discarded", "update"))["type"] == "discarded"
    again = client.until(context_message)
    np.testing.assert_allclose(again["context"], CONTEXT)
    np.testing.assert_allclose(np.asarray(again["tau_inferred"]["path"]), guess)  # the guess
    status = client.until_status(waiting_for="decision")
    assert status["n_samples"] == 0 and status["iteration"] == 0
    assert server.manager.model.n_samples_ == 0
    with open_store(store_path, read_only=True) as store:
        assert [s.kind for s in store.snapshots("particle")] == ["prior"]  # nothing committed
        demos = store.demonstrations("particle")
        assert [d.state for d in demos] == ["discarded", "incomplete"]  # marked, not resumed
    client.send({"type": "accept"})  # the restarted context is taught as any other
    assert client.until(lambda m: m["type"] == "update")["n_samples"] == 1
    client.close()
    with open_store(store_path, read_only=True) as store:  # every iteration's eq. 21 MSE
        scores = store.scores("particle")
        assert [d.state for d in store.demonstrations("particle")] == ["discarded", "complete"]
        assert len(scores[demos[0].id]) == 1 and len(scores[demos[1].id]) == 1
        for its in scores.values():
            assert its[0].score.name == "mse" and its[0].score.value > 0


def test_commands_while_the_robot_moves_are_refused(server):
    client = Client(server)
    client.send({"type": "run", "context": CONTEXT})
    client.until_status(waiting_for="decision")
    client.send({"type": "run"})
    client.until(lambda m: m["type"] == "step" and m["phase"] == "replaying")
    client.send({"type": "run"})
    client.send({"type": "accept"})
    errors = [client.error()["message"], client.error()["message"]]
    assert all(e.startswith("busy: the robot is replaying") for e in errors)
    client.until_status(waiting_for="decision")
    client.send({"type": "run", "context": [1.0, 1.0]})  # another context while one is taught
    assert "accept" in client.error()["message"]
    client.close()


def test_a_context_outside_the_bounds_is_refused_and_the_thread_lives_on(server):
    """Issue 15: [1.7e308, 1.7e308] overflowed the prediction and ended the teaching thread."""
    client = Client(server)
    client.send({"type": "run", "context": [1.7e308, 1.7e308]})
    message = client.error()["message"]
    assert "outside the task's bounds" in message and "y1 in [-10, 10]" in message
    client.until_status(waiting_for="context")  # a command sent before is refused as busy
    assert server.manager.running
    client.send({"type": "run", "context": CONTEXT})  # the thread still takes a context
    client.until_status(waiting_for="decision")
    client.close()


class FailingScene(ParticleScene):
    """Drawing the posterior of context [1, 1] raises (as an overflowing prediction did)."""

    def bands(self, model, context):
        if context is not None and np.allclose(context, [1.0, 1.0]):
            raise FloatingPointError("overflow encountered in predict")
        return super().bands(model, context)


def test_anything_raised_while_teaching_ends_only_that_context(store_path):
    manager = TeachingManager(FailingScene(SHORT), store_path, track_speed=0.0)
    with ServerThread(create_app(manager)) as srv:
        client = Client(srv)
        client.send({"type": "run", "context": [1.0, 1.0]})
        message = client.error()["message"]
        assert "teaching this context stopped: FloatingPointError" in message
        client.until_status(waiting_for="context")
        assert manager.running and manager.model.n_samples_ == 0
        client.send({"type": "run", "context": CONTEXT})
        client.until_status(waiting_for="decision")
        client.send({"type": "accept"})
        assert client.until(lambda m: m["type"] == "update")["n_samples"] == 1
        client.close()


class FailsOnceTaught(ParticleScene):
    """While ``failing``, drawing any band of a model that holds a demonstration raises."""

    failing = True

    def bands(self, model, context):
        if self.failing and model.n_samples_ >= 1:
            raise FloatingPointError("overflow encountered in predict")
        return super().bands(model, context)


def test_a_failure_after_the_commit_or_an_undo_does_not_end_the_teaching_thread(store_path):
    """Drawing the update (or the undo) runs after the store committed: it may fail, the thread
    must live on, and what was committed stays committed."""
    scene = FailsOnceTaught(SHORT)
    manager = TeachingManager(scene, store_path, track_speed=0.0)
    with ServerThread(create_app(manager)) as srv:
        client = Client(srv)
        client.send({"type": "run", "context": CONTEXT})
        client.until_status(waiting_for="decision")
        client.send({"type": "accept"})
        message = client.error()["message"]
        assert "FloatingPointError" in message and "taught and stored" in message
        client.until_status(waiting_for="context")
        assert manager.running and manager.model.n_samples_ == 1
        with open_store(store_path) as store:
            assert store.model(manager.recorder.name).n_samples_ == 1  # committed
        scene.failing = False
        client.send({"type": "run", "context": [1.0, 1.0]})  # the thread takes the next one
        client.until_status(waiting_for="decision")
        client.send({"type": "accept"})
        assert client.until(lambda m: m["type"] == "update")["n_samples"] == 2
        client.until_status(waiting_for="context")
        scene.failing = True
        client.send({"type": "undo"})
        message = client.error()["message"]
        assert "FloatingPointError" in message and "undo is stored" in message
        client.until_status(waiting_for="context")
        assert manager.running and manager.model.n_samples_ == 1  # the model follows the store
        with open_store(store_path) as store:
            assert store.model(manager.recorder.name).n_samples_ == 1
        client.close()


def test_a_mixture_skill_is_taught_in_the_console_like_a_single_gaussian(store_path):
    """The obstacle experiment's mixtures are particle skills; the console draws p(tau) of any
    ContextualModel (a mixture has no mean_/cov_ of one Gaussian: the page used to fail)."""
    from incremp import suite

    robot = short_scene().robot
    zero = np.column_stack([robot.x(), np.zeros(robot.n_steps)])
    model = suite.make_model("obstacle", Trajectory(zero, robot.dt), kind="mixture")
    with open_store(store_path) as store:
        store.create_skill("mix", model, robot="particle")
    manager = make_manager(store_path, skill="mix")
    with ServerThread(create_app(manager)) as srv:
        client = Client(srv)
        client.send({"type": "run", "context": CONTEXT})
        client.until_status(waiting_for="decision")
        client.send({"type": "accept"})
        update = client.until(lambda m: m["type"] == "update")
        n_steps = short_scene().robot.n_steps
        assert update["n_samples"] == 1 and len(update["prior"]["mean"]) == n_steps
        client.close()
    assert type(manager.model).__name__ == "ContextualMixture"


def test_the_app_reads_model_and_head_in_one_transaction(store_path, monkeypatch):
    """The model is paired with the head it was read with (no separate store.model/head reads)."""
    from incremp.store.skills import SkillStore

    calls = []
    for name in ("model", "head"):
        original = getattr(SkillStore, name)

        def spy(self, *args, _name=name, _original=original, **kwargs):
            calls.append(_name)
            return _original(self, *args, **kwargs)

        monkeypatch.setattr(SkillStore, name, spy)
    manager = make_manager(store_path)
    with ServerThread(create_app(manager)) as srv:  # a new skill
        client = Client(srv)
        teach_one_push(client)
        client.send({"type": "accept"})
        client.until(lambda m: m["type"] == "update")
        client.until_status(waiting_for="context")  # a command sent before is refused as busy
        client.send({"type": "undo"})
        client.until(lambda m: m["type"] == "undo")
        client.close()
    again = make_manager(store_path)
    with ServerThread(create_app(again)):  # continue the skill
        pass
    assert "model" not in calls


def test_a_browser_leaving_mid_replay_loses_nothing_and_the_next_one_continues(server, store_path):
    first = Client(server)
    first.send({"type": "run", "context": CONTEXT})
    first.until_status(waiting_for="decision")
    first.send({"type": "key", "key": "ArrowUp", "down": True, "id": 1})
    first.send({"type": "run"})
    first.until(lambda m: m["type"] == "step" and m["k"] >= 20)
    first.close()  # gone mid-replay, key still held
    manager = server.manager
    wait_for(lambda: manager.status()["waiting_for"] == "decision", what="the replay to end")
    demo, its = iterations_of_last_demo(store_path)
    assert len(its) == 1, "the interrupted iteration is recorded"
    d = its[0].disturbance[:, 0]
    assert d[0] == 20.0 and d[-1] == 0.0, "the held key is released when the browser leaves"

    second = Client(server)
    assert second.welcome["role"] == "controller"
    latest = second.welcome["state"]["latest"]
    assert latest["iteration"]["index"] == 0 and latest["iteration"]["replayed"] is not None
    assert second.welcome["state"]["status"]["waiting_for"] == "decision"
    second.send({"type": "accept"})
    assert second.until(lambda m: m["type"] == "update")["n_samples"] == 1
    with open_store(store_path, read_only=True) as store:
        info = store.skill("particle")
        assert info.n_demonstrations == 1 and info.n_incomplete == 0
        assert [it.index for it in store.iterations(demo.id)] == [0, 1]
    second.close()


def test_reopening_the_store_resumes_an_unfinished_context(store_path):
    manager = make_manager(store_path)
    with ServerThread(create_app(manager)) as srv:
        client = Client(srv)
        teach_one_push(client, hold=0.2)
        client.close()
    _, its = iterations_of_last_demo(store_path)
    assert len(its) == 1
    tau_next = its[0].tau_desired_next

    manager = make_manager(store_path)
    with ServerThread(create_app(manager)) as srv:
        wait_for(lambda: manager.status()["waiting_for"] == "decision", what="the resumed context")
        status = manager.status()
        np.testing.assert_allclose(status["context"], CONTEXT)
        assert status["iteration"] == 1
        client = Client(srv)
        tracked = client.welcome["state"]["latest"]["tracked"]
        np.testing.assert_allclose(tracked["tau_desired"]["path"], tau_next, atol=1e-4)
        client.send({"type": "accept"})
        client.until(lambda m: m["type"] == "update")
        client.close()
    with open_store(store_path, read_only=True) as store:
        info = store.skill("particle")
        assert info.n_demonstrations == 1 and info.n_incomplete == 0
        demo = store.demonstrations("particle")[-1]
        assert [it.index for it in store.iterations(demo.id)] == [0, 1]
        np.testing.assert_allclose(demo.tau_final, tau_next)


def test_a_discarded_context_is_not_resumed_when_the_store_is_reopened(store_path):
    manager = make_manager(store_path)
    with ServerThread(create_app(manager)) as srv:
        client = Client(srv)
        teach_one_push(client, hold=0.2)
        client.send({"type": "discard"})
        client.until(lambda m: m["type"] == "discarded")
        client.until_status(waiting_for="decision")  # the context again, from the model's guess
        client.close()
    with open_store(store_path) as store:  # the restarted one: discarded too (as by a second d)
        demos = store.demonstrations("particle")
        assert [d.state for d in demos] == ["discarded", "incomplete"]
        store.discard_demonstration(demos[-1].id)
    manager = make_manager(store_path)
    with ServerThread(create_app(manager)):
        wait_for(lambda: manager.status()["waiting_for"] == "context", what="a new context")
        assert manager.resume_point() is None and manager.status()["context"] is None


def test_reopening_the_store_continues_the_taught_model(store_path):
    manager = make_manager(store_path)
    with ServerThread(create_app(manager)) as srv:
        client = Client(srv)
        teach_one_push(client, hold=0.2)
        client.send({"type": "accept"})
        client.until(lambda m: m["type"] == "update")
        client.close()
        taught = state_of(manager.model)

    again = make_manager(store_path)
    with ServerThread(create_app(again)) as srv:
        status = httpx.get(srv.url + "api/status", headers=srv.headers).json()
        assert status["n_samples"] == 1 and status["n_demonstrations"] == 1
        assert status["waiting_for"] == "context"
        assert state_difference(state_of(again.model), taught) == 0.0


def test_a_skill_of_another_robot_is_refused(store_path):
    from incremp.experiments.particle import make_model
    from incremp.robots.particle import Particle

    with open_store(store_path) as store:
        store.create_skill("particle", make_model(Particle()), robot="arm")
    with pytest.raises(StoreError, match="taught on robot 'arm'"):
        make_manager(store_path).start()


# -- the command line ----------------------------------------------------------------------


@pytest.mark.slow
def test_cli_serves_prints_the_address_and_stops_on_ctrl_c(tmp_path):
    env = {**os.environ, "INCREMP_STORE": str(tmp_path / "unused.db"), "PYTHONUNBUFFERED": "1"}
    store = tmp_path / "cli.db"
    cmd = [sys.executable, "-c", "import sys; from incremp.cli import main; sys.exit(main())",
           "teach", "particle", "--port", "0", "--store", str(store), "--track-speed", "0"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline()
        assert line.startswith("incremp teach particle: http://127.0.0.1:"), line
        address = line.split()[3]
        assert "/?token=" in address, address  # printed with its token, as Jupyter does
        url, token = address.split("?token=")
        assert httpx.get(url + "api/status", timeout=10).status_code == 403  # none: refused
        status = httpx.get(url + "api/status", headers={"X-Incremp-Token": token},
                           timeout=10).json()
        assert status["skill"] == "particle" and status["phase"] == "idle"
        assert status["store"] == str(store)
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "stopped" in out
    assert store.exists() and not (tmp_path / "unused.db").exists()


@pytest.mark.slow
def test_cli_refuses_a_file_that_is_not_a_store(tmp_path):
    bad = tmp_path / "notes.db"
    bad.write_text("my notes, not a skill store")
    cmd = [sys.executable, "-c", "import sys; from incremp.cli import main; sys.exit(main())",
           "teach", "particle", "--port", "0", "--store", str(bad)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.startswith("incremp: error:") and len(proc.stderr.strip().splitlines()) == 1
    assert bad.read_text() == "my notes, not a skill store"


# -- the arm ------------------------------------------------------------------------------


@pytest.mark.slow
def test_a_drag_that_folds_the_elbow_keeps_the_plan_inside_its_limit(tmp_path):
    """Issue 13's SafetyError: a push folded the elbow and eq. 1 put tau_D past its limit."""
    store = tmp_path / "arm.db"
    scene = make_scene("arm")
    limits = scene.robot.position_limits
    manager = TeachingManager(scene, store, track_speed=0.0)
    with ServerThread(create_app(manager)) as srv:
        client = Client(srv)
        client.send({"type": "run", "context": [1.5, 2.0]})
        client.until_status(waiting_for="decision", timeout=60)
        down = np.array(client.welcome["scene"]["rest"][-1]) + [0.0, 0.0, -0.4]
        client.send({"type": "drag", "target": down.tolist(), "id": 1})  # 40 cm below the hand
        client.send({"type": "run"})
        it = client.until(lambda m: m["type"] == "iteration", timeout=120)
        client.send({"type": "drag", "target": None, "id": 2})
        status = client.until(lambda m: m["type"] == "error" or (
            m["type"] == "status" and m["waiting_for"] == "decision"), timeout=120)
        client.close()
    assert status["type"] == "status", status  # not "teaching this context stopped: SafetyError"
    kept = it["limits"]["next"]
    assert kept["joint_names"] == ["elbow"] and kept["max_excess"] > 0.01
    assert "inside the elbow limit" in kept["text"]
    assert status["iteration"] == 1 and status["error"] is None  # the next track ran
    with open_store(store, read_only=True) as s:
        (demo,) = s.demonstrations("arm")
        (first,) = s.iterations(demo.id)
        assert first.projection == it["limits"]  # the store keeps what the page was told
        assert np.all(first.tau_desired_next <= limits[:, 1])
        assert first.score.name == "min_distance" and first.score.units == "m"


@pytest.mark.slow
def test_arm_drag_pulls_the_end_effector_toward_the_mouse(tmp_path):
    store = tmp_path / "arm.db"
    manager = TeachingManager(make_scene("arm"), store, track_speed=0.0)
    with ServerThread(create_app(manager)) as srv:
        client = Client(srv)
        scene = client.welcome["scene"]
        assert scene["input"] == "drag" and len(scene["spots"]) == 6 and scene["boxes"]
        client.send({"type": "run", "context": [3.0, 1.0]})  # off the ladder
        assert "height=3 is outside the task's bounds: height in [1, 2]" in client.error()[
            "message"]
        client.until_status(waiting_for="context")
        client.send({"type": "run", "context": [1.0, 1.0]})
        client.until_status(waiting_for="decision")
        ee = np.array(scene["rest"][-1])
        target = ee + [0.0, 0.08, 0.0]  # 8 cm to the robot's left
        client.send({"type": "drag", "target": target.tolist(), "id": 1})
        client.send({"type": "run"})
        client.until_status(waiting_for="decision")
        client.send({"type": "drag", "target": None, "id": 2})
        client.close()
    with open_store(store, read_only=True) as s:
        it = s.iterations(s.demonstrations("arm")[-1].id)[0]
    shift = it.extras["replayed"]["ee"][-1] - it.extras["tracked"]["ee"][-1]
    # MuJoCo's spring (k m_eff = 2000/s^2 * 0.16 kg at the hand) pulls, capped at 20 N
    assert shift[1] > 0.02 and abs(shift[1]) > 2 * max(abs(shift[0]), abs(shift[2])), shift
    force = it.disturbance
    assert force[0, 1] > 0 and np.linalg.norm(force, axis=1).max() <= 20.0 + 1e-9  # max_force
    law = manager.scene.law
    ee0, q0 = it.extras["replayed"]["ee"][0], np.asarray(it.tau_human)[0]
    d = law.state(q0, np.zeros_like(q0))
    grab = law.grab_at(d, ee0)
    expected = law.stiffness * law.effective_mass(d, grab) * (target - ee0)  # at rest: no damping
    expected *= min(1.0, law.max_force / np.linalg.norm(expected))
    np.testing.assert_allclose(force[0], expected, rtol=1e-3, atol=1e-4)


@pytest.mark.filterwarnings("error::pytest.PytestUnhandledThreadExceptionWarning")
def test_a_server_thread_that_fails_to_start_closes_its_socket():
    """The failed start-up is raised by ``start`` (its cause kept), not leaked from the thread."""
    import contextlib

    from starlette.applications import Starlette

    @contextlib.asynccontextmanager
    async def broken(app):
        raise RuntimeError("the app cannot start")
        yield

    srv = ServerThread(Starlette(lifespan=broken))
    with pytest.raises(RuntimeError, match=r"startup \(uvicorn exited with code 3") as raised:
        srv.start(timeout=20.0)
    assert isinstance(raised.value.__cause__, SystemExit) and raised.value.__cause__.code == 3
    assert srv.failure is raised.value.__cause__
    assert not srv.thread.is_alive()
    assert srv.sock.fileno() == -1  # closed: the port is free again
