"""Figures of one stored skill: ``p(tau | c)`` with the taught demonstrations, a run, renders.

Used by ``incremp skills plot`` / ``skills eval --render`` and by the experiments' captioned
renders. Every function takes arrays (no store, no robot) and writes one PNG.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from incremp.plots._mpl import pyplot


def _wrap(text: str, inches: float, points: float = 9.0) -> str:
    """``text`` broken into lines that fit ``inches`` at ``points`` (about 0.55 em a letter)."""
    width = max(20, int(inches * 72 / (0.55 * points)))
    return "\n".join(textwrap.fill(part, width) for part in text.split("\n"))


def _save_captioned(fig, caption: str, path: str | Path) -> Path:
    """Caption ``fig`` under its axes, lay it out, write it to ``path`` and close it."""
    bottom = _caption(fig, caption, fig.get_figwidth())
    fig.tight_layout(rect=(0, bottom, 1, 1))
    out = Path(path)
    fig.savefig(out, dpi=110)
    pyplot().close(fig)
    return out


def _caption(fig, text: str, inches: float) -> float:
    """Write a caption under the axes; returns the fraction of the figure's height it takes."""
    wrapped = _wrap(text, inches)
    fig.text(0.5, 0.01, wrapped, ha="center", va="bottom", fontsize=9)
    lines = wrapped.count("\n") + 1
    return min(0.4, (lines * 9 * 1.35 / 72 + 0.1) / fig.get_figheight())


def captioned(
    path: str | Path,
    images: Sequence[ArrayLike],
    caption: str,
    *,
    titles: Sequence[str] | None = None,
    columns: int = 3,
) -> Path:
    """Rendered images side by side, each with a title, and a caption under them."""
    plt = pyplot()
    n = len(images)
    if n == 0:
        raise ValueError("captioned needs at least one image")
    cols = min(columns, n)
    rows = -(-n // cols)
    h, w = np.asarray(images[0]).shape[:2]
    width = 3.4 * cols * w / h
    lines = _wrap(caption, width).count("\n") + 1
    fig, axes = plt.subplots(rows, cols, figsize=(width, 3.4 * rows + 0.35 + lines * 9 * 1.35 / 72))
    axes = np.atleast_1d(axes).reshape(-1)
    for k, ax in enumerate(axes):
        ax.axis("off")
        if k < n:
            ax.imshow(np.asarray(images[k]))
            if titles is not None:
                ax.set_title(titles[k], fontsize=9)
    return _save_captioned(fig, caption, path)


def particle_run(
    path: str | Path,
    context: ArrayLike,
    desired: ArrayLike,
    executed: ArrayLike,
    caption: str,
    *,
    via_x: Sequence[float] = (2.0, 3.6),
    obstacle: tuple[float, float, float, float] | None = None,
) -> Path:
    """A particle run in the plane: via points, the tracked ``mu_tau given c`` and ``tau_R``.

    ``obstacle``: ``(x, y, radius_x, radius_y)`` of an elliptic obstacle to draw.
    """
    plt = pyplot()
    from matplotlib.patches import Ellipse

    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    d, e = np.asarray(desired), np.asarray(executed)
    ax.plot(d[:, 0], d[:, 1], "k--", lw=1.5, label=r"desired: mean of $p(\tau \mid c)$")
    ax.plot(e[:, 0], e[:, 1], "tab:blue", lw=2, label=r"executed $\tau_R$")
    ax.scatter(
        via_x,
        np.asarray(context),
        s=90,
        facecolors="none",
        edgecolors="red",
        linewidths=2,
        zorder=5,
        label=r"via points ($c$)",
    )
    if obstacle is not None:
        x, y, rx, ry = obstacle
        ax.add_patch(Ellipse((x, y), 2 * rx, 2 * ry, color="0.5", alpha=0.5, label="obstacle"))
    ax.set_xlabel("x (units)")
    ax.set_ylabel("y (units)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return _save_captioned(fig, caption, path)


def distribution(
    path: str | Path,
    times: ArrayLike,
    mean: ArrayLike,
    std: ArrayLike,
    demonstrations: Sequence[ArrayLike],
    *,
    joints: Sequence[tuple[str, str]],
    title: str,
    components: Sequence[tuple[ArrayLike, ArrayLike, float]] = (),
) -> Path:
    """``p(tau | c)`` (mean, 2 std band) per degree of freedom over time, with the demonstrations.

    Args:
        path: the PNG to write.
        times: ``(T,)`` seconds.
        mean: ``(T, D)`` mean of ``p(tau | c)`` (eq. 16).
        std: ``(T, D)`` its standard deviation (eq. 17).
        demonstrations: each a ``(T_k, D)`` final ``tau_D`` (drawn over its own time span).
        joints: ``(name, unit)`` per degree of freedom.
        title: the figure's title (name the skill and the context).
        components: for a mixture, ``(mean, std, p(k | c))`` of every component.
    """
    plt = pyplot()
    t, m, s = np.asarray(times), np.asarray(mean), np.asarray(std)
    n = m.shape[1]
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.6), squeeze=False)
    span = t[-1] if len(t) > 1 else 1.0
    for j, ax in enumerate(axes[0]):
        for k, demo in enumerate(demonstrations):
            d = np.asarray(demo)
            td = np.linspace(0.0, span, d.shape[0])
            ax.plot(
                td,
                d[:, j],
                color="0.55",
                lw=0.8,
                alpha=0.6,
                label="taught demonstrations (final $\\tau_D$)" if k == 0 else None,
            )
        for k, (cm, cs, p) in enumerate(components):
            cm, cs = np.asarray(cm), np.asarray(cs)
            ax.plot(
                t,
                cm[:, j],
                lw=1,
                ls=":",
                color=f"C{(k + 1) % 10}",
                label=f"component {k}, p(k|c) = {p:.2f}",
            )
            ax.fill_between(
                t,
                cm[:, j] - 2 * cs[:, j],
                cm[:, j] + 2 * cs[:, j],
                color=f"C{(k + 1) % 10}",
                alpha=0.08 + 0.2 * p,
                lw=0,
            )
        ax.fill_between(
            t,
            m[:, j] - 2 * s[:, j],
            m[:, j] + 2 * s[:, j],
            color="tab:blue",
            alpha=0.25,
            lw=0,
            label=r"$p(\tau \mid c)$: mean $\pm$ 2 std",
        )
        ax.plot(t, m[:, j], color="tab:blue", lw=2)
        name, unit = joints[j]
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(f"{name} ({unit})" if unit else name)
        ax.grid(alpha=0.3)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(
        handles, labels, loc="lower center", ncol=min(4, len(labels)), fontsize=8, frameon=False
    )
    fig.suptitle(_wrap(title, fig.get_figwidth(), 11), fontsize=11)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    out = Path(path)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
