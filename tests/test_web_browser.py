"""End-to-end tests of the teaching pages in real headless Chromium (Debian's ``chromium``).

Playwright drives ``/usr/bin/chromium`` through ``executable_path`` (``playwright install`` is
never needed). Each test serves the app on a free port of 127.0.0.1 with a store in a temporary
folder and saves screenshots there (and, if ``INCREMP_SCREENSHOT_DIR`` is set, also into that
folder). Replays run in real time: the particle's 5 s, the arm's 3.2 s.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from chromium_layers import collect_layers
from incremp.store import open_store
from incremp.store.models import state_difference
from incremp.web.app import create_app
from incremp.web.manager import TeachingManager
from incremp.web.scenes import make_scene
from incremp.web.server import ServerThread

playwright_api = pytest.importorskip("playwright.sync_api")

CHROMIUM = os.environ.get("INCREMP_CHROMIUM", "/usr/bin/chromium")
FLAGS = [
    "--headless", "--no-sandbox", "--disable-background-networking", "--disable-component-update",
    "--disable-sync", "--no-first-run", "--disable-quic",
    "--use-angle=swiftshader", "--enable-unsafe-swiftshader",  # WebGL without a GPU
]

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    pytest.mark.timeout(90),
    pytest.mark.skipif(not Path(CHROMIUM).exists(), reason=f"no Chromium at {CHROMIUM} "
                       "(apt-get install chromium, or set INCREMP_CHROMIUM)"),
]


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    home = tmp_path_factory.mktemp("chromium-home")
    env = {**os.environ, "HOME": str(home), "TMPDIR": str(home)}
    with playwright_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS, env=env)
        yield b
        b.close()


@pytest.fixture
def page(browser):
    context = browser.new_context(viewport={"width": 1400, "height": 820})
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    yield page
    context.close()
    assert not errors, f"JavaScript errors on the page: {errors}"


def serve(scene_name: str, store: Path) -> tuple[ServerThread, TeachingManager]:
    manager = TeachingManager(make_scene(scene_name), store, track_speed=0.0)
    return ServerThread(create_app(manager)).start(), manager


def screenshot(page, tmp_path: Path, name: str) -> Path:
    path = tmp_path / "screenshots" / name
    path.parent.mkdir(exist_ok=True)
    page.screenshot(path=str(path))
    extra = os.environ.get("INCREMP_SCREENSHOT_DIR")
    if extra:
        Path(extra).mkdir(parents=True, exist_ok=True)
        shutil.copy(path, Path(extra) / name)
    assert path.stat().st_size > 0
    return path


def wait_status(page, condition: str, timeout: float = 20_000) -> None:
    """Wait until ``condition`` (JS over ``s``, the page's latest status) holds."""
    script = f"(() => {{ const s = window.incremp.state.status; return {condition}; }})()"
    page.wait_for_function(script, timeout=timeout)


def last_iteration(store: Path, skill: str):
    with open_store(store, read_only=True) as s:
        demo = s.demonstrations(skill)[-1]
        return s.iterations(demo.id)


def test_particle_page_push_accept_and_undo(page, tmp_path):
    store = tmp_path / "skills.db"
    server, manager = serve("particle", store)
    try:
        with open_store(store, read_only=True) as s:
            prior_state = s.state(s.head("particle").id)
        page.goto(server.page_url)
        wait_status(page, "s.waiting_for === 'context'")
        page.get_by_test_id("context").fill("4, -3")
        page.get_by_test_id("run").click()
        wait_status(page, "s.waiting_for === 'decision'")
        assert page.get_by_test_id("iteration").inner_text() == "0"

        page.get_by_test_id("run").click()
        wait_status(page, "s.phase === 'replaying'")
        page.keyboard.down("ArrowUp")
        time.sleep(0.5)
        page.keyboard.up("ArrowUp")
        wait_status(page, "s.waiting_for === 'decision'")
        assert "your turn" in page.get_by_test_id("status").inner_text()
        screenshot(page, tmp_path, "particle-push.png")

        it = last_iteration(store, "particle")[0]
        lift = it.tau_human[:, 1] - it.tau_robot[:, 1]
        pressed = np.flatnonzero(it.disturbance[:, 0] > 0)
        assert pressed.size > 0 and np.all(it.disturbance[:, 0] >= 0)
        assert np.all(lift[pressed[0] + 1:] > 0), "tau_HR lies above tau_R once ArrowUp is held"
        assert lift[-1] > 1.0
        assert page.get_by_test_id("iteration").inner_text() == "1"

        page.get_by_test_id("accept").click()
        wait_status(page, "s.waiting_for === 'context' && s.n_samples === 1")
        page.wait_for_function("document.querySelector('[data-testid=samples]').innerText === '1'")
        with open_store(store, read_only=True) as s:
            assert [snap.kind for snap in s.snapshots("particle")] == ["prior", "update"]
            assert s.skill("particle").n_demonstrations == 1
        screenshot(page, tmp_path, "particle-accepted.png")

        page.get_by_test_id("undo").click()
        wait_status(page, "s.waiting_for === 'context' && s.n_samples === 0")
        with open_store(store, read_only=True) as s:
            assert [snap.kind for snap in s.snapshots("particle")] == ["prior", "update", "undo"]
            assert state_difference(s.state(s.head("particle").id), prior_state) < 1e-12
        assert page.get_by_test_id("undo").is_disabled()
        screenshot(page, tmp_path, "particle-undone.png")
    finally:
        server.stop()


def test_a_second_browser_gets_a_read_only_view(browser, page, tmp_path):
    server, _ = serve("particle", tmp_path / "skills.db")
    other = browser.new_context(viewport={"width": 1400, "height": 820}).new_page()
    try:
        page.goto(server.page_url)
        wait_status(page, "s.waiting_for === 'context'")
        other.goto(server.page_url)
        role = other.get_by_test_id("role")
        role.wait_for(state="visible")
        assert "Read-only" in role.inner_text()
        assert other.get_by_test_id("run").is_disabled()
        assert other.get_by_test_id("context").is_disabled()
        assert not page.get_by_test_id("role").is_visible()
        screenshot(other, tmp_path, "particle-read-only.png")
        page.close()  # the teaching browser leaves: the viewer takes over
        other.get_by_test_id("role").wait_for(state="hidden")
        other.get_by_test_id("context").fill("1, 2")
        assert other.get_by_test_id("run").is_enabled()
    finally:
        other.context.close()
        server.stop()


def test_particle_realtime_rate_and_input_latency_are_recorded(page, tmp_path):
    """Measures (no timing asserts): states per second at the page, input -> state latency."""
    server, manager = serve("particle", tmp_path / "skills.db")
    try:
        page.goto(server.page_url)
        wait_status(page, "s.waiting_for === 'context'")
        page.get_by_test_id("context").fill("0, 0")
        page.get_by_test_id("run").click()
        wait_status(page, "s.waiting_for === 'decision'")
        page.get_by_test_id("run").click()
        wait_status(page, "s.phase === 'replaying'")
        for k in range(12):  # alternate short pushes up and down
            key = "ArrowUp" if k % 2 == 0 else "ArrowDown"
            page.keyboard.down(key)
            time.sleep(0.12)
            page.keyboard.up(key)
            time.sleep(0.18)
        wait_status(page, "s.waiting_for === 'decision'")
        browser_side = page.evaluate(
            "JSON.parse(JSON.stringify({replays: window.incremp.stats.replays}))"
        )
        server_side = manager.timing()
        report = {"browser": browser_side["replays"][-1], "server": server_side}
        latency = np.array(report["browser"]["input_latency_ms"])
        report["browser_input_latency_ms"] = {
            "n": int(latency.size), "median": float(np.median(latency)),
            "p95": float(np.percentile(latency, 95)), "max": float(latency.max()),
        }
        (tmp_path / "web_timing.json").write_text(json.dumps(report, indent=1))
        print("\nweb timing:", json.dumps({k: v for k, v in report.items() if k != "browser"}))
        print("browser states/s:", report["browser"]["rate_hz"])
        assert report["browser"]["steps"] == manager.scene.n_steps  # every state reached the page
        assert server_side["steps"] == manager.scene.n_steps
        assert latency.size >= 20  # 24 inputs, each acknowledged by a replay state
        screenshot(page, tmp_path, "particle-timing.png")
    finally:
        server.stop()


def test_arm_page_drag_pulls_tau_hr_in_the_drag_direction(page, tmp_path):
    store = tmp_path / "skills.db"
    server, _ = serve("arm", store)
    try:
        page.goto(server.page_url)
        wait_status(page, "s.waiting_for === 'context'")
        page.get_by_test_id("context").fill("1.5, 2")
        page.get_by_test_id("run").click()
        wait_status(page, "s.waiting_for === 'decision'")
        ee = page.evaluate("window.incremp.screen('ee')")
        assert ee["visible"]
        x, y = ee["x"], ee["y"]
        page.mouse.move(x, y)
        page.mouse.down()
        assert page.evaluate("window.incrempScene.dragging()")
        page.keyboard.press("Enter")  # run the replay with the hand on the mouse
        wait_status(page, "s.phase === 'replaying'")
        for k in range(1, 21):  # drag 60 px straight up on the screen, then hold
            page.mouse.move(x, y - 3 * k)
            time.sleep(0.02)
        wait_status(page, "s.waiting_for === 'decision'")
        page.mouse.up()
        screenshot(page, tmp_path, "arm-drag.png")
    finally:
        server.stop()
    it = last_iteration(store, "arm")[0]
    ee_r = it.extras["tracked"]["ee"]
    ee_h = it.extras["replayed"]["ee"]
    shift = ee_h[-1] - ee_r[-1]
    up = np.array([0.0, 0.0, 1.0])  # up on the screen is +z (the drag plane is upright)
    assert shift @ up > 0.03, f"the end effector must end higher, moved {shift}"
    assert shift @ up > 0.7 * np.linalg.norm(shift), f"moved {shift}, not mostly up"
    assert np.abs(it.tau_human - it.tau_robot).max() > 0.05  # tau_HR (joints) changed
    assert it.updated and np.linalg.norm(it.disturbance, axis=1).max() > 0.5


def test_arm_page_discard_key_restarts_the_context_without_committing(page, tmp_path):
    store = tmp_path / "arm.db"
    server, manager = serve("arm", store)
    try:
        page.goto(server.page_url)
        wait_status(page, "s.waiting_for === 'context'")
        assert page.get_by_test_id("discard").is_disabled()  # no context yet
        page.get_by_test_id("context").fill("1.5, 2")
        page.get_by_test_id("run").click()
        wait_status(page, "s.waiting_for === 'decision'")
        page.get_by_test_id("run").click()  # one replay (nobody pushes): iteration 1
        wait_status(page, "s.waiting_for === 'decision' && s.iteration === 1", timeout=60_000)
        assert page.get_by_test_id("discard").is_enabled()
        page.keyboard.press("d")
        wait_status(page, "s.waiting_for === 'decision' && s.iteration === 0", timeout=60_000)
        screenshot(page, tmp_path, "arm-discarded.png")
        with open_store(store, read_only=True) as s:
            assert [snap.kind for snap in s.snapshots("arm")] == ["prior"]
            assert len(s.demonstrations("arm")) == 2  # the discarded one and the new start
        assert manager.model.n_samples_ == 0
        assert page.get_by_test_id("samples").inner_text() == "0"
    finally:
        server.stop()


def test_arm_page_grabs_any_link_where_the_mouse_hits_it(page, tmp_path):
    """As in MuJoCo's viewer: a click on the forearm grabs the forearm, and the server pushes it.

    The page names the body and the grab point in its frame; the server's law pushes that body
    (its push point), and the replay moves the arm the way the mouse went (up on the screen).
    """
    store = tmp_path / "skills.db"
    server, manager = serve("arm", store)
    try:
        page.goto(server.page_url)
        wait_status(page, "s.waiting_for === 'context'")
        page.get_by_test_id("context").fill("1.5, 2")
        page.get_by_test_id("run").click()
        wait_status(page, "s.waiting_for === 'decision'")
        arm = page.evaluate("window.incremp.screen('body:forearm')")
        assert arm["visible"]
        x, y = arm["x"], arm["y"]
        page.mouse.move(x, y)
        page.mouse.down()
        assert page.evaluate("window.incrempScene.grabbed()") == "forearm"
        page.keyboard.press("Enter")
        wait_status(page, "s.phase === 'replaying'")
        for k in range(1, 21):  # 60 px up on the screen, then hold
            page.mouse.move(x, y - 3 * k)
            time.sleep(0.02)
        page.wait_for_function("window.incremp.state.live.frames.length > 150", timeout=30_000)
        law = manager.scene.law
        held = manager.teacher.input_state()
        where = law.push_point()
        wait_status(page, "s.waiting_for === 'decision'")
        page.mouse.up()
        screenshot(page, tmp_path, "arm-grab-forearm.png")
    finally:
        server.stop()
    forearm = law.model.body("forearm").id
    assert held.body == "forearm" and where is not None and where[0] == forearm
    it = last_iteration(store, "arm")[0]
    shift = it.extras["replayed"]["ee"][-1] - it.extras["tracked"]["ee"][-1]
    assert shift[2] > 0.02, f"pulling the forearm up must lift the hand, moved {shift}"
    assert np.linalg.norm(it.disturbance, axis=1).max() > 0.5


def _layers_over_canvas(page) -> list[dict]:
    """Chromium's composited layers that draw content over the 3D view (DevTools ``LayerTree``).

    The page's root layer (the whole viewport, under everything) and the canvas's own layer are
    left out.
    """
    cdp = page.context.new_cdp_session(page)
    layers = collect_layers(page, cdp)
    cdp.send("LayerTree.disable")
    cdp.detach()
    c = page.evaluate("(() => { const r = document.getElementById('canvas')"
                      ".getBoundingClientRect(); return [r.left, r.top, r.width, r.height]; })()")
    view = page.viewport_size
    over = []
    for x in layers.values():
        t = x.get("transform") or [0.0] * 16
        left, top = x["offsetX"] + t[12], x["offsetY"] + t[13]
        rect = [left, top, x["width"], x["height"]]
        if not x.get("drawsContent") or rect == [0, 0, view["width"], view["height"]]:
            continue
        if np.allclose(rect, c, atol=1):
            continue  # the canvas
        if left < c[0] + c[2] and c[0] < left + x["width"] and \
                top < c[1] + c[3] and c[1] < top + x["height"]:
            over.append({"rect": rect, "layer": x["layerId"]})
    assert layers, "Chromium reported no layers"
    return over


def test_arm_page_composites_nothing_over_the_3d_view(page, tmp_path):
    """No layer of the page's text is drawn over the canvas with every 3D frame.

    The compositor draws every layer again with each frame of the canvas; in software
    (SwiftShader) a text layer overlapping the view (Chromium makes one when content painted
    after the canvas might overlap it: "Overlap" squashing) cost about a third of each frame
    (docs/web.md, round 4). Checked after a tracked run and during a replay with the hand held.
    """
    server, _ = serve("arm", tmp_path / "skills.db")
    try:
        page.goto(server.page_url)
        wait_status(page, "s.waiting_for === 'context'")
        page.get_by_test_id("context").fill("1.5, 2")
        page.get_by_test_id("run").click()
        wait_status(page, "s.waiting_for === 'decision'")
        assert _layers_over_canvas(page) == []
        ee = page.evaluate("window.incremp.screen('ee')")
        page.mouse.move(ee["x"], ee["y"])
        page.mouse.down()
        page.keyboard.press("Enter")
        wait_status(page, "s.phase === 'replaying'")
        for k in range(1, 11):
            page.mouse.move(ee["x"] - 3 * k, ee["y"] + 3 * k)
        page.wait_for_function("document.getElementById('keys').textContent.includes(' N')")
        assert _layers_over_canvas(page) == []
        wait_status(page, "s.waiting_for === 'decision'")
        page.mouse.up()
    finally:
        server.stop()


def _refused_accept(page, store: Path, context: str) -> None:
    """Type ``context``, Run (Enter), undo in 'another terminal', then click Accept: refused."""
    field = page.get_by_test_id("context")
    field.click()
    page.keyboard.press("Control+A")
    page.keyboard.type(context)
    page.keyboard.press("Enter")
    wait_status(page, "s.waiting_for === 'decision'")
    with open_store(store) as s:
        s.undo("particle")
    page.get_by_test_id("accept").click()
    page.get_by_test_id("offer").wait_for(state="visible")
    assert "changed while it was being taught" in page.get_by_test_id("error").inner_text()
    # the buttons take commands once the app waits for a context again (its status follows)
    page.wait_for_function("!document.querySelector('[data-testid=merge]').disabled")


def test_a_refused_accept_is_merged_with_a_key_or_kept_aside_with_the_mouse(page, tmp_path):
    """After a concurrent undo the page offers what 'skills accept NAME --demo ID' does."""
    store = tmp_path / "skills.db"
    server, manager = serve("particle", store)
    try:
        page.goto(server.page_url)
        wait_status(page, "s.waiting_for === 'context'")
        assert page.get_by_test_id("offer").is_hidden()
        page.get_by_test_id("context").fill("4, -3")
        page.get_by_test_id("run").click()
        wait_status(page, "s.waiting_for === 'decision'")
        page.get_by_test_id("accept").click()
        wait_status(page, "s.waiting_for === 'context' && s.n_samples === 1")

        _refused_accept(page, store, "-2, 3")
        with open_store(store, read_only=True) as s:
            demo = s.demonstrations("particle")[-1].id
            undo_head = s.head("particle").id
        text = page.get_by_test_id("offer-text").inner_text()
        assert f"Demonstration {demo} (1 iteration) is kept in the store but not" in text
        assert f"'incremp skills accept particle --demo {demo}' does" in text
        assert "Merge it into the current model (M), Keep it aside (K)" in \
            page.get_by_test_id("status").inner_text()
        screenshot(page, tmp_path, "particle-merge-offer.png")
        page.get_by_test_id("canvas").click()  # focus off the context field: keys are commands
        page.keyboard.press("m")
        wait_status(page, "s.waiting_for === 'context' && s.n_samples === 1 && "
                    f"s.head === {undo_head + 1}")
        page.get_by_test_id("offer").wait_for(state="hidden")
        assert f"demonstration {demo} merged" in page.get_by_test_id("note").inner_text()
        with open_store(store, read_only=True) as s:
            head = s.head("particle")
            assert (head.kind, head.parent_id, head.demonstration_id) == ("merge", undo_head, demo)
            assert s.verify("particle") == 0.0 and s.incomplete("particle") == []

        _refused_accept(page, store, "1, 1")
        with open_store(store, read_only=True) as s:
            kept, head = s.demonstrations("particle")[-1].id, s.head("particle")
        assert page.get_by_test_id("merge").is_enabled()
        page.get_by_test_id("keep").click()
        page.get_by_test_id("offer").wait_for(state="hidden")
        assert f"demonstration {kept} kept aside" in page.get_by_test_id("note").inner_text()
        with open_store(store, read_only=True) as s:
            assert s.head("particle") == head
            assert [i.id for i in s.incomplete("particle")] == [kept]
    finally:
        server.stop()
        manager.stop()
