"""The robot panel in real headless Chromium (Debian's ``chromium``) on ``teach fr3-sim``.

Driven by keys and the mouse only: hold Space (the deadman), confirm the plan, Run; releasing
Space mid-replay stops the replay. Flags and set-up as in ``test_web_browser.py``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from incremp.errors import MotionStopped
from incremp.web.app import create_app
from incremp.web.manager import TeachingManager
from incremp.web.server import ServerThread

playwright_api = pytest.importorskip("playwright.sync_api")
pytest.importorskip("mujoco")

import test_web_browser as web_browser  # noqa: E402
from incremp.web.franka_scene import FrankaScene  # noqa: E402
from test_web_browser import CHROMIUM, screenshot, wait_status  # noqa: E402

#: the Chromium and page fixtures of test_web_browser.py (flags, JavaScript errors fail)
browser, page = web_browser.browser, web_browser.page

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    pytest.mark.timeout(120),
    pytest.mark.skipif(not Path(CHROMIUM).exists(), reason=f"no Chromium at {CHROMIUM} "
                       "(apt-get install chromium, or set INCREMP_CHROMIUM)"),
]


def panel(page) -> dict:
    return page.evaluate("window.incrempPanel.state()")


def _resume_on_a_new_page(page, held) -> None:
    """The stopped context waits with a Resume / End box, also on a reloaded page."""
    box = page.get_by_test_id("resume-box")
    assert box.is_visible() and "0 iteration(s)" in box.inner_text()  # stopped in the first
    assert "nothing moves" in box.inner_text()
    assert page.get_by_test_id("resume").is_enabled()  # a deadman trip needs no Recover
    assert "Resume" in page.get_by_test_id("status").inner_text()
    # a new page (the old one's close trips the deadman again): the deadman's own trip is
    # lowered by the next press, so the new page does not repeat it as a standing stop
    page.reload()
    wait_status(page, "s.waiting_for === 'resume'")
    page.wait_for_function("document.querySelector('[data-testid=deadman-state]')"
                           ".dataset.held === 'false'")
    assert held.inner_text() == "deadman released: the robot does not move"
    page.get_by_test_id("resume").click()  # the plan is shown again; nothing moves
    wait_status(page, "s.waiting_for === 'confirm'")
    assert page.get_by_test_id("plan").is_visible()
    page.get_by_test_id("cancel").click()
    wait_status(page, "s.waiting_for === 'context'")


def test_holding_and_releasing_the_deadman_key_stops_a_replay_on_fr3_sim(page, tmp_path):
    # 300 replay steps of 10 ms. The heartbeat timeout is 0.5 s, not 80 ms: headless Chromium
    # rendering in software on a loaded 2-core machine beats late now and then (gaps > 100 ms
    # seen), and an early trip would stop the replay before the key is released; how fast a
    # release stops the robot is measured in test_web_franka_stops.py
    scene = FrankaScene(None, duration=3.0, first_speed=1.0, deadman_timeout=0.5)
    manager = TeachingManager(scene, tmp_path / "fr3.db", track_speed=0.0)
    server = ServerThread(create_app(manager)).start()
    try:
        page.goto(server.page_url)
        wait_status(page, "s.waiting_for === 'context'")
        assert page.get_by_test_id("robot-stop").is_visible()
        held = page.get_by_test_id("deadman-state")
        assert held.get_attribute("data-held") == "false"
        x, y, z = page.evaluate("window.incremp.state.scene.rest.at(-1)")
        page.get_by_test_id("context").fill(f"{x:.3f}, {y + 0.05:.3f}, {z:.3f}")
        page.get_by_test_id("run").click()
        wait_status(page, "s.waiting_for === 'confirm'")
        assert page.get_by_test_id("plan").is_visible()
        assert "nothing moves until you" in page.get_by_test_id("plan").inner_text()
        assert "press Move" in page.get_by_test_id("status").inner_text()  # not "idle"
        page.get_by_test_id("confirm").click()  # Space is not held: refused
        page.wait_for_function("document.querySelector('[data-testid=error]').textContent"
                               ".includes('hold the deadman')")

        page.mouse.move(5, 5)  # nothing focused: Space is the deadman, not a button's click
        page.keyboard.down("Space")
        page.wait_for_function("document.querySelector('[data-testid=deadman-state]')"
                               ".dataset.held === 'true'")  # the server says it is held
        page.get_by_test_id("confirm").click()
        wait_status(page, "s.waiting_for === 'decision'", timeout=30_000)
        page.get_by_test_id("run").click()  # the replay, Space still held
        wait_status(page, "s.phase === 'replaying'")
        page.wait_for_function("(() => { const f = window.incremp.state.live.frames; "
                               "return f.length && f[f.length - 1].k >= 50; })()")
        beats = panel(page)["beats"]
        print(f"heartbeats sent: {beats}, longest gap {panel(page)['maxGapMs']:.0f} ms")
        page.keyboard.up("Space")
        wait_status(page, "s.waiting_for === 'resume'", timeout=10_000)  # the context waits
        page.wait_for_function("document.querySelector('[data-testid=deadman-state]')"
                               ".dataset.held === 'false'")
        screenshot(page, tmp_path, "fr3-sim-deadman-released.png")
        banner = page.get_by_test_id("robot-banner")
        assert banner.is_visible() and "released" in banner.inner_text()
        _resume_on_a_new_page(page, held)
    finally:
        server.stop()
        scene.close()
    err = scene.robot.last_error
    assert isinstance(err, MotionStopped) and "released" in str(err)
    assert 50 <= err.step < 300  # stopped mid-replay, not at its end
    assert beats > 10  # the page beat every 20 ms while Space was held
