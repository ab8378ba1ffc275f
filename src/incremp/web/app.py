"""The Starlette app: the page, a small JSON API and the teaching websocket.

Routes:

* ``GET /``: the scene's page (``static/<scene>.html``); ``/static/...``: its JS and CSS, served
  by the app itself (no CDN).
* ``GET /api/status``: :meth:`TeachingManager.status` (skill, ``n_samples``, ``iteration``,
  ``phase`` (idle / tracking / replaying), what the app waits for, the store's head).
* ``GET /api/state``: everything a page draws (latest context, tracked run, iteration, bands).
* ``GET /api/timing``: the real-time statistics of the latest replay.
* ``WS /ws``: see :mod:`incremp.web.protocol` for what a browser sends. The server sends
  ``welcome`` (role, scene, state), ``status``, ``context``, ``tracked``, ``step`` (100 per
  second during a replay), ``iteration``, ``update``, ``undo``, ``preview``, ``role``, ``pong``
  and ``error`` messages; a robot console (``teach franka`` / ``fr3-sim``) also ``plan`` (the
  plan waiting for its confirm), ``safety`` (deadman, stop latch, banner) and ``robot`` (the
  measured pose between motions).

One teaching session at a time: the first browser to connect controls it; every later browser
gets a read-only view (``role: "viewer"``) that shows everything but whose commands and input are
refused with an error message. When the controlling browser leaves, its held keys and drags are
released and the oldest viewer takes over.

A robot console's safety messages (``deadman``, ``heartbeat``, ``stop``) are handled at once on
the event loop, never queued: ``stop`` from any browser, the deadman only from the controlling
one, whose disconnect trips it; ``confirm``, ``move_to_start`` and a replay's ``run`` are
refused unless the deadman is held.

Every request passes :class:`~incremp.web.guard.LocalGuard` first (Host, Origin and the run's
token; see ``docs/web.md``, *Threat model*). Previews are computed off the event loop, one at a
time (a newer request from the same browser replaces one still waiting), and read-only viewers
may send at most :data:`VIEWER_RATE` messages per second.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
import logging
import math
import threading
import time
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from starlette.applications import Starlette
from starlette.middleware import Middleware
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from incremp.errors import UnknownNameError
from incremp.web.guard import LocalGuard, new_token
from incremp.web.manager import TeachingManager
from incremp.web.protocol import (
    COMMANDS,
    SAFETY_MESSAGES,
    ClientMessage,
    ProtocolError,
    parse_message,
)

log = logging.getLogger(__name__)

#: The page's files.
STATIC = Path(__file__).parent / "static"
#: Droppable messages (robot states) a browser may lag behind before new ones are skipped.
MAX_BACKLOG = 64
#: Messages per second a read-only viewer may send (a token bucket of :data:`VIEWER_BURST`).
VIEWER_RATE = 20.0
#: The most messages a viewer may send at once before the rate applies.
VIEWER_BURST = 40


def _clean(value):
    """``value`` with NaN/inf replaced by ``None`` (JSON has no such numbers)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


def dumps(message: dict) -> str:
    """JSON text of a message; non-finite numbers become ``null``."""
    try:
        return json.dumps(message, allow_nan=False, separators=(",", ":"))
    except ValueError:
        return json.dumps(_clean(message), allow_nan=False, separators=(",", ":"))


class _Client:
    def __init__(self, client_id: int, websocket: WebSocket, role: str):
        self.id = client_id
        self.websocket = websocket
        self.role = role
        self.queue: asyncio.Queue[str | None] = asyncio.Queue()
        self.dropped = 0
        self.refused = 0  # messages over a viewer's rate
        self.coalesced = 0  # previews replaced by a newer one before they ran
        self.pending_preview: ClientMessage | None = None
        self.previewing = False
        self._bucket = float(VIEWER_BURST)
        self._filled = time.monotonic()
        self._warned = 0.0

    def allow(self) -> bool:
        """Whether this message may be handled (viewers: token bucket; the controller: always)."""
        if self.role == "controller":
            return True
        now = time.monotonic()
        self._bucket = min(VIEWER_BURST, self._bucket + (now - self._filled) * VIEWER_RATE)
        self._filled = now
        if self._bucket >= 1.0:
            self._bucket -= 1.0
            return True
        self.refused += 1
        return False

    def warn_once_a_second(self) -> bool:
        """True at most once a second (so refusals do not flood the viewer back)."""
        now = time.monotonic()
        if now - self._warned >= 1.0:
            self._warned = now
            return True
        return False

    def offer(self, text: str, droppable: bool) -> None:
        if droppable and self.queue.qsize() >= MAX_BACKLOG:
            self.dropped += 1
            return
        self.queue.put_nowait(text)

    async def pump(self) -> None:
        while True:
            text = await self.queue.get()
            if text is None:
                return
            await self.websocket.send_text(text)


class Hub:
    """The connected browsers; delivers the teaching thread's messages to them.

    :meth:`publish` may be called from any thread; delivery happens on the server's event loop.
    """

    def __init__(self):
        self.loop: asyncio.AbstractEventLoop | None = None
        self.clients: dict[int, _Client] = {}
        self.controller: int | None = None
        self._ids = itertools.count(1)

    def publish(self, message: dict, to: int | None = None, droppable: bool = False) -> None:
        """Send ``message`` to every browser, or only to client ``to``."""
        loop = self.loop
        if loop is None or loop.is_closed():
            return
        text = dumps(message)
        try:
            loop.call_soon_threadsafe(self._deliver, text, to, droppable)
        except RuntimeError:  # the loop closed meanwhile
            pass

    def _deliver(self, text: str, to: int | None, droppable: bool) -> None:
        if to is not None:
            client = self.clients.get(to)
            if client is not None:
                client.offer(text, droppable)
            return
        for client in list(self.clients.values()):
            client.offer(text, droppable)

    def send(self, client: _Client, message: dict) -> None:
        """Send to one client (event loop thread)."""
        client.offer(dumps(message), False)

    def add(self, websocket: WebSocket) -> _Client:
        """Register a browser: the controller if nobody controls, else a viewer."""
        role = "controller" if self.controller is None else "viewer"
        client = _Client(next(self._ids), websocket, role)
        self.clients[client.id] = client
        if role == "controller":
            self.controller = client.id
        return client

    def remove(self, client: _Client) -> _Client | None:
        """Forget a browser; returns the viewer promoted to controller, if any."""
        self.clients.pop(client.id, None)
        client.queue.put_nowait(None)
        if self.controller != client.id:
            return None
        self.controller = None
        for other in self.clients.values():  # oldest first (dicts keep insertion order)
            other.role = "controller"
            self.controller = other.id
            return other
        return None


class Console:
    """The app's request handlers around one :class:`TeachingManager` and its :class:`Hub`."""

    def __init__(self, manager: TeachingManager, hub: Hub):
        self.manager = manager
        self.hub = hub
        self.scene = manager.scene
        self.n_context = len(self.scene.context_names)
        #: the robot console's safety panel (stop latch, deadman), ``None`` for the others
        self.safety = getattr(self.scene, "safety", None)
        # a scene may reuse another's page (a user's MJCF: the arm's)
        self.page = STATIC / f"{getattr(self.scene, 'page', self.scene.name)}.html"
        self.previews = ThreadPoolExecutor(max_workers=1, thread_name_prefix="incremp-preview")
        #: Threads that computed previews (tests check that the event loop never does).
        self.preview_threads: set[str] = set()

    # -- HTTP ------------------------------------------------------------------------------

    async def index(self, request: Request) -> Response:
        """The scene's page."""
        return FileResponse(self.page, headers={"Cache-Control": "no-store"})

    async def favicon(self, request: Request) -> Response:
        """No icon."""
        return Response(status_code=204)

    async def status(self, request: Request) -> Response:
        """``GET /api/status``."""
        return JSONResponse(_clean(self.manager.status()))

    async def state(self, request: Request) -> Response:
        """``GET /api/state``."""
        return Response(dumps(self.manager.state()), media_type="application/json")

    async def timing(self, request: Request) -> Response:
        """``GET /api/timing``."""
        return JSONResponse(_clean(self.manager.timing()))

    # -- websocket ---------------------------------------------------------------------------

    async def handle(self, client: _Client, text: str | bytes) -> None:
        """One message from a browser."""
        hub = self.hub
        if not client.allow():
            if client.warn_once_a_second():
                hub.send(client, {"type": "error", "rate_limited": True, "message":
                                  f"too many messages: a read-only view may send {VIEWER_RATE:g} "
                                  "per second; the rest were ignored"})
            return
        try:
            msg = parse_message(text, n_context=self.n_context)
        except ProtocolError as exc:
            hub.send(client, {"type": "error", "message": f"malformed message: {exc}"})
            return
        if msg.type == "ping":
            hub.send(client, {"type": "pong", "t": msg.t})
        elif msg.type in ("preview", "random"):
            self.request_preview(client, msg)
        elif msg.type in SAFETY_MESSAGES:
            self.safety_message(client, msg)
        elif client.role != "controller":
            self._read_only(client)
        else:
            self.controller_message(client, msg)

    def controller_message(self, client: _Client, msg: ClientMessage) -> None:
        """Input and commands from the browser that teaches."""
        if msg.type == "drag" and msg.grab is not None:  # the 3D page names its grab point
            try:
                self.manager.teacher.set_target(msg.target, msg.id, grab=msg.grab, body=msg.body)
            except UnknownNameError as exc:  # a body the robot cannot be pushed by
                self.hub.send(client, {"type": "error", "message": f"malformed message: {exc}"})
        elif msg.type in ("key", "drag"):
            self.manager.on_input(msg)
        elif msg.type in COMMANDS:
            error = self.robot_gate(msg) or self.manager.submit(msg, client.id)
            if error is not None:
                self.hub.send(client, {"type": "error", "message": error})

    # -- a robot console's safety messages (teach franka / fr3-sim) --------------------------

    def _no_panel(self, client: _Client, what: str) -> bool:
        if self.safety is not None:
            return False
        self.hub.send(client, {"type": "error", "message": (
            f"{what!r}: this console has no robot safety panel (incremp teach franka and "
            f"fr3-sim have one; this is {self.scene.name!r})")})
        return True

    def _read_only(self, client: _Client) -> None:
        self.hub.send(client, {"type": "error", "read_only": True, "message":
                               "read-only view: another browser is teaching this skill"})

    def safety_message(self, client: _Client, msg: ClientMessage) -> None:
        """Stop (any browser), deadman and heartbeat (the controller's): handled at once."""
        if msg.type == "stop":
            self.stop_robot(client)
        elif client.role != "controller":
            self._read_only(client)
        else:
            self.deadman(client, msg)

    def stop_robot(self, client: _Client) -> None:
        """The Stop button: at once, in every phase; a plan waiting for its confirm is cancelled."""
        if self._no_panel(client, "stop"):
            return
        self.safety.press_stop(f"Stop pressed on the page (browser {client.id})")
        if self.manager.status().get("waiting_for") == "confirm":  # the context then waits
            self.manager.submit(ClientMessage("stop"), client.id)

    def deadman(self, client: _Client, msg: ClientMessage) -> None:
        """The deadman key/button and its heartbeat (the controlling browser's only)."""
        if self._no_panel(client, msg.type):
            return
        if msg.type == "heartbeat":
            self.safety.heartbeat()
        else:
            self.safety.set_deadman(msg.down)

    def robot_gate(self, msg: ClientMessage) -> str | None:
        """Why a robot console refuses ``msg`` now (``None``: hand it to the manager)."""
        robot_only = ("confirm", "cancel", "recover", "move_to_start")
        if self.safety is None:
            if msg.type in robot_only:
                return (f"{msg.type!r}: this console has no robot to {msg.type.replace('_', ' ')}"
                        f" (incremp teach franka / fr3-sim have one)")
            return None
        waiting = self.manager.status().get("waiting_for")
        if msg.type == "confirm" and waiting != "confirm" or (
                msg.type == "cancel" and waiting not in ("confirm", "resume")):
            return f"nothing to {msg.type}: no plan is waiting to be run"
        moves = msg.type in ("confirm", "move_to_start") or (msg.type == "run"
                                                             and waiting == "decision")
        if moves and not self.safety.deadman.held:
            return ("hold the deadman (Space, or the Hold to teach button) while you press "
                    f"{'Run' if msg.type == 'run' else msg.type.replace('_', ' ')}: the robot "
                    "moves only while it is held")
        return None

    def request_preview(self, client: _Client, msg: ClientMessage) -> None:
        """Queue a preview for ``client``; a newer one replaces one still waiting."""
        if client.pending_preview is not None:
            client.coalesced += 1
        client.pending_preview = msg
        if not client.previewing:
            client.previewing = True
            asyncio.get_running_loop().create_task(self._previews(client))

    async def _previews(self, client: _Client) -> None:
        loop = asyncio.get_running_loop()
        try:
            while client.pending_preview is not None and client.id in self.hub.clients:
                msg, client.pending_preview = client.pending_preview, None
                try:
                    reply = await loop.run_in_executor(self.previews, self._compute, msg)
                except Exception as exc:  # a context the model cannot take
                    reply = {"type": "error", "message": f"cannot preview: {exc}"}
                self.hub.send(client, reply)
        finally:
            client.previewing = False

    def _compute(self, msg: ClientMessage) -> dict:
        self.preview_threads.add(threading.current_thread().name)
        if msg.type == "preview":
            return self.manager.preview(msg.context)
        return self.manager.random_preview()

    async def ws(self, websocket: WebSocket) -> None:
        """``WS /ws``: one browser's connection."""
        hub = self.hub
        await websocket.accept()
        hub.loop = asyncio.get_running_loop()
        client = hub.add(websocket)
        hub.send(client, {"type": "welcome", "client": client.id, "role": client.role,
                          "scene": self.scene.info(), "state": self.manager.state()})
        pump = asyncio.create_task(client.pump())
        try:
            while True:
                event = await websocket.receive()
                if event["type"] == "websocket.disconnect":
                    break
                data = event.get("text")
                await self.handle(client, data if data is not None else event.get("bytes") or b"")
        except WebSocketDisconnect:
            pass
        finally:
            self._leave(client)
            pump.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await pump

    def _leave(self, client: _Client) -> None:
        was_controller = self.hub.controller == client.id
        promoted = self.hub.remove(client)
        if was_controller:
            if self.safety is not None:  # the deadman trips at once: the robot stops
                self.safety.disconnected()
            self.manager.release_input()
        if promoted is not None:
            self.hub.send(promoted, {"type": "role", "role": "controller"})

    @contextlib.asynccontextmanager
    async def lifespan(self, app: Starlette):
        """Start the teaching thread with the app; stop it and the preview worker after."""
        self.hub.loop = asyncio.get_running_loop()
        if not self.manager.running:
            await asyncio.to_thread(self.manager.start)
        try:
            yield
        finally:
            await asyncio.to_thread(self.manager.stop)
            self.previews.shutdown(wait=False, cancel_futures=True)


def create_app(manager: TeachingManager, hub: Hub | None = None, *, token: str | None = None,
               hosts: Iterable[str] = ()) -> Starlette:
    """The web app serving ``manager``'s teaching session.

    Args:
        manager: the session manager; started on app startup if it is not running yet, stopped
            on shutdown. Its ``publish`` is set to the hub's.
        hub: the browsers' registry (a new one by default).
        token: the secret of this run (default: a new one; read it back as ``app.state.token``).
        hosts: host names the console answers to besides the loopback names (the ``--host``).
    """
    hub = hub or Hub()
    manager.publish = hub.publish
    console = Console(manager, hub)
    token = token or new_token()
    routes = [
        Route("/", console.index),
        Route("/favicon.ico", console.favicon),
        Route("/api/status", console.status),
        Route("/api/state", console.state),
        Route("/api/timing", console.timing),
        WebSocketRoute("/ws", console.ws),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ]
    app = Starlette(routes=routes, lifespan=console.lifespan,
                    middleware=[Middleware(LocalGuard, token=token, hosts=tuple(hosts))])
    app.state.manager = manager
    app.state.hub = hub
    app.state.console = console
    app.state.token = token
    return app
