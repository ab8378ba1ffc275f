"""Beyond the paper (Sec. V): a skill whose movement jumps with the context.

The 2D particle of Sec. IV-A with an obstacle between its via points
(:mod:`incremp.tasks.obstacle`): the simulated person passes it on the side with more room, above
when its centre is below the arena's centre line (``y1 + y2 < 0``), below otherwise, so the right
movement flips at the boundary ``y1 + y2 = 0``. The same person teaches two models:

* the paper's single Gaussian ``p(w, c)`` (:class:`~incremp.core.contextual.ContextualProMP`);
* the mixture (:class:`~incremp.core.mixture.ContextualMixture`).

Protocol, for each seed:

1. **teaching**: :data:`N_TRAIN` contexts drawn by :meth:`ObstacleTask.draw_contexts` (mean height
   ``h = (y1 + y2) / 2`` uniform in [-5, 5], rise ``y2 - y1`` uniform in [-2, 2]), each taught
   with Algorithm 1 (infer, refine until the person is satisfied, update the model);
2. **held-out contexts**: the grid :data:`HEIGHTS` x :data:`RISES` (60 contexts, none taught). For
   each, the model's mean trajectory is executed once (**success**: the executed path does not
   touch the obstacle and passes both via points within 0.5), then the same person refines it as
   in teaching, on a copy of the model, and the **refinement iterations** are counted;
3. **a task with one mode** (control): the paper's particle task without the obstacle, taught to
   both models over :data:`N_ONE_MODE` contexts with the paper's keyboard person; the mixture must
   stay at one component and predict what the single Gaussian predicts.

Both models use the same prior (:data:`PRIOR`): the zero trajectory at context 0, with strength
0.1. A strong prior pulls each component of a mixture towards that zero trajectory, which is on
neither side of the obstacle (see ``docs/mixture.md``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from incremp import suite
from incremp.core.contextual import ContextualProMP
from incremp.core.mixture import ContextualMixture
from incremp.experiments.runner import DEFAULT_EXECUTOR, recording, run_seeds, write_results
from incremp.robots.particle import Particle
from incremp.tasks.obstacle import ObstacleTask
from incremp.teaching.protocols import Trajectory
from incremp.teaching.session import ContextRecord, TeachingSession

#: seeds ``incremp reproduce multimodal`` runs by default (its claims are checked over these)
DEFAULT_SEEDS = 10

#: contexts taught per seed
N_TRAIN = 40
#: held-out grid: mean heights of the via points (none exactly on the boundary) ...
HEIGHTS = np.linspace(-4.75, 4.75, 20)
#: ... and rises ``y2 - y1``
RISES = (-1.5, 0.0, 1.5)
#: a held-out context is *at the boundary* when ``|h| <`` this (units)
BOUNDARY_BAND = 0.5
#: the band on both sides of the boundary in which the single Gaussian is checked to fail
NEAR_BAND = 1.5
#: the mixture's consistency threshold (units): twice the largest deviation of one side's
#: demonstrations from their linear fit (measured 0.14-0.35 over seeds 0-9), below half the jump
#: between the sides (about 2.6 at the obstacle)
MODE_DISTANCE = suite.MODE_DISTANCE
#: contexts of the one-mode control (the paper's task, contexts uniform in +-ONE_MODE_RANGE)
N_ONE_MODE = 20
ONE_MODE_RANGE = 5.0
#: the prior shared by both models
PRIOR = suite.PRIORS["obstacle"].settings()
N_BASIS = suite.PRIORS["obstacle"].n_basis
NOISE_VAR = suite.PRIORS["obstacle"].noise_var
MAX_ITERATIONS = 10
MODELS = ("single", "mixture")


def held_out_contexts(task: ObstacleTask | None = None) -> np.ndarray:
    """``(60, 2)`` held-out contexts: the heights :data:`HEIGHTS` at each rise of :data:`RISES`."""
    task = task or suite.task("obstacle")
    h, r = np.meshgrid(HEIGHTS, np.asarray(RISES))
    return task.contexts(h.ravel(), r.ravel())


def make_model(kind: str, robot: Particle) -> ContextualProMP | ContextualMixture:
    """The untrained ``"single"`` Gaussian or ``"mixture"`` (:func:`incremp.suite.make_model`)."""
    zero = np.column_stack([robot.x(), np.zeros(robot.n_steps)])
    return suite.make_model("obstacle", Trajectory(zero, robot.dt), kind=kind)


def _session(model, robot, teacher, listener=None) -> TeachingSession:
    return TeachingSession(
        model,
        robot,
        teacher,
        n_steps=robot.n_steps,
        alpha=1.0,
        max_iterations=MAX_ITERATIONS,
        listener=listener,
    )


def _purity(labels: np.ndarray, sides: np.ndarray) -> float:
    """Fraction of demonstrations whose component's majority side is their own side."""
    good = 0
    for k in np.unique(labels):
        s = sides[labels == k]
        good += max(np.sum(s > 0), np.sum(s < 0))
    return float(good / len(labels)) if len(labels) else 1.0


def _teach(kind: str, seed: int, task, robot, contexts, store: str | None) -> dict[str, Any]:
    scenario = suite.load("obstacle", seed=seed, model=kind)
    model, teacher = scenario.model, scenario.teacher
    session = _session(model, robot, teacher)
    settings = {"experiment": "multimodal", "model": kind}
    with recording(
        store, f"multimodal-{kind}-seed{seed}", session, scene="obstacle", settings=settings
    ):
        records: list[ContextRecord] = [session.teach(c) for c in contexts]
    model = session.model  # the taught model (the session replaces it at every update)
    out: dict[str, Any] = {
        "teaching_refinements": [r.n_refinements for r in records],
        "teaching_stopped_by": [r.refinement.stopped_by for r in records],
        "teaching_first_success": [
            task.success(r.first_execution.trajectory.positions, r.context) for r in records
        ],
        "_model": model,
    }
    if kind == "mixture":
        sides = np.array([task.side(c) for c in contexts])
        out["n_components"] = model.n_components_
        out["labels"] = model.labels_.tolist()
        out["purity"] = _purity(model.labels_, sides)
        out["max_deviation"] = float(model.deviations().max())
    return out


def _held_out(model, seed: int, task, robot, contexts) -> dict[str, Any]:
    success, refinements, stopped, side, collides, via = [], [], [], [], [], []
    for k, c in enumerate(contexts):
        teacher = suite.teacher("obstacle", np.random.default_rng([seed, 2, k]), task=task)
        record = _session(model, robot, teacher).teach(c)  # the session never changes `model`
        tau = record.first_execution.trajectory.positions
        success.append(task.success(tau, c))
        collides.append(task.collides(tau, c))
        via.append(task.via_met(tau, c))
        side.append(task.passed_side(tau, c))
        refinements.append(record.n_refinements)
        stopped.append(record.refinement.stopped_by)
    return {
        "success": success,
        "collides": collides,
        "via_met": via,
        "passed_side": side,
        "refinements": refinements,
        "stopped_by": stopped,
    }


def _one_mode(seed: int, robot) -> dict[str, Any]:
    """The paper's task (no obstacle) taught to both models by the paper's keyboard person."""
    rng = np.random.default_rng([seed, 3])
    contexts = rng.uniform(-ONE_MODE_RANGE, ONE_MODE_RANGE, size=(N_ONE_MODE, 2))
    models = {kind: make_model(kind, robot) for kind in MODELS}
    sessions = {
        kind: _session(m, robot, suite.teacher("particle", np.random.default_rng([seed, 4])))
        for kind, m in models.items()
    }
    components, diffs = [], []
    probe = rng.uniform(-ONE_MODE_RANGE, ONE_MODE_RANGE, size=(5, 2))
    for c in contexts:
        for kind in MODELS:
            sessions[kind].teach(c)
        mixture, single = sessions["mixture"].model, sessions["single"].model
        components.append(mixture.n_components_)
        d = max(
            float(
                np.abs(
                    mixture.predict(p, robot.n_steps).mean
                    - single.predict(p, robot.n_steps).mean
                ).max()
            )
            for p in probe
        )
        diffs.append(d)
    return {"n_components": components, "max_prediction_difference": diffs}


def run_seed(seed: int, *, store: str | None = None, keep: bool = True) -> dict[str, Any]:
    """One full run of the protocol with ``seed``; keys starting with ``_`` hold objects.

    The two models are always kept (``keep`` is accepted for the runner; the objects are small).
    """
    scenario = suite.load("obstacle", seed=seed)  # its robot and task serve every part
    task, robot = scenario.task, scenario.robot
    contexts = task.draw_contexts(np.random.default_rng([seed, 0]), N_TRAIN)
    held = held_out_contexts(task)
    out: dict[str, Any] = {"seed": seed, "contexts": contexts.tolist()}
    for kind in MODELS:
        taught = _teach(kind, seed, task, robot, contexts, store)
        taught.update(_held_out(taught["_model"], seed, task, robot, held))
        out[kind] = taught
    out["one_mode"] = _one_mode(seed, robot)
    return out


def _rate(values: list[bool], mask: np.ndarray) -> float:
    v = np.asarray(values, dtype=float)[mask]
    return float(v.mean()) if v.size else float("nan")


def _summarize(runs: list[dict[str, Any]]) -> tuple[dict[str, bool], dict[str, Any]]:
    task = suite.task("obstacle")
    held = held_out_contexts(task)
    h = np.abs(task.boundary_distance(held))
    at, away, near = h < BOUNDARY_BAND, h >= BOUNDARY_BAND, h < NEAR_BAND
    summary: dict[str, Any] = {"n_seeds": len(runs), "n_train": N_TRAIN, "n_held_out": len(held)}
    for kind in MODELS:
        succ = np.array([r[kind]["success"] for r in runs])  # (seeds, 60)
        refine = np.array([r[kind]["refinements"] for r in runs], dtype=float)
        per_seed_away = [_rate(s, away) for s in succ]
        summary[kind] = {
            "success_all": float(succ.mean()),
            "success_at_boundary": float(succ[:, at].mean()),
            "success_away_from_boundary": float(succ[:, away].mean()),
            "success_away_min_over_seeds": float(min(per_seed_away)),
            "success_within_near_band": float(succ[:, near].mean()),
            "success_outside_near_band": float(succ[:, ~near].mean()),
            "collision_rate": float(np.mean([r[kind]["collides"] for r in runs])),
            "held_out_refinements_mean": float(refine.mean()),
            "held_out_refinements_away_mean": float(refine[:, away].mean()),
            "held_out_refinements_near_mean": float(refine[:, near].mean()),
            "held_out_unsatisfied": int(
                sum(s != "teacher" for r in runs for s in r[kind]["stopped_by"])
            ),
            "teaching_refinements_mean": float(
                np.mean([r[kind]["teaching_refinements"] for r in runs])
            ),
            "success_by_height": succ.reshape(len(runs), len(RISES), len(HEIGHTS))
            .mean(axis=(0, 1))
            .tolist(),
        }
    mix = [r["mixture"] for r in runs]
    summary["mixture"]["n_components"] = [m["n_components"] for m in mix]
    summary["mixture"]["purity_min"] = float(min(m["purity"] for m in mix))
    summary["mixture"]["max_deviation"] = float(max(m["max_deviation"] for m in mix))
    one = [r["one_mode"] for r in runs]
    summary["one_mode"] = {
        "max_components": int(max(max(o["n_components"]) for o in one)),
        "max_prediction_difference": float(max(max(o["max_prediction_difference"]) for o in one)),
    }
    s, m = summary["single"], summary["mixture"]
    checks = {
        f"single Gaussian fails near the boundary: <= 10% success within {NEAR_BAND} of it": s[
            "success_within_near_band"
        ]
        <= 0.10,
        f"mixture succeeds on >= 90% of held-out contexts away from the boundary "
        f"(|h| >= {BOUNDARY_BAND})": m["success_away_from_boundary"] >= 0.90,
        "mixture keeps one component per side (purity >= 95% on every seed)": m["purity_min"]
        >= 0.95,
        "mixture needs fewer held-out refinement iterations than the single Gaussian": m[
            "held_out_refinements_mean"
        ]
        < s["held_out_refinements_mean"],
        "one-mode task: the mixture stays at one component and predicts what the single "
        "Gaussian predicts (max difference <= 1e-9)": summary["one_mode"]["max_components"] == 1
        and summary["one_mode"]["max_prediction_difference"] <= 1e-9,
    }
    return {k: bool(v) for k, v in checks.items()}, summary


def _figure(out: Path, first: dict[str, Any], summary: dict[str, Any]) -> list[str]:
    from incremp.plots import multimodal as plots

    task = suite.task("obstacle")
    robot = Particle()
    models = {kind: first[kind]["_model"] for kind in MODELS}
    examples = task.contexts(np.array([-2.25, -0.25, 0.25, 2.25]), np.array([1.0, 0.0, 0.0, -1.0]))
    panels = []
    for c in examples:
        mix = models["mixture"].predict(c, robot.n_steps)
        panels.append(
            {
                "context": c,
                "single": np.asarray(models["single"].predict(c, robot.n_steps).mean),
                "components": [np.asarray(d.mean) for d in mix.components],
                "posteriors": np.asarray(mix.posteriors),
                "best": int(mix.best),
            }
        )
    h = np.linspace(-5, 5, 201)
    resp = models["mixture"].responsibilities(task.contexts(h, np.zeros_like(h)))
    plots.figure(
        out / "multimodal.png",
        task=task,
        panels=panels,
        heights=HEIGHTS,
        success={kind: summary[kind]["success_by_height"] for kind in MODELS},
        band=BOUNDARY_BAND,
        resp_heights=h,
        responsibilities=np.asarray(resp),
        n_seeds=summary["n_seeds"],
    )
    return ["multimodal.png"]


def run(
    out: Path,
    *,
    seed: int = 0,
    seeds: int = 1,
    store: str | None = None,
    progress: bool | None = None,
    executor: str = DEFAULT_EXECUTOR,
    workers: int | None = None,
    address: str | None = None,
) -> dict[str, Any]:
    """Run the experiment over ``seeds`` seeds from ``seed``; write the figure and results.json.

    Args:
        out: output folder (created).
        seed: the first seed; the figure shows its models.
        seeds: how many seeds (``seed, seed + 1, ...``).
        store: optional skill-store path; the first seed's teaching of both models is recorded
            as skills ``multimodal-single-seed<seed>`` and ``multimodal-mixture-seed<seed>``.
        progress: progress bar on stderr (``None``: only on a terminal).
        executor: ``"serial"``, ``"pool"`` (default: a process pool over the cores) or ``"ray"``
            (:func:`~incremp.experiments.runner.run_seeds`).
        workers: worker processes (default: the cores).
        address: a Ray cluster's address (default: a local Ray started on demand).

    Returns:
        ``{"checks": ..., "summary": ..., "runs": [...], ...}`` as written to ``results.json``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sweep = run_seeds(
        run_seed, seed, seeds, store=store, executor=executor, workers=workers, address=address,
        progress=progress, desc="multimodal seeds",
    )
    first, runs = sweep.first, sweep.runs
    checks, summary = _summarize(runs)
    figures = _figure(out, first, summary)
    first["single"]["_model"].save(out / "single.npz")
    first["mixture"]["_model"].save(out / "mixture.npz")
    results = {
        "experiment": "multimodal",
        "seed": seed,
        "seeds": [seed + k for k in range(seeds)],
        "summary": summary,
        "checks": checks,
        "settings": {
            "prior": PRIOR,
            "n_basis": N_BASIS,
            "noise_var": NOISE_VAR,
            "n_train": N_TRAIN,
            "mode_distance": MODE_DISTANCE,
            "max_iterations": MAX_ITERATIONS,
            "alpha": 1.0,
            "held_out_heights": HEIGHTS.tolist(),
            "held_out_rises": list(RISES),
            "boundary_band": BOUNDARY_BAND,
            "near_band": NEAR_BAND,
            "task": suite.task("obstacle").describe(),
            "n_one_mode": N_ONE_MODE,
        },
        "held_out_contexts": held_out_contexts().tolist(),
        "figures": figures,
        "models": ["single.npz", "mixture.npz"],
        "runs": runs,
    }
    write_results(out, results, sweep)
    return results
