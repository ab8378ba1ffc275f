"""``incremp suite [NAME]``: list the scenarios, or teach one with its simulated person.

Everything comes from :mod:`incremp.suite` (robot, task, teacher, model) and is taught by
:class:`~incremp.teaching.session.TeachingSession` (Algorithm 1), the same parts and loop the
experiments and the console use::

    incremp suite                       # the scenarios, their contexts and bounds
    incremp suite particle --contexts 5 --seed 3 --store skills.db
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from incremp import suite
from incremp.progress import add_argument as progress_flags
from incremp.progress import progress
from incremp.tasks.golf import GolfTask
from incremp.teaching.session import TeachingSession


def add_parser(sub) -> None:
    """Register ``suite``."""
    p = sub.add_parser(
        "suite",
        help="list the scenarios (robot + task + person + model) or teach one",
        description="Without NAME: list the scenarios of incremp.suite with their contexts. "
        "With NAME: teach --contexts contexts drawn uniformly inside the task's bounds with the "
        "scenario's simulated person (Algorithm 1) and print each context's scores.",
    )
    p.add_argument("name", nargs="?", default=None,
                   help=f"scenario: one of {', '.join(suite.names())}")
    p.add_argument("--contexts", type=int, default=3, help="contexts to teach (default: 3)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument("--max-iterations", type=int, default=8,
                   help="refinement replays per context at most (default: 8)")
    p.add_argument("--store", default=None, help="record everything in this skill store file")
    progress_flags(p)
    p.set_defaults(func=_run)


def _list() -> int:
    for name in suite.names():
        task = suite.task(name)
        bounds = np.asarray(task.context_bounds)
        ctx = ", ".join(
            f"{n} in [{lo:g}, {hi:g}]{(' ' + u) if u else ''}"
            for n, (lo, hi), u in zip(task.context_names, bounds, task.context_units, strict=True)
        )
        print(f"{name:14s} {type(task).__name__:13s} {ctx}")
    return 0


def _run(args: argparse.Namespace) -> int:
    if args.name is None:
        return _list()
    if args.contexts < 1:
        raise ValueError(f"--contexts must be >= 1, got {args.contexts}")
    scenario = suite.load(args.name, seed=args.seed)  # unknown names fail with the valid ones
    task, robot = scenario.task, scenario.robot
    session = TeachingSession(
        scenario.model, robot, scenario.teacher, n_steps=scenario.n_steps,
        alpha=scenario.alpha, max_iterations=args.max_iterations, task=task,
    )
    recorder = None
    if args.store:
        from incremp.store.recorder import StoreRecorder

        recorder = StoreRecorder.attach(session, args.store, f"{args.name}-seed{args.seed}",
                                        if_exists="new")
    bounds = np.asarray(task.context_bounds)
    rng = np.random.default_rng([args.seed, 2])
    contexts = rng.uniform(bounds[:, 0], bounds[:, 1], size=(args.contexts, bounds.shape[0]))
    try:
        for c in progress(contexts, desc=f"{args.name} contexts", enabled=args.progress):
            if isinstance(task, GolfTask):  # the hole of the scene is the context
                task.place_hole(robot, c)
            record = session.teach(c)
            first = task.score(record.context, record.first_execution)
            final = task.score(record.context, record.refinement.iterations[-1].tracked)
            print(
                f"context {np.round(record.context, 4).tolist()}: first {first.name} "
                f"{first.value:.4g} {first.units} ({'ok' if first.success else 'miss'}), "
                f"final {final.value:.4g} ({'ok' if final.success else 'miss'}), "
                f"{record.n_refinements} refinement(s), stopped by {record.refinement.stopped_by}"
            )
    finally:
        if recorder is not None:
            recorder.close()
            print(f"recorded skill {recorder.name!r} in {args.store}", file=sys.stderr)
    return 0
