"""Console speed: what a read-only viewer's flood does to the controller, and the 3D page's speed.

Run: ``PYTHONPATH=src MUJOCO_GL=egl .venv/bin/python benchmarks/console.py flood`` (and
``... console.py page`` for the browser figures, which need Debian's ``chromium``).

``page`` serves the arm console, opens it in headless Chromium (WebGL through SwiftShader),
starts the context ``1.5, 2`` and runs replays (3.2 s at 100 Hz) while the mouse holds the hand and
moves it (20 moves). Printed per replay: frames the page rendered per second during the replay,
the server's control rate, and the latency from a mouse move to the force: ``server`` = the input's
arrival -> the control step that applied it (``/api/timing``), ``page`` = the page sending it ->
the page receiving a state that applied it (round trip), and the CPU time Chromium spent per
rendered frame (its GPU process, where SwiftShader rasterizes and composites, its renderer, and
all of its processes): frames/s follow the machine's load, CPU per frame much less. The peers
in the same run: the same page rendering at half resolution (``?pixelratio=0.5``), and the load
average. Options: ``--threads`` adds CPU ms per frame by Chromium thread (``gpu/Thread<NN>`` are
SwiftShader's workers) and this process's CPU (the server: simulation, stream, and Playwright's
client); ``--layers`` prints Chromium's composited layers (what the compositor draws again with
every frame); ``--ratios 1`` and ``--repeat N`` choose the rows. To compare another tree's page,
run this script with ``PYTHONPATH=<that tree>/src``.

``flood`` serves the particle app (1 s replays of 101 steps at 100 Hz) on a free port of
127.0.0.1. The controlling browser (a websocket client) starts a context and runs two replays,
sending a ``ping`` every 20 ms during each. During the second replay a second browser (a viewer)
sends 3000 ``random`` messages as fast as it can. Printed per replay: the controller's ping
round-trip median / p95 / max, replay ``step`` frames it received (of 101) and the frames the
server's hub dropped for it. The first replay (no flood) is the peer measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")


def _ws_url(server) -> str:
    url = server.url.replace("http", "ws", 1) + "ws"
    token = getattr(server, "token", None)
    return url + (f"?token={token}" if token else "")


def _recv_until(ws, pred, timeout=30.0):
    end = time.monotonic() + timeout
    while True:
        msg = json.loads(ws.recv(timeout=max(0.01, end - time.monotonic())))
        if pred(msg):
            return msg


def _replay(ctrl, viewer=None, n_flood: int = 3000) -> dict:
    """One replay with pings every 20 ms; a viewer floods ``random`` during it if given."""
    pings: list[float] = []
    frames = 0
    lock = threading.Lock()
    sent: dict[float, float] = {}
    done = threading.Event()

    def pinger():
        while not done.is_set():
            t = time.perf_counter()
            with lock:
                sent[t] = t
            ctrl.send(json.dumps({"type": "ping", "t": t}))
            time.sleep(0.02)

    def flooder():
        msg = json.dumps({"type": "random"})
        for _ in range(n_flood):
            viewer.send(msg)

    ctrl.send(json.dumps({"type": "run"}))
    _recv_until(ctrl, lambda m: m["type"] == "step" and m.get("phase") == "replaying")
    frames = 1
    th = threading.Thread(target=pinger, daemon=True)
    th.start()
    fl = None
    if viewer is not None:
        fl = threading.Thread(target=flooder, daemon=True)
        fl.start()
    while True:
        msg = json.loads(ctrl.recv(timeout=60))
        if msg["type"] == "pong":
            pings.append(time.perf_counter() - msg["t"])
        elif msg["type"] == "step" and msg.get("phase") == "replaying":
            frames += 1
        elif msg["type"] == "status" and msg.get("waiting_for") == "decision":
            break
    done.set()
    th.join()
    if fl is not None:
        fl.join()
    a = 1e3 * np.asarray(pings) if pings else np.array([np.nan])
    return {"ping_p50": float(np.median(a)), "ping_p95": float(np.percentile(a, 95)),
            "ping_max": float(a.max()), "n_pings": len(pings), "frames": frames}


def flood() -> None:
    """The viewer-flood measurement (see the module docstring)."""
    from websockets.sync.client import connect

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from incremp.robots.particle import ParticleParams
    from incremp.web.app import create_app
    from incremp.web.manager import TeachingManager
    from incremp.web.scenes import ParticleScene
    from incremp.web.server import ServerThread

    with tempfile.TemporaryDirectory() as tmp:
        scene = ParticleScene(ParticleParams(duration=1.0, vx=4.0))
        manager = TeachingManager(scene, Path(tmp) / "s.db", track_speed=0.0)
        app = create_app(manager)
        with ServerThread(app) as server:
            server.token = getattr(app.state, "token", None)
            hub = app.state.hub
            with connect(_ws_url(server), max_size=2**24) as ctrl, \
                    connect(_ws_url(server), max_size=2**24) as viewer:
                _recv_until(ctrl, lambda m: m["type"] == "welcome")
                _recv_until(viewer, lambda m: m["type"] == "welcome")
                ctrl.send(json.dumps({"type": "run", "context": [3.0, -2.0]}))
                _recv_until(ctrl, lambda m: m["type"] == "status"
                            and m.get("waiting_for") == "decision")
                rows = []
                for name, v in (("no viewer flood", None), ("3000 random from a viewer", viewer)):
                    before = sum(c.dropped for c in hub.clients.values() if c.role == "controller")
                    r = _replay(ctrl, v)
                    after = sum(c.dropped for c in hub.clients.values() if c.role == "controller")
                    r["dropped"] = after - before
                    rows.append((name, r))
                    time.sleep(0.5)
                print(f"{'replay':28s} {'ping p50':>9s} {'p95':>8s} {'max':>8s} "
                      f"{'pings':>6s} {'frames':>7s} {'dropped':>8s}")
                for name, r in rows:
                    print(f"{name:28s} {r['ping_p50']:8.1f}ms {r['ping_p95']:7.1f}ms "
                          f"{r['ping_max']:7.1f}ms {r['n_pings']:6d} {r['frames']:5d}/101 "
                          f"{r['dropped']:8d}")


FLAGS = ["--headless", "--no-sandbox", "--no-first-run", "--disable-background-networking",
         "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def _threads(pid: int) -> dict[str, float]:
    """CPU seconds (user + system) of a process's threads, summed by name (digits dropped)."""
    out: dict[str, float] = {}
    try:
        tasks = list(Path(f"/proc/{pid}/task").iterdir())
    except OSError:
        return out
    for t in tasks:
        try:
            stat = (t / "stat").read_text()
        except OSError:
            continue
        name = stat[stat.index("(") + 1:stat.rindex(")")].rstrip("0123456789/-_:. ") or "?"
        rest = stat[stat.rindex(")") + 2:].split()
        out[name] = out.get(name, 0.0) + (int(rest[11]) + int(rest[12])) / _TICK
    return out


def _chromium_cpu(threads: bool = False) -> dict[str, float]:
    """CPU seconds (user + system) of this process's Chromium descendants, by process type.

    Frames per second depend on what else the machine runs; the CPU time Chromium spends per
    frame much less (``gpu`` is the GPU process, where SwiftShader rasterizes and composites,
    ``renderer`` the page's process). With ``threads`` also per thread name (``gpu/VizCompositor``,
    ``renderer/CrRendererMain``...), and ``server`` the CPU of this Python process (the
    server's simulation and stream, and the benchmark's Playwright client). Linux only
    (``/proc``); empty elsewhere.
    """
    children: dict[int, list[tuple[int, float, bytes]]] = {}
    proc = Path("/proc")
    if not proc.is_dir():
        return {}
    for d in proc.iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            cmd = (d / "cmdline").read_bytes()  # Chromium rewrites it: one string, no NULs
        except OSError:
            continue
        rest = stat[stat.rindex(")") + 2:].split()
        children.setdefault(int(rest[1]), []).append(
            (int(d.name), (int(rest[11]) + int(rest[12])) / _TICK, cmd))
    out: dict[str, float] = {}
    if threads:
        out["server"] = sum(_threads(os.getpid()).values())
    stack = [os.getpid()]
    while stack:
        for pid, cpu, cmd in children.get(stack.pop(), []):
            stack.append(pid)
            if b"chrom" in cmd.split(b" ")[0]:
                kind = ("gpu" if b"--type=gpu-process" in cmd
                        else "renderer" if b"--type=renderer" in cmd else "other")
                out[kind] = out.get(kind, 0.0) + cpu
                if threads:
                    for name, t in _threads(pid).items():
                        key = f"{kind}/{name}"
                        out[key] = out.get(key, 0.0) + t
    return out


def _page_replay(page, server, threads: bool = False) -> dict:
    import httpx

    page.wait_for_function("window.incremp.state.status.waiting_for === 'decision'",
                           timeout=60_000, polling=50)
    f0 = page.evaluate("window.incrempScene.frames()")
    c0 = _chromium_cpu(threads)
    page.get_by_test_id("run").click()
    page.wait_for_function("window.incremp.state.status.phase === 'replaying'", timeout=60_000,
                           polling=20)
    t0 = time.monotonic()
    ee = page.evaluate("window.incremp.screen('ee')")
    page.mouse.move(ee["x"], ee["y"])
    page.mouse.down()
    for k in range(1, 21):
        page.mouse.move(ee["x"] - 2 * k, ee["y"] + 2 * k)
        time.sleep(0.05)
    page.wait_for_function("window.incremp.state.status.phase !== 'replaying'", timeout=60_000,
                           polling=20)
    t1 = time.monotonic()
    f1 = page.evaluate("window.incrempScene.frames()")
    c1 = _chromium_cpu(threads)
    page.mouse.up()
    timing = httpx.get(server.url + "api/timing", headers=server.headers, timeout=10).json()
    lat = page.evaluate("window.incremp.stats.replays[window.incremp.stats.replays.length - 1]")
    page_lat = np.asarray(lat["input_latency_ms"] if lat else [np.nan])
    n = max(1, f1 - f0)
    per_frame = {k: 1e3 * (c1[k] - c0.get(k, 0.0)) / n for k in c1 if k != "server"}
    kinds = [k for k in per_frame if "/" not in k]
    return {"fps": (f1 - f0) / (t1 - t0), "rate": timing.get("achieved_rate_hz", np.nan),
            "gpu_ms": per_frame.get("gpu", np.nan),
            "renderer_ms": per_frame.get("renderer", np.nan),
            "all_ms": sum(per_frame[k] for k in kinds) if kinds else np.nan,
            "server_cpu": (c1["server"] - c0["server"]) / (t1 - t0) if threads else np.nan,
            "threads": {k: v for k, v in per_frame.items() if "/" in k},
            "server_ms": timing.get("input_latency_ms", {}).get("p50", np.nan),
            "page_ms": float(np.median(page_lat)) if page_lat.size else np.nan,
            "n_inputs": int(page_lat.size)}


def _print_threads(rows) -> None:
    """CPU ms per frame by Chromium thread (the busiest; mean over the rows of each ratio)."""
    for ratio in sorted({r for r, _ in rows}, reverse=True):
        mean: dict[str, float] = {}
        these = [r for q, r in rows if q == ratio]
        for r in these:
            for k, v in r["threads"].items():
                mean[k] = mean.get(k, 0.0) + v / len(these)
        busy = sorted(mean.items(), key=lambda kv: -kv[1])[:12]
        print(f"pixel ratio {ratio}: CPU ms per frame by thread: "
              + ", ".join(f"{k} {v:.1f}" for k, v in busy if v >= 0.05))


def _print_layers(page) -> None:
    """Chromium's composited layers (DevTools protocol ``LayerTree``): size, reason, element.

    The compositor draws every layer that draws content again with each 3D frame: in software
    (SwiftShader) its cost follows the layers' area.
    """
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from chromium_layers import collect_layers

    cdp = page.context.new_cdp_session(page)
    cdp.send("DOM.enable")
    layers = collect_layers(page, cdp)
    print("composited layers that draw content (width x height, why, first element):")
    for lid, x in sorted(layers.items(), key=lambda kv: -kv[1]["width"] * kv[1]["height"]):
        if not x.get("drawsContent"):
            continue
        try:
            why = cdp.send("LayerTree.compositingReasons", {"layerId": lid})
            why = ",".join(why.get("compositingReasonIds", []))
        except Exception:  # noqa: BLE001 - some layers have no reasons to report
            why = "?"
        node = ""
        if x.get("backendNodeId"):
            d = cdp.send("DOM.describeNode", {"backendNodeId": x["backendNodeId"]})["node"]
            attrs = d.get("attributes", [])
            node = d["nodeName"].lower() + "".join(
                f" {k}={v!r}" for k, v in zip(attrs[::2], attrs[1::2], strict=True)
                if k in ("id", "class"))
        print(f"  {x['width']:5.0f} x {x['height']:<5.0f} {why:28s} {node}")
    cdp.send("LayerTree.disable")
    cdp.detach()


def page_speed(repeat: int = 2, ratios: tuple[float, ...] = (1.0, 0.5),
               threads: bool = False, layers: bool = False) -> None:
    """The 3D console in headless Chromium (see the module docstring)."""
    from playwright.sync_api import sync_playwright

    from incremp.web.app import create_app
    from incremp.web.manager import TeachingManager
    from incremp.web.scenes import make_scene
    from incremp.web.server import ServerThread

    rows = []
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="cb") as tmp:
        manager = TeachingManager(make_scene("arm"), Path(tmp) / "a.db", track_speed=0.0)
        with ServerThread(create_app(manager)) as server, sync_playwright() as p:
            browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=FLAGS,
                                        env={**os.environ, "HOME": tmp, "TMPDIR": tmp})
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.goto(server.page_url)
            page.wait_for_function("window.incrempScene && window.incrempScene.frames() >= 1",
                                   timeout=60_000)
            page.get_by_test_id("context").fill("1.5, 2")
            page.get_by_test_id("run").click()
            for ratio in ratios:
                page.evaluate(f"window.incrempScene.setPixelRatio({ratio})")
                for _ in range(repeat):
                    rows.append((ratio, _page_replay(page, server, threads)))
            if layers:  # after the replays: the LayerTree domain may slow Chromium down
                _print_layers(page)
            browser.close()
    print(f"load average: {load0:.1f} before, {os.getloadavg()[0]:.1f} after (2 cores)")
    print(f"{'pixel ratio':>11s} {'frames/s':>9s} {'CPU ms/frame gpu':>17s} {'renderer':>9s} "
          f"{'all':>6s} {'control Hz':>11s} {'mouse->force server':>20s} "
          f"{'page round trip':>16s} {'inputs':>7s}" + (" server CPU" if threads else ""))
    for ratio, r in rows:
        print(f"{ratio:11.1f} {r['fps']:9.1f} {r['gpu_ms']:17.1f} {r['renderer_ms']:9.1f} "
              f"{r['all_ms']:6.1f} {r['rate']:11.1f} {r['server_ms']:17.1f} ms "
              f"{r['page_ms']:13.1f} ms {r['n_inputs']:7d}"
              + (f" {100 * r['server_cpu']:8.0f} %" if threads else ""))
    if threads:
        _print_threads(rows)


def main() -> None:
    """Parse the command line and run the chosen measurement."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=("flood", "page"), help="which measurement")
    parser.add_argument("--repeat", type=int, default=2, help="page: replays per pixel ratio")
    parser.add_argument("--ratios", default="1,0.5", help="page: pixel ratios, comma separated")
    parser.add_argument("--threads", action="store_true",
                        help="page: also CPU per frame by Chromium thread, and the server's CPU")
    parser.add_argument("--layers", action="store_true",
                        help="page: also print Chromium's composited layers (after the replays)")
    args = parser.parse_args()
    if args.what == "flood":
        flood()
    else:
        page_speed(args.repeat, tuple(float(x) for x in args.ratios.split(",")), args.threads,
                   args.layers)


if __name__ == "__main__":
    main()
