"""Run the web app with uvicorn on a socket we bind ourselves (so port 0 picks a free port).

* :func:`bind` binds the listening socket (the address is known before the server starts);
* :func:`serve` runs uvicorn on it until interrupted;
* :class:`ServerThread` runs it in a background thread (tests, notebooks).
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time

import uvicorn
from starlette.applications import Starlette


def bind(host: str = "127.0.0.1", port: int = 0) -> socket.socket:
    """A socket bound to ``(host, port)``; port 0 picks a free one.

    Raises:
        OSError: the address is taken or cannot be bound (the message names it).
    """
    infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    family, kind, proto, _, address = infos[0]
    # proto must be IPPROTO_TCP (not 0): asyncio sets TCP_NODELAY on accepted connections only
    # then, and without it Nagle's algorithm holds the 100 Hz state messages back for ~40 ms.
    sock = socket.socket(family, kind, proto or socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(address)
    except OSError as exc:
        sock.close()
        raise OSError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    sock.listen(128)  # connections made before uvicorn runs wait in the backlog
    sock.set_inheritable(True)
    return sock


def url_of(sock: socket.socket) -> str:
    """``http://host:port/`` of a bound socket."""
    host, port = sock.getsockname()[:2]
    if ":" in host:
        host = f"[{host}]"
    return f"http://{host}:{port}/"


def page_url(url: str, token: str | None) -> str:
    """The address a person opens: ``url`` plus ``?token=...`` (as Jupyter prints it)."""
    return f"{url}?token={token}" if token else url


def _ws_protocol() -> str:
    """The sans-I/O websockets protocol where uvicorn has it, else the older one."""
    from uvicorn.config import WS_PROTOCOLS

    return "websockets-sansio" if "websockets-sansio" in WS_PROTOCOLS else "websockets"


def _config(app: Starlette) -> uvicorn.Config:
    return uvicorn.Config(
        app, log_level="warning", ws=_ws_protocol(), lifespan="on", access_log=False,
        ws_max_size=64 * 1024,
    )


class _Server(uvicorn.Server):
    """uvicorn's server, except that a Ctrl+C which stopped it is not raised again afterwards.

    (uvicorn re-raises the signal once shut down; inside its event loop that cancels the app's
    lifespan task and prints a traceback for what is a normal stop.)
    """

    @contextlib.contextmanager
    def capture_signals(self):
        with super().capture_signals():
            try:
                yield
            finally:
                captured = getattr(self, "_captured_signals", None)
                if isinstance(captured, list):
                    captured.clear()


def serve(app: Starlette, sock: socket.socket) -> None:
    """Serve ``app`` on ``sock`` until Ctrl+C or SIGTERM (a graceful shutdown, no traceback)."""
    _Server(_config(app)).run(sockets=[sock])


class ServerThread:
    """Serve an app from a background thread; a context manager.

    Example::

        with ServerThread(app) as server:
            httpx.get(server.url + "api/status", headers=server.headers)

    ``token`` is the app's (``app.state.token``), ``page_url`` the address with it, and
    ``headers`` the header that carries it for scripts.

    Args:
        app: the Starlette app.
        host: address to bind.
        port: port (0: a free one).
    """

    def __init__(self, app: Starlette, host: str = "127.0.0.1", port: int = 0):
        self.app = app
        self.sock = bind(host, port)
        self.url = url_of(self.sock)
        self.token: str | None = getattr(getattr(app, "state", None), "token", None)
        self.page_url = page_url(self.url, self.token)
        self.headers = {"X-Incremp-Token": self.token} if self.token else {}
        self.server = uvicorn.Server(_config(app))
        #: what ended the server thread, if it raised (uvicorn exits with ``SystemExit(3)`` when
        #: the app's start-up fails); :meth:`start` raises it as the cause of its error.
        self.failure: BaseException | None = None
        self.thread = threading.Thread(target=self._run, name="incremp-web", daemon=True)

    def _run(self) -> None:
        """The thread: uvicorn's ``run``; a failure is kept for :meth:`start`, not leaked."""
        try:
            self.server.run(sockets=[self.sock])
        except BaseException as exc:  # SystemExit from a failed start-up, or a crash
            self.failure = exc

    def start(self, timeout: float = 30.0) -> ServerThread:
        """Start serving; returns once the server accepts connections.

        If it does not start, the server thread is asked to stop and the socket is closed
        before the error is raised (``__exit__`` does not run when ``__enter__`` fails).
        """
        self.thread.start()
        deadline = time.monotonic() + timeout
        try:
            while not self.server.started:
                if not self.thread.is_alive():
                    raise RuntimeError(
                        f"the web server stopped during startup ({_why(self.failure)}; see the "
                        "log)"
                    ) from self.failure
                if time.monotonic() > deadline:
                    raise TimeoutError(f"the web server did not start within {timeout} s")
                time.sleep(0.02)
        except BaseException:
            self.stop(timeout=5.0)
            raise
        return self

    def stop(self, timeout: float = 15.0) -> None:
        """Ask the server to shut down and wait for it."""
        self.server.should_exit = True
        self.thread.join(timeout)
        self.sock.close()

    def __enter__(self) -> ServerThread:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def _why(failure: BaseException | None) -> str:
    """How the server thread ended, in words."""
    if failure is None:
        return "it returned"
    if isinstance(failure, SystemExit):
        return f"uvicorn exited with code {failure.code}"
    return f"{type(failure).__name__}: {failure}"
