"""The figures of ``incremp reproduce`` and the printed results table.

The figure functions close their figures after saving; these tests keep them open (``plt.close``
is replaced) and look at what was drawn: the seeds of Fig. 6, the labels and legend of Fig. 5,
that Fig. 3's legends cover no curve, the three joints of Fig. 8, where golf's hole is drawn.
"""

from __future__ import annotations

import numpy as np
import pytest

from incremp.plots import golf as golf_plots
from incremp.plots import ladder as ladder_plots
from incremp.plots import particle as particle_plots
from incremp.plots._mpl import pyplot
from incremp.plots.table import table, value_text


@pytest.fixture
def figures(monkeypatch):
    """The figures the plot functions drew (not closed)."""
    plt = pyplot()
    kept = []
    monkeypatch.setattr(plt, "close", lambda fig=None: kept.append(fig))
    yield kept
    monkeypatch.undo()
    plt.close("all")


def _x():
    return np.linspace(0, 5, 101)


def test_fig6_draws_every_seed_with_mean_and_spread(figures, tmp_path):
    rng = np.random.default_rng(0)
    m = np.exp(rng.normal(size=(7, 9)))
    particle_plots.fig6(tmp_path / "f6.png", m, list(range(7)))
    (fig,) = figures
    ax = fig.axes[0]
    grey = [ln for ln in ax.get_lines() if ln.get_alpha() is not None and ln.get_alpha() < 1]
    assert len(grey) == 7  # each seed, faint
    mean = next(ln for ln in ax.get_lines() if ln.get_label().startswith("mean over 7 seeds"))
    assert np.allclose(mean.get_ydata(), m.mean(axis=0))
    assert any("spread" in t.get_text() for t in ax.get_legend().get_texts())
    assert "seeds 0-6" in ax.get_title()


def test_fig5_panels_have_axis_labels_and_a_legend(figures, tmp_path):
    x = _x()
    band = (np.zeros_like(x), np.ones_like(x))
    particle_plots.fig5(tmp_path / "f5.png", x, [band] * 9, [band] * 9, [np.zeros(2)] * 9)
    (fig,) = figures
    axes = np.array(fig.axes).reshape(3, 6)
    assert all(ax.get_xlabel() == "x (units)" for ax in axes[-1])
    assert all(ax.get_ylabel() == "y (units)" for ax in axes[:, 0])
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any("prior" in t for t in labels) and any("posterior" in t for t in labels)
    assert any("via points" in t for t in labels)


def _covered(ax, fig) -> int:
    """How many plotted points of ``ax``'s lines fall inside its legend's box."""
    fig.canvas.draw()
    box = ax.get_legend().get_window_extent()
    n = 0
    for line in ax.get_lines():
        xy = ax.transData.transform(np.column_stack([line.get_xdata(), line.get_ydata()]))
        n += sum(bool(box.contains(px, py)) for px, py in xy)
    return n


def test_fig3_draws_the_update_and_its_legends_cover_no_curve(figures, tmp_path):
    x = _x()
    rise = 10 / (1 + np.exp(-4 * (x - 1)))
    tau_D = np.column_stack([x, np.zeros_like(x)])
    tau_R = np.column_stack([x, 0.1 * np.sin(x)])
    tau_HR = np.column_stack([x, rise])
    nxt = tau_D + (tau_HR - tau_R)
    particle_plots.fig3(tmp_path / "f3.png", [10, 10], tau_D, tau_R, tau_HR, nxt)
    (fig,) = figures
    a, b = fig.axes
    updated = [ln for ln in b.get_lines() if "updated" in ln.get_label()]
    assert len(updated) == 1 and np.allclose(updated[0].get_ydata(), nxt[:, 1])
    for ax in (a, b):
        assert _covered(ax, fig) == 0


def test_fig8_shows_every_moving_joint(figures, tmp_path):
    t = np.linspace(0, 3, 50)
    q = np.column_stack([np.sin(t), np.cos(t), t])
    ee = np.column_stack([t, t, t]) * 0.1
    col = ladder_plots.Fig8Column("it 1", t, q, q + 0.1, q - 0.1, ee, ee, True, 0.02)
    ladder_plots.fig8(tmp_path / "f8.png", [col, col], np.array([0.2, 0.2, 0.2]), 0.03)
    (fig,) = figures
    ylabels = [ax.get_ylabel() for ax in fig.axes if ax.get_ylabel()]
    assert [y for y in ylabels if "(rad)" in y] == ["yaw (rad)", "shoulder (rad)", "elbow (rad)"]
    elbow = next(ax for ax in fig.axes if ax.get_ylabel() == "elbow (rad)")
    assert np.allclose(elbow.get_lines()[0].get_ydata(), q[:, 2])


def test_golf_putts_draw_the_hole_at_its_distance(figures, tmp_path):
    from matplotlib.patches import Circle

    from incremp.tasks.golf import GolfTask

    task = GolfTask()
    start = task.ball_start

    def putt(x, dropped):
        stop = [start[0] + x, 0.0, 0.02]
        return {"miss": x - 1.5, "dropped": dropped, "stop": stop, "head_speed": 1.0}

    iterations = [{"index": k, "putt": putt(x, x == 1.5)} for k, x in enumerate([0.4, 1.1, 1.5])]
    runs = [{"seed": 0, "one_hole": {"iterations": iterations}}]
    first = {"distance": 1.5, "iterations": iterations}
    golf_plots.putts_figure(tmp_path / "p.png", runs, first, task)
    (fig,) = figures
    a, b, c = fig.axes
    holes = [p for p in b.patches if isinstance(p, Circle) and p.get_radius() > 0.03]
    assert [round(h.center[0], 6) for h in holes] == [1.5]
    assert "1.50 m" in a.get_title()
    for ax in (a, c):
        fig.canvas.draw()
        ticks = [t for t in ax.get_xticks() if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
        assert all(float(t).is_integer() for t in ticks), ticks
    band = [t.get_text() for t in a.get_legend().get_texts() if "hole" in t.get_text()]
    assert band and "within" in band[0]  # the shaded band says what it is


def test_results_table_is_short_and_aligned():
    summary = {
        "n_seeds": 5,
        "single": {"success": 0.4833333, "per_height": [0.1] * 20, "only_single": 1},
        "mixture": {"success": 1.0, "per_height": [1.0] * 20},
        "one_mode": {"max_components": 1},
        "per_seed": [[1, 2], [3, 4.5]],
        "flags": [True, True, False],
        "text": "5 / 5",
    }
    lines = table(summary).splitlines()
    assert all(len(line) <= 100 for line in lines)
    header = lines[0].split()
    assert header == ["single", "mixture"]
    success = next(line for line in lines if line.split()[0] == "success")
    assert success.split()[1:] == ["0.4833", "1"]
    assert any(line.split()[0] == "single.only_single" for line in lines)
    assert any(line.split()[0] == "one_mode.max_components" for line in lines)
    assert value_text([[1, 2], [3, 4.5]]) == "2 x 2 values: mean 2.625, 1..4.5"
    assert value_text([True, True, False]) == "[true, true, false]"
    assert value_text([True] * 12) == "12 of 12 true"
    assert value_text(list(range(30))) == "30 values: mean 14.5, 0..29"


def test_multimodal_legends_cover_no_curve(figures, tmp_path):
    """Each panel's curves reach every corner (as a component dipping under the obstacle does)."""
    from incremp.plots import multimodal as multimodal_plots
    from incremp.tasks.obstacle import ObstacleTask

    x = np.linspace(1.0, 5.0, 101)
    low, high = np.column_stack([x, -3.0 + 0 * x]), np.column_stack([x, 3.0 + 0 * x])
    panels = [
        {
            "context": np.array([h, h]),
            "single": np.column_stack([x, np.linspace(-3, 3, x.size)]),
            "components": [low, high],
            "posteriors": [0.5, 0.5],
            "best": 0,
        }
        for h in (-2.0, 0.0, 2.0)
    ]
    heights = np.linspace(-4, 4, 9)
    multimodal_plots.figure(
        tmp_path / "m.png",
        task=ObstacleTask(),
        panels=panels,
        heights=heights,
        success={"single": np.linspace(0, 1, 9), "mixture": np.linspace(1, 0, 9)},
        band=0.5,
        resp_heights=heights,
        responsibilities=np.column_stack([np.linspace(0, 1, 9), np.linspace(1, 0, 9)]),
        n_seeds=2,
    )
    (fig,) = figures
    with_legends = [ax for ax in fig.axes if ax.get_legend() is not None]
    assert len(with_legends) == 5
    for ax in with_legends:
        assert _covered(ax, fig) == 0, ax.get_title()


def test_golf_distance_explains_its_shading(figures, tmp_path):
    unseen = [{"distance": d, "pace": d + 0.05, "dropped": d < 1.8} for d in (1.1, 1.5, 1.9)]
    taught = [
        {"distance": d, "final_pace": d, "from_no_experience": k != 1, "refinements": k}
        for k, d in enumerate((1.0, 1.5, 2.0))
    ]
    runs = [{"seed": 0, "distance": {"unseen": unseen}}]
    golf_plots.distance_figure(
        tmp_path / "d.png", runs, {"taught": taught, "unseen": unseen}, (1.0, 2.0)
    )
    (fig,) = figures
    for ax in fig.axes:
        legend = {t.get_text() for t in ax.get_legend().get_texts()}
        assert ax.patches or ax is fig.axes[1]
        for patch in ax.patches:  # every shaded area is in the legend
            assert patch.get_label() in legend, (patch.get_label(), legend)
    notes = [t.get_text() for t in fig.axes[1].texts]
    assert notes == [
        "no experience, 0 refinements",
        "inferred, 1 refinement",
        "no experience, 2 refinements",
    ]
