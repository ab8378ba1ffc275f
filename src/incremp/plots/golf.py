"""Figures of the minigolf experiment: putts per iteration, the swing, the distance context."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from incremp.plots._mpl import pyplot
from incremp.tasks.golf import BALL_RADIUS, HOLE_RADIUS

COLORS = {"tau_D": "0.15", "tau_R": "tab:red", "tau_HR": "tab:blue", "hole": "0.1"}


def _hole(ax, x: float, y: float = 0.0) -> None:
    ax.add_patch(_circle((x, y), HOLE_RADIUS, fc="0.15", ec="0.1", zorder=1))


def _circle(xy, r, **kw):
    from matplotlib.patches import Circle

    return Circle(xy, r, **kw)


def putts_figure(path: Path, runs: Sequence[dict[str, Any]], first: dict[str, Any], task) -> None:
    """The one-hole case: where each putt stopped, per iteration, on every seed.

    Left: signed distance past the hole (m) of each tracked putt against the putt number, one
    line per seed, filled markers where the ball dropped; the grey band is the hole's width
    (centre +- its radius). Middle: the first seed's stopping points seen from above, measured
    from the ball's start, numbered, with the hole drawn where it is. Right: the putter face's
    speed at impact per putt.
    """
    from matplotlib.ticker import MaxNLocator

    plt = pyplot()
    fig, (a, b, c) = plt.subplots(
        1, 3, figsize=(15, 4.4), gridspec_kw={"width_ratios": [1, 1.3, 1]}
    )
    for r in runs:
        rows = r["one_hole"]["iterations"]
        k = np.arange(1, len(rows) + 1)
        miss = np.array([row["putt"]["miss"] for row in rows])
        drop = np.array([row["putt"]["dropped"] for row in rows])
        line = a.plot(k, miss, "-", lw=1.2, alpha=0.8, label=f"seed {r['seed']}")[0]
        a.scatter(k[~drop], miss[~drop], s=30, facecolors="none", edgecolors=line.get_color())
        a.scatter(k[drop], miss[drop], s=60, color=line.get_color(), zorder=3)
        speed = np.array(
            [
                np.nan if row["putt"]["head_speed"] is None else row["putt"]["head_speed"]
                for row in rows
            ],
            dtype=float,
        )
        c.plot(k, speed, "o-", color=line.get_color(), ms=4, lw=1.2)
    a.axhspan(
        -HOLE_RADIUS,
        HOLE_RADIUS,
        color="0.85",
        zorder=0,
        label=f"inside the hole (within {100 * HOLE_RADIUS:.1f} cm of its centre)",
    )
    a.axhline(0, color="0.3", lw=0.8)
    a.set_xlabel("putt (tracked run); 1 = before the demonstration")
    a.set_ylabel("stopped past the hole (m); < 0 short")
    a.set_title(f"one hole at {first['distance']:.2f} m: filled = dropped")
    a.legend(fontsize=7, loc="lower right")
    a.grid(alpha=0.3)
    x0 = task.ball_start[0]  # distances along the line are measured from the ball's start
    hole_x = first["distance"]
    _hole(b, hole_x)
    b.scatter([0], [0], s=40, color="white", edgecolors="k", zorder=3, label="ball's start")
    b.scatter([], [], s=80, color="0.15", label=f"the hole, {hole_x:.2f} m from the ball")
    for row in first["iterations"]:
        p = row["putt"]
        x, y = p["stop"][0] - x0, p["stop"][1]
        colour = "tab:green" if p["dropped"] else "tab:red"
        b.add_patch(_circle((x, y), BALL_RADIUS, fc=colour, ec="k", zorder=4, alpha=0.8))
        b.annotate(
            str(row["index"] + 1),
            (x, y),
            textcoords="offset points",
            xytext=(0, 8),
            ha="center",
            fontsize=8,
        )
    b.set_xlim(-0.1, hole_x + 0.6)
    b.set_ylim(-0.25, 0.25)
    b.set_aspect("equal")
    b.legend(fontsize=7, loc="upper left", ncol=2)
    b.set_xlabel("distance from the ball's start along the line (m)")
    b.set_ylabel("y (m)")
    b.set_title(f"seed {runs[0]['seed']}: where each putt stopped (green = dropped)")
    b.grid(alpha=0.3)
    c.set_xlabel("putt (tracked run)")
    c.set_ylabel("putter face speed at impact (m/s)")
    for ax in (a, c):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    c.set_title("the person's pushes speed the swing up")
    c.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def swing_figure(path: Path, result, task, distance: float) -> None:
    """Fig. 8 for the putt: the shoulder joint and the face's speed, per refinement iteration.

    Upper row: the shoulder angle of ``tau_D``, ``tau_R`` (tracking) and ``tau_HR`` (the pushed
    replay); lower row: the putter face's speed along the line in the tracked run and the replay,
    with the impact time.
    """
    plt = pyplot()
    its = list(result.iterations)
    k = len(its)
    fig, axes = plt.subplots(2, k, figsize=(3.6 * k, 6.2), sharex=True, squeeze=False)
    for i, it in enumerate(its):
        a, b = axes[0, i], axes[1, i]
        t = it.tau_desired.times
        o = task.outcome(distance, it.tracked)
        a.plot(
            t,
            it.tau_desired.positions[:, 0],
            "--",
            color=COLORS["tau_D"],
            lw=1.5,
            label=r"$\tau_D$",
        )
        a.plot(
            t, it.tracked.trajectory.positions[:, 0], color=COLORS["tau_R"], lw=2, label=r"$\tau_R$"
        )
        fv = np.asarray(it.tracked.extras["putter_face_vel"])[:, 0]
        b.plot(t, fv, color=COLORS["tau_R"], lw=2, label="tracked")
        if it.replayed is not None:
            a.plot(
                t,
                it.replayed.trajectory.positions[:, 0],
                color=COLORS["tau_HR"],
                lw=2,
                label=r"$\tau_{HR}$ (pushed)",
            )
            b.plot(
                t,
                np.asarray(it.replayed.extras["putter_face_vel"])[:, 0],
                color=COLORS["tau_HR"],
                lw=2,
                label="replay, pushed",
            )
        if np.isfinite(o.impact_time):
            b.axvline(o.impact_time, color="0.5", lw=0.8, ls=":")
        side = "short" if o.miss < 0 else "long"
        what = "dropped" if o.dropped else f"{side} {abs(o.miss):.2f} m"
        if it.index == 0:
            what = "holds still; demonstration next"
        a.set_title(f"putt {it.index + 1}: {what}", fontsize=10)
        a.grid(alpha=0.3)
        b.grid(alpha=0.3)
        b.set_xlabel("time (s)")
        if i == 0:
            a.set_ylabel("shoulder (rad)")
            b.set_ylabel("face speed along the line (m/s)")
        if i == min(1, k - 1):
            a.legend(fontsize=8, loc="best")
            b.legend(fontsize=8, loc="best")
    fig.suptitle(f"refinement of the putt, hole at {distance:.2f} m (cf. Fig. 8)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def distance_figure(
    path: Path, runs: Sequence[dict[str, Any]], first: dict[str, Any], taught_range
) -> None:
    """The hole distance as the context.

    Left: the pace (roll with no hole in the way) of the putts at unseen distances against the
    distance, all seeds; filled = sunk. A putt drops when its pace reaches about the hole's front
    edge and it does not arrive too fast. Right: the first seed's taught distances with their
    number of refinements and the unseen ones.
    """
    plt = pyplot()
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.6))
    lo, hi = taught_range
    xs = np.linspace(lo - 0.05, hi + 0.05, 2)
    a.plot(xs, xs - HOLE_RADIUS, color="0.3", lw=1, ls="--", label="pace = distance - hole radius")
    a.plot(xs, xs, color="0.6", lw=1, label="pace = distance")
    for r in runs:
        u = r["distance"]["unseen"]
        d = np.array([t["distance"] for t in u])
        p = np.array([t["pace"] for t in u])
        s = np.array([t["dropped"] for t in u])
        pts = a.scatter(d[s], p[s], s=40, label=f"seed {r['seed']}: {int(s.sum())}/{len(u)} sunk")
        a.scatter(d[~s], p[~s], s=40, facecolors="none", edgecolors=pts.get_facecolor())
    a.axvspan(lo, hi, color="0.93", zorder=0, label=f"taught range ({lo:.2f}-{hi:.2f} m)")
    a.set_xlabel("hole distance (m), unseen")
    a.set_ylabel("pace of the inferred putt (m)")
    a.set_title("unseen distances, no refinement (filled = sunk)")
    a.legend(fontsize=7)
    a.grid(alpha=0.3)
    taught = first["taught"]
    td = [t["distance"] for t in taught]
    tp = [t["final_pace"] for t in taught]
    b.scatter(td, tp, marker="s", s=60, color="k", label="taught (final stroke)")
    for t in taught:
        how = "no experience" if t["from_no_experience"] else "inferred"
        b.annotate(
            f"{how}, {t['refinements']} refinement" + ("" if t["refinements"] == 1 else "s"),
            (t["distance"], t["final_pace"]),
            textcoords="offset points",
            xytext=(6, -12),
            fontsize=8,
        )
    u = first["unseen"]
    b.scatter(
        [t["distance"] for t in u],
        [t["pace"] for t in u],
        s=40,
        color="tab:blue",
        label="unseen (no refinement)",
    )
    b.plot(xs, xs, color="0.6", lw=1)
    b.set_xlabel("hole distance (m)")
    b.set_ylabel("pace (m)")
    b.set_title(f"seed {runs[0]['seed']}: what was taught and what was inferred")
    b.legend(fontsize=8)
    b.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
