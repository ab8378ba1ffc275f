"""Chromium's composited layers of a page (DevTools protocol ``LayerTree``).

Shared by ``test_web_browser.py`` (nothing composited over the 3D view) and
``benchmarks/console.py page --layers`` (every layer's size, reason and element).
"""

from __future__ import annotations

import time


def collect_layers(page, cdp, timeout: float = 10.0) -> dict[str, dict]:
    """The layers by id, from the first ``layerTreeDidChange`` after a redraw of the 3D view.

    ``cdp``: a CDP session of ``page`` (``page.context.new_cdp_session(page)``); the caller
    disables the domain and detaches it when done (the benchmark asks it more afterwards).
    """
    layers: dict[str, dict] = {}
    cdp.on("LayerTree.layerTreeDidChange",
           lambda ev: layers.update({x["layerId"]: x for x in ev.get("layers") or []}))
    cdp.send("LayerTree.enable")
    page.evaluate("window.incremp.redraw()")
    deadline = time.monotonic() + timeout
    while not layers and time.monotonic() < deadline:
        page.wait_for_timeout(50)
    return layers
