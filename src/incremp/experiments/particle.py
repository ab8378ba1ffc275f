"""Sec. IV-A reproduced: the 2D particle taught nine contexts in a row (Figs. 3-6).

Protocol (the paper's, with a simulated person):

* an untrained :class:`~incremp.core.contextual.ContextualProMP` with a predefined prior: the zero
  trajectory (``y = 0``) for the context ``[0, 0]``, with :data:`PRIOR` settings;
* nine contexts in a row. The first is ``[10, 10]``, 10 units from the prior at both via points, so
  its first execution has MSE 100 as in the paper. The other eight are drawn from
  :func:`draw_contexts`: ``y1, y2 ~ Uniform(-CONTEXT_RANGE, CONTEXT_RANGE)`` from the seed's
  generator, not picked;
* for each context: the robot executes the inferred trajectory once (its MSE, eq. 21, is the
  "first execution MSE" of Fig. 6), the simulated person refines until satisfied, the model is
  updated (eqs. 4, 18-20).

``run`` repeats this over ``seeds`` seeds (each seed draws its own contexts and perception errors)
and checks the paper's claims; see ``docs/particle.md`` for what the model does at context 3.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from incremp import suite
from incremp.core.contextual import ContextualProMP
from incremp.experiments.runner import DEFAULT_EXECUTOR, recording, run_seeds, write_results
from incremp.robots.particle import Particle
from incremp.tasks.particle import CONTEXT_RANGE, mse
from incremp.teaching.protocols import Trajectory
from incremp.teaching.session import ContextRecord, TeachingSession

#: seeds ``incremp reproduce particle`` runs by default (its claims are checked over these)
DEFAULT_SEEDS = 10

#: number of contexts taught in a row (Fig. 5)
N_CONTEXTS = 9
#: the first context, 10 units from the zero prior at both via points
FIRST_CONTEXT = (10.0, 10.0)
#: the predefined prior of Algorithm 1 ("initialize ... with predefined values")
#: (one pseudo-demonstration; :data:`incremp.suite.PRIORS` ``["particle"]``)
PRIOR = suite.PRIORS["particle"].settings()
N_BASIS = suite.PRIORS["particle"].n_basis  # the paper's N
NOISE_VAR = suite.PRIORS["particle"].noise_var  # sigma^2 of eq. 2 (units^2)
MAX_ITERATIONS = 8


def draw_contexts(rng: np.random.Generator, n: int = N_CONTEXTS) -> np.ndarray:
    """The first context, then ``n - 1`` drawn from ``U(-CONTEXT_RANGE, CONTEXT_RANGE)^2``."""
    rest = rng.uniform(-CONTEXT_RANGE, CONTEXT_RANGE, size=(n - 1, 2))
    return np.vstack([np.asarray(FIRST_CONTEXT)[None], rest])


def make_model(robot: Particle) -> ContextualProMP:
    """The untrained model with the experiment's prior (:func:`incremp.suite.make_model`)."""
    zero = np.column_stack([robot.x(), np.zeros(robot.n_steps)])
    return suite.make_model("particle", Trajectory(zero, robot.dt))


def _bands(model: ContextualProMP, n_steps: int, context=None) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std of y under the prior p(tau) (or the posterior p(tau | c))."""
    if context is None:  # p(tau) of eqs. 7-9 under the current joint's weight marginal
        dist = model.trajectory_prior(n_steps)
    else:
        dist = model.predict(context, n_steps=n_steps)
    return np.asarray(dist.mean)[:, 1], np.asarray(dist.std)[:, 1]


def run_seed(seed: int, *, store: str | None = None, keep: bool = False) -> dict[str, Any]:
    """One full run of the protocol with ``seed``; returns its figures and arrays.

    With ``store`` (a skill-store path) every context is recorded there as skill
    ``particle-seed<seed>`` (a new skill if the name is taken).
    """
    rng = np.random.default_rng(seed)
    scenario = suite.load("particle", seed=seed)
    robot = scenario.robot
    contexts = draw_contexts(rng)
    session = TeachingSession(
        scenario.model,
        robot,
        scenario.teacher,
        n_steps=scenario.n_steps,
        alpha=scenario.alpha,
        max_iterations=MAX_ITERATIONS,
        task=scenario.task,
    )
    records: list[ContextRecord] = []
    priors, posteriors = [], []
    with recording(store, f"particle-seed{seed}", session, scene="particle"):
        for c in contexts:
            if keep:
                priors.append(_bands(session.model, robot.n_steps))
                posteriors.append(_bands(session.model, robot.n_steps, c))
            records.append(session.teach(c))
    first_mse = [mse(r.first_execution.trajectory.positions, r.context) for r in records]
    final_mse = [
        mse(r.refinement.iterations[-1].tracked.trajectory.positions, r.context) for r in records
    ]
    out: dict[str, Any] = {
        "seed": seed,
        "contexts": contexts.tolist(),
        "first_execution_mse": first_mse,
        "final_mse": final_mse,
        "refinement_iterations": [r.n_refinements for r in records],
        "stopped_by": [r.refinement.stopped_by for r in records],
        "novelty": [r.novelty for r in records],
    }
    if keep:
        out["_records"] = records
        out["_priors"] = priors
        out["_posteriors"] = posteriors
        out["_model"] = session.model
        out["_robot"] = robot
    return out


def _checks(runs: list[dict[str, Any]]) -> tuple[dict[str, bool], dict[str, Any]]:
    m = np.array([r["first_execution_mse"] for r in runs])  # (seeds, 9)
    it = np.array([r["refinement_iterations"] for r in runs])
    later = m[:, 3:]
    summary = {
        "n_seeds": len(runs),
        "first_context_mse": {
            "mean": float(m[:, 0].mean()),
            "min": float(m[:, 0].min()),
            "max": float(m[:, 0].max()),
        },
        "context_2_mse": {"mean": float(m[:, 1].mean()), "median": float(np.median(m[:, 1]))},
        "context_3_mse": {
            "mean": float(m[:, 2].mean()),
            "median": float(np.median(m[:, 2])),
            "max": float(m[:, 2].max()),
        },
        "contexts_4_9_mse": {
            "mean": float(later.mean()),
            "max": float(later.max()),
            "std": float(later.std()),
        },
        "contexts_4_9_refinements_mean": float(it[:, 3:].mean()),
        "refinements_per_context_mean": it.mean(axis=0).tolist(),
        "first_execution_mse_mean": m.mean(axis=0).tolist(),
        "first_execution_mse_std": m.std(axis=0).tolist(),
    }
    checks = {
        "first context MSE = 100 within 1% (paper: 100)": bool(
            np.all(np.abs(m[:, 0] - 100) <= 1.0)
        ),
        "contexts 4-9: mean first-execution MSE <= 1.0": bool(later.mean() <= 1.0),
        "contexts 4-9: no first-execution MSE above 5": bool(later.max() <= 5.0),
        "contexts 4-9: <= 1 refinement iteration on average": bool(it[:, 3:].mean() <= 1.0),
    }
    return checks, summary


def _figures(out: Path, first: dict[str, Any], runs: list[dict[str, Any]]) -> list[str]:
    from incremp.plots import particle as plots

    records: list[ContextRecord] = first["_records"]
    robot: Particle = first["_robot"]
    x = robot.x()
    it0 = next(
        (it for it in records[0].refinement.iterations if it.replayed is not None),
        records[0].refinement.iterations[0],
    )
    tau_HR = (it0.replayed or it0.tracked).trajectory.positions
    plots.fig3(
        out / "fig3.png",
        records[0].context,
        it0.tau_desired.positions,
        it0.tracked.trajectory.positions,
        tau_HR,
        it0.tau_desired_next.positions if it0.updated else None,
    )
    taught = [r.refinement.iterations[-1].tracked.trajectory.positions for r in records[:2]]
    plots.fig4(
        out / "fig4.png",
        x,
        taught,
        [r.context for r in records[:2]],
        first["_priors"][2],
        first["_posteriors"][2],
        records[2].context,
    )
    plots.fig5(
        out / "fig5.png", x, first["_priors"], first["_posteriors"], [r.context for r in records]
    )
    plots.fig6(
        out / "fig6.png",
        np.array([r["first_execution_mse"] for r in runs]),  # every seed run
        [r["seed"] for r in runs],
    )
    return ["fig3.png", "fig4.png", "fig5.png", "fig6.png"]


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
    """Run the experiment over ``seeds`` seeds starting at ``seed``; write figures and results.json.

    Args:
        out: output folder (created).
        seed: the first seed; the figures show this one.
        seeds: how many seeds (``seed, seed + 1, ...``).
        store: optional skill-store path; every context of the first seed is recorded there as
            skill ``particle-seed<seed>``.
        progress: progress bar on stderr (``None``: only on a terminal).
        executor: ``"serial"``, ``"pool"`` (default: a process pool over the cores) or ``"ray"``
            (:func:`~incremp.experiments.runner.run_seeds`).
        workers: worker processes (default: the cores).
        address: a Ray cluster's address (default: a local Ray started on demand).

    Returns:
        ``{"checks": ..., "summary": ..., "runs": [...]}`` as written to ``results.json``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sweep = run_seeds(
        run_seed, seed, seeds, store=store, executor=executor, workers=workers, address=address,
        progress=progress, desc="particle seeds",
    )
    first, runs = sweep.first, sweep.runs
    figures = _figures(out, first, runs)
    first["_model"].save(out / "model.npz")
    checks, summary = _checks(runs)
    results = {
        "experiment": "particle",
        "seed": seed,
        "seeds": [seed + k for k in range(seeds)],
        "contexts": runs[0]["contexts"],
        "first_execution_mse": runs[0]["first_execution_mse"],
        "refinement_iterations": runs[0]["refinement_iterations"],
        "summary": summary,
        "checks": checks,
        "settings": {
            "prior": PRIOR,
            "n_basis": N_BASIS,
            "noise_var": NOISE_VAR,
            "context_range": CONTEXT_RANGE,
            "max_iterations": MAX_ITERATIONS,
            "alpha": 1.0,
        },
        "figures": figures,
        "runs": runs,
    }
    write_results(out, results, sweep)
    return results
