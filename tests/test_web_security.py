"""Who can reach the console (issue 15): Host, Origin and token checks, viewer floods, the protocol.

The app is served by uvicorn on a free port of 127.0.0.1 (the short particle of ``test_web``).
Websocket handshakes are written by hand on a raw socket, so that the Host and Origin headers are
exactly the attacker's.
"""

from __future__ import annotations

import base64
import json
import os
import socket
import threading
import time

import httpx
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from starlette.testclient import TestClient
from websockets.sync.client import connect

from incremp.robots.particle import ParticleParams
from incremp.web.app import VIEWER_BURST, VIEWER_RATE, create_app
from incremp.web.manager import TeachingManager
from incremp.web.protocol import MESSAGE_TYPES, ClientMessage, ProtocolError, parse_message
from incremp.web.scenes import ParticleScene
from incremp.web.server import ServerThread

pytestmark = pytest.mark.timeout(120)

SHORT = ParticleParams(duration=1.0, vx=4.0)


def make_manager(store) -> TeachingManager:
    return TeachingManager(ParticleScene(SHORT), store, track_speed=0.0)


@pytest.fixture
def server(tmp_path):
    app = create_app(make_manager(tmp_path / "s.db"))
    with ServerThread(app) as srv:
        srv.port = srv.sock.getsockname()[1]
        srv.app = app
        yield srv


def handshake(port: int, host: str, origin: str | None = None, path: str = "/ws",
              cookie: str | None = None) -> int:
    """The HTTP status a websocket handshake with these headers gets (101: accepted)."""
    key = base64.b64encode(os.urandom(16)).decode()
    lines = [f"GET {path} HTTP/1.1", f"Host: {host}", "Upgrade: websocket", "Connection: Upgrade",
             f"Sec-WebSocket-Key: {key}", "Sec-WebSocket-Version: 13"]
    if origin is not None:
        lines.append(f"Origin: {origin}")
    if cookie is not None:
        lines.append(f"Cookie: {cookie}")
    with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
        sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        status = sock.recv(4096).split(b"\r\n", 1)[0]
    return int(status.split()[1])


def get(server, path: str, host: str | None = None, **headers) -> httpx.Response:
    if host is not None:
        headers["Host"] = host
    return httpx.get(server.url + path.lstrip("/"), headers=headers, follow_redirects=False,
                     timeout=10)


# -- DNS rebinding, Origin, token -----------------------------------------------------------------


def test_dns_rebinding_host_is_refused_for_http_and_websocket(server):
    token = server.app.state.token
    evil = f"attacker.example:{server.port}"
    r = get(server, "/api/state", host=evil, **{"X-Incremp-Token": token})
    assert r.status_code == 403 and "attacker.example" in r.text
    assert get(server, "/", host=evil).status_code == 403
    assert handshake(server.port, evil, origin=f"http://{evil}", path=f"/ws?token={token}") == 403
    # the same request with a loopback Host is accepted: only the name made the difference
    good = f"127.0.0.1:{server.port}"
    assert handshake(server.port, good, origin=f"http://{good}", path=f"/ws?token={token}") == 101


def test_every_loopback_name_with_the_right_port_is_accepted_and_nothing_else(server):
    token = {"X-Incremp-Token": server.app.state.token}
    for name in ("127.0.0.1", "localhost", "[::1]", "LOCALHOST"):
        assert get(server, "/api/status", host=f"{name}:{server.port}", **token).status_code == 200
    for host in (f"127.0.0.1:{server.port + 1}", "127.0.0.1", f"127.0.0.2:{server.port}",
                 f"localhost.attacker.example:{server.port}", f"[::2]:{server.port}", ""):
        assert get(server, "/api/status", host=host, **token).status_code == 403, host


def test_the_host_given_on_the_command_line_is_accepted(tmp_path):
    app = create_app(make_manager(tmp_path / "s.db"), hosts=("robot-lab.local",))
    with ServerThread(app) as srv:
        port = srv.sock.getsockname()[1]
        r = get(srv, "/api/status", host=f"robot-lab.local:{port}", **srv.headers)
        assert r.status_code == 200
        assert get(srv, "/api/status", host=f"other.local:{port}", **srv.headers).status_code == 403


def test_token_is_required_for_the_page_the_api_and_the_websocket(server):
    host = f"127.0.0.1:{server.port}"
    for path in ("/", "/api/status", "/api/state", "/api/timing"):
        r = get(server, path)
        assert r.status_code == 403 and "token" in r.text, path
        assert server.app.state.token not in r.text
        assert get(server, path + "?token=wrong").status_code == 403
    assert get(server, "/static/app.js").status_code == 200  # scripts hold no data
    assert handshake(server.port, host, origin=f"http://{host}") == 403
    assert handshake(server.port, host, origin=f"http://{host}", path="/ws?token=nope") == 403


def test_opening_the_printed_address_gives_a_working_page(server):
    """``/?token=`` -> a cookie and a redirect to ``/``; the page and its websocket then work."""
    assert "?token=" in server.page_url
    r = httpx.get(server.page_url, follow_redirects=False, timeout=10)
    assert r.status_code == 303 and r.headers["location"] == "/"
    cookie = r.headers["set-cookie"]
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie
    name, value = cookie.split(";")[0].split("=", 1)
    assert value == server.app.state.token and str(server.port) in name
    page = httpx.get(server.url, cookies={name: value}, timeout=10)
    assert page.status_code == 200 and "data-testid" in page.text
    host = f"127.0.0.1:{server.port}"
    assert handshake(server.port, host, origin=f"http://{host}", cookie=f"{name}={value}") == 101


def test_origin_must_be_the_host_itself(server):
    token = server.app.state.token
    host = f"127.0.0.1:{server.port}"
    path = f"/ws?token={token}"
    for origin in ("http://evil.example", "null", f"http://localhost:{server.port}",
                   f"https://{host}", f"http://{host}.evil.example"):
        assert handshake(server.port, host, origin=origin, path=path) == 403, origin
        r = get(server, "/api/status", Origin=origin, **{"X-Incremp-Token": token})
        assert r.status_code == 403, origin
    assert handshake(server.port, host, path=path) == 101  # a script without an Origin


# -- viewers cannot stall the controller -------------------------------------------------------


def test_a_viewer_flood_is_rate_limited_and_previews_run_off_the_event_loop(server):
    manager = server.app.state.manager
    threads: list[str] = []
    original = manager.random_preview

    def counted():
        threads.append(threading.current_thread().name)
        return original()

    manager.random_preview = counted
    ws_url = server.url.replace("http", "ws", 1) + f"ws?token={server.token}"
    with connect(ws_url) as ctrl, connect(ws_url) as viewer:
        assert json.loads(ctrl.recv(timeout=10))["role"] == "controller"
        assert json.loads(viewer.recv(timeout=10))["role"] == "viewer"
        start = time.monotonic()
        for _ in range(3000):
            viewer.send('{"type": "random"}')
        ctrl.send('{"type": "ping", "t": 1}')
        while json.loads(ctrl.recv(timeout=30))["type"] != "pong":
            pass
        refusal = None
        while refusal is None:
            msg = json.loads(viewer.recv(timeout=30))
            if msg["type"] == "error" and msg.get("rate_limited"):
                refusal = msg
        elapsed = time.monotonic() - start
    assert "per second" in refusal["message"]
    # every preview ran in the preview worker, never in the server's event loop thread
    assert threads and all(t.startswith("incremp-preview") for t in threads), set(threads)
    # the bucket let through at most its burst plus its rate over the time the flood took
    assert len(threads) <= VIEWER_BURST + VIEWER_RATE * elapsed + 1, (len(threads), elapsed)


# -- the protocol: msgspec, nesting, fuzz ------------------------------------------------------


@pytest.mark.parametrize("text", [
    "[" * 2000 + "]" * 2000,
    '{"x": ' + "[" * 2000 + "]" * 2000 + ', "type": "run"}',
    '{"type": "run", "context": ' + "[" * 1500 + "]" * 1500 + "}",
    '{"type": "ping", "x": ' + '{"a":' * 800 + "1" + "}" * 800 + "}",
])
def test_deeply_nested_json_is_a_clear_protocol_error(text):
    with pytest.raises(ProtocolError) as err:
        parse_message(text, n_context=2)
    assert "Recursion" not in str(err.value) and len(str(err.value)) < 400


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda children: st.lists(children, max_size=4)
    | st.dictionaries(st.sampled_from(["type", "key", "down", "id", "target", "context", "t",
                                       "body", "grab", "x"]) | st.text(max_size=4), children,
                      max_size=4),
    max_leaves=12,
)
_message = st.fixed_dictionaries(
    {"type": st.sampled_from(MESSAGE_TYPES) | st.text(max_size=6)},
    optional={"key": _json | st.sampled_from(["ArrowUp", "ArrowDown"]), "down": _json,
              "id": _json, "target": _json | st.lists(st.floats(), min_size=3, max_size=3),
              "context": _json | st.lists(st.floats(), min_size=2, max_size=2), "t": _json},
)


def _text(value) -> str:
    return json.dumps(value, allow_nan=True)


@settings(max_examples=300, deadline=None)
@given(st.one_of(_message.map(_text), _json.map(_text), st.text(max_size=64),
                 st.binary(max_size=64)))
def test_fuzz_parse_message_returns_a_valid_message_or_raises_protocol_error(raw):
    try:
        msg = parse_message(raw, n_context=2)
    except ProtocolError as exc:
        assert str(exc)
        return
    assert isinstance(msg, ClientMessage) and msg.type in MESSAGE_TYPES
    for vec, n in ((msg.context, 2), (msg.target, 3), (msg.grab, 3)):
        assert vec is None or (vec.shape == (n,) and all(abs(v) < float("inf") for v in vec))
    assert 0 <= msg.id <= 2**53 and abs(msg.t) < float("inf")
    if msg.type == "key":
        assert msg.key in ("ArrowUp", "ArrowDown") and isinstance(msg.down, bool)


@pytest.fixture(scope="module")
def fuzz_socket(tmp_path_factory):
    app = create_app(make_manager(tmp_path_factory.mktemp("fuzz") / "s.db"), hosts=("testserver",))
    with TestClient(app, headers={"X-Incremp-Token": app.state.token}) as client, \
            client.websocket_connect("/ws") as ws:
        assert ws.receive_json()["type"] == "welcome"
        yield ws, app.state.manager


_safe = _message.filter(lambda m: m["type"] not in ("run", "accept", "undo", "key", "drag"))


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.one_of(_safe.map(_text), _json.map(_text), st.text(max_size=32)),
                min_size=1, max_size=5))
def test_fuzz_the_websocket_answers_and_stays_open(fuzz_socket, messages):
    """Any sequence of messages leaves the socket open and the teaching thread alive."""
    ws, manager = fuzz_socket
    for raw in messages:
        ws.send_text(raw)
    ws.send_text('{"type": "ping", "t": 42}')
    while True:  # every message was answered in order; the ping's pong comes after them
        reply = ws.receive_json()
        assert reply["type"] in ("error", "pong", "preview", "status"), reply
        if reply == {"type": "pong", "t": 42.0}:
            break
    assert manager.running


def _random_command(rng) -> dict:
    """A protocol-valid message of any type, commands included, some with bad contexts."""
    kind = str(rng.choice(["run", "run", "accept", "undo", "discard", "key", "drag", "preview",
                           "random", "cancel", "confirm", "recover", "stop", "deadman"]))
    if kind == "run":
        contexts = [None, list(rng.uniform(-10, 10, 2)), [1e300, -1e300], [1.0], [10.5, 0.0]]
        context = contexts[int(rng.integers(len(contexts)))]
        return {"type": "run"} if context is None else {"type": "run", "context": context}
    if kind == "key":
        return {"type": "key", "key": str(rng.choice(["ArrowUp", "ArrowDown"])),
                "down": bool(rng.integers(2)), "id": int(rng.integers(1000))}
    if kind == "drag":
        return {"type": "drag", "target": list(rng.uniform(-1e3, 1e3, 3)), "id": 1}
    if kind == "preview":
        return {"type": "preview", "context": list(rng.uniform(-20, 20, 2))}
    if kind == "deadman":
        return {"type": "deadman", "down": True}
    return {"type": kind}


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2])
def test_random_commands_never_end_the_teaching_thread_or_split_model_and_store(server, seed):
    """Issue 15: no message sequence (runs, accepts, undos, discards, pushes, bad contexts, at
    random moments of the replays) ends the teaching thread; the model stays the store's head."""
    import numpy as np

    from incremp.store import open_store

    rng = np.random.default_rng(seed)
    manager = server.app.state.manager
    url = server.url.replace("http", "ws", 1) + "ws"
    with connect(url, additional_headers=server.headers) as ws:
        assert json.loads(ws.recv(timeout=10))["type"] == "welcome"
        for _ in range(50):
            ws.send(json.dumps(_random_command(rng)))
            time.sleep(float(rng.uniform(0.0, 0.25)))  # the person's pace, not a wait for a state
        ws.send('{"type": "ping", "t": 7}')
        fatal = []
        while (msg := json.loads(ws.recv(timeout=30))) != {"type": "pong", "t": 7.0}:
            if msg.get("fatal") or "teaching thread" in str(msg.get("message", "")):
                fatal.append(msg)
        assert not fatal and manager.running
        ws.send('{"type": "discard"}')  # end a context in progress, if any
        ws.send('{"type": "ping", "t": 8}')
        while json.loads(ws.recv(timeout=30)) != {"type": "pong", "t": 8.0}:
            pass
    deadline = time.monotonic() + 20
    while manager.status()["waiting_for"] not in ("context", "decision"):
        assert time.monotonic() < deadline, manager.status()
        time.sleep(0.02)
    name = manager.recorder.name
    with open_store(manager.store_path, read_only=True) as store:
        assert store.verify(name) < 1e-9
        assert store.model(name).n_samples_ == manager.model.n_samples_
