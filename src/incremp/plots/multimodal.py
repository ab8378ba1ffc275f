"""The figure of the multimodal experiment: both models' predictions around the obstacle."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from incremp.plots._mpl import pyplot
from incremp.tasks.particle import VIA_X

COMPONENT_COLORS = ("tab:green", "tab:purple", "tab:orange", "tab:brown", "tab:pink")


def _scene(ax, task, context) -> None:
    from matplotlib.patches import Ellipse

    cx, cy = task.center(context)
    ax.add_patch(Ellipse((cx, cy), 2 * task.radius_x, 2 * task.radius_y, color="0.35", zorder=3))
    ax.scatter(VIA_X, context, s=90, facecolors="none", edgecolors="red", linewidths=2, zorder=5)
    ax.axhline(0.0, color="0.8", lw=0.8, zorder=0)


def _legend_below(ax, **kwargs) -> None:
    """The legend under the axes, below the x label: curves reach every corner of the panels."""
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), frameon=False, **kwargs)


def figure(
    path: Path,
    *,
    task: Any,
    panels: list[dict[str, Any]],
    heights: np.ndarray,
    success: dict[str, list[float]],
    band: float,
    resp_heights: np.ndarray,
    responsibilities: np.ndarray,
    n_seeds: int,
) -> None:
    """Top: example held-out contexts; bottom: success by height and ``p(k | c)``.

    Args:
        path: the PNG written.
        task: the :class:`~incremp.tasks.obstacle.ObstacleTask`.
        panels: per example context: ``context``, ``single`` (the single Gaussian's mean
            ``(n_steps, 2)``), ``components`` (each component's mean), ``posteriors``, ``best``.
        heights: ``(H,)`` held-out mean heights.
        success: model name -> ``(H,)`` first-execution success rate at each height.
        band: half-width of the boundary band (shaded).
        resp_heights: ``(R,)`` heights (at rise 0) ...
        responsibilities: ... and the mixture's ``(R, K)`` ``p(k | c)`` there.
        n_seeds: seeds averaged in ``success``.
    """
    plt = pyplot()
    n = len(panels)
    fig = plt.figure(figsize=(4.2 * n, 9.0))
    grid = fig.add_gridspec(2, n, height_ratios=(1.25, 1.0))
    for j, p in enumerate(panels):
        ax = fig.add_subplot(grid[0, j])
        _scene(ax, task, p["context"])
        single = p["single"]
        ax.plot(single[:, 0], single[:, 1], color="tab:red", lw=2.2, label="single Gaussian")
        for k, (mean, post) in enumerate(zip(p["components"], p["posteriors"], strict=True)):
            color = COMPONENT_COLORS[k % len(COMPONENT_COLORS)]
            executed = k == p["best"]
            ax.plot(
                mean[:, 0],
                mean[:, 1],
                color=color,
                lw=2.2 if executed else 1.2,
                ls="-" if executed else "--",
                label=f"component {k}, p(k|c)={post:.2f}" + (" (executed)" if executed else ""),
            )
        c = p["context"]
        ax.set_title(f"c = [{c[0]:.2f}, {c[1]:.2f}], h = {0.5 * (c[0] + c[1]):+.2f}", fontsize=10)
        ax.set_xlabel("x")
        if j == 0:
            ax.set_ylabel("y")
        ax.set_xlim(1.0, 5.0)
        ax.grid(alpha=0.3)
        _legend_below(ax, fontsize=7)
    a = fig.add_subplot(grid[1, : max(1, n // 2)])
    for name, color in (("single", "tab:red"), ("mixture", "tab:blue")):
        a.plot(
            heights,
            success[name],
            color=color,
            marker="o",
            lw=2,
            label="single Gaussian" if name == "single" else "mixture",
        )
    a.axvspan(-band, band, color="0.85", zorder=0, label="boundary band")
    a.set_ylim(-0.05, 1.05)
    a.set_xlabel("mean height of the via points, h = (y1 + y2) / 2")
    a.set_ylabel("first-execution success rate")
    seeds = f"{n_seeds} seed" + ("s" if n_seeds != 1 else "")
    a.set_title(f"held-out contexts ({seeds}, 3 rises each)", fontsize=10)
    a.grid(alpha=0.3)
    _legend_below(a, fontsize=8, ncol=3)
    b = fig.add_subplot(grid[1, max(1, n // 2) :])
    for k in range(responsibilities.shape[1]):
        b.plot(
            resp_heights,
            responsibilities[:, k],
            lw=2,
            color=COMPONENT_COLORS[k % len(COMPONENT_COLORS)],
            label=f"p(k={k} | c)",
        )
    b.axvspan(-band, band, color="0.85", zorder=0)
    b.set_ylim(-0.05, 1.05)
    b.set_xlabel("h (rise 0)")
    b.set_title("mixture: component posteriors across the boundary", fontsize=10)
    b.grid(alpha=0.3)
    _legend_below(b, fontsize=8, ncol=responsibilities.shape[1])
    fig.suptitle("Obstacle between the via points: the person passes on the side with more room")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
