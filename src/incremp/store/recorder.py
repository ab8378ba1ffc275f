"""Record a teaching session into the store, one committed transaction per step.

:class:`StoreRecorder` is a :class:`~incremp.teaching.session.SessionListener`. Each callback is
its own transaction:

- ``on_context_start`` -> a new demonstration row (context, the inferred ``tau_D``);
- ``on_iteration``    -> one iteration row (``tau_D``, ``tau_R``, ``u_R``, ``tau_HR``, ..., and the
  task's score of the tracked run when the recorder was given the task);
- ``on_update``       -> the demonstration's weights and final ``tau_D`` plus the model's new
  snapshot, together.

So a process killed at any moment leaves every iteration whose callback returned, and a head
snapshot that is exactly the prior plus every committed demonstration. A demonstration whose
update never committed stays in the store as *incomplete* (its iterations are kept; the model
never held it), unless :meth:`StoreRecorder.discard` marks it discarded (the console's Discard).

Experiments and the web app use :func:`recorder_for`::

    recorder = recorder_for(args.store, "particle-seed0", model, robot="particle", teacher=teacher)
    session = TeachingSession(model, robot, teacher, n_steps=n, listener=recorder)
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from incremp.core.model import ContextualModel
from incremp.errors import StoreError
from incremp.store import models
from incremp.store.skills import SkillStore
from incremp.teaching.protocols import Score, Task

log = logging.getLogger(__name__)

#: What :class:`StoreRecorder` does when the skill exists already.
IF_EXISTS = ("continue", "new", "error")


def describe(teacher: Any) -> str:
    """One-line description of a teacher: its class and, if it has ``describe()``, its settings."""
    if teacher is None:
        return ""
    if isinstance(teacher, str):
        return teacher
    text = type(teacher).__name__
    describe_fn = getattr(teacher, "describe", None)
    if callable(describe_fn):
        try:
            text += " " + models.dumps(describe_fn())
        except (TypeError, ValueError):
            pass
    return text


class StoreRecorder:
    """A session listener that writes everything it hears to a skill store.

    Args:
        store: an open :class:`~incremp.store.skills.SkillStore`, or a path to open (then the
            recorder owns it and :meth:`close` closes it).
        name: the skill to record into.
        model: the session's model, in the state it has *before* teaching starts: it becomes
            the skill's prior snapshot. If ``None``, the recorder learns the model only at the
            first update; it then keeps the first demonstration in memory until that update and
            reconstructs the prior as ``model - [w; c]`` (``remove_weights``), so a crash during
            the first context loses that context. Pass the model whenever you have it.
        robot: robot name kept with a new skill.
        teacher: the teacher (or a description) kept with every demonstration.
        alpha: step size of eq. 1 kept with every demonstration and iteration.
        settings: extra JSON settings kept with a new skill.
        if_exists: when the skill exists: ``"continue"`` (its head model must equal ``model``,
            then teaching continues it), ``"new"`` (record into ``name-2``, ``name-3``, ...), or
            ``"error"``.
        merge: when another writer moved the skill's head during a demonstration, add this
            demonstration to the new head (a ``merge`` snapshot, see
            :meth:`~incremp.store.skills.SkillStore.commit_update`) and make the session's new
            model that merged model (updated in place), instead of refusing the update.
        task: a :class:`~incremp.teaching.protocols.Task`; every iteration is stored with
            ``task.score(context, iteration.tracked)`` (eq. 21's MSE for the particle, the
            distance and success for the arm's tasks). A score that cannot be computed is
            logged and stored as none; teaching goes on.

    Attributes:
        name: the skill actually recorded into (``None`` until known in the deferred mode).
        head_id: the snapshot the session's model is at.
        demonstration_id: the demonstration being taught (``None`` between contexts).
        pending: the update whose commit was refused because the head moved (see
            :meth:`merge_pending`), else ``None``.
    """

    def __init__(
        self,
        store: SkillStore | str | Path,
        name: str,
        model: ContextualModel | None = None,
        *,
        robot: str = "",
        teacher: Any = None,
        alpha: float | None = None,
        settings: dict[str, Any] | None = None,
        if_exists: str = "continue",
        merge: bool = False,
        task: Task | None = None,
    ):
        self.merge = bool(merge)
        self.task = task
        if if_exists not in IF_EXISTS:
            raise ValueError(f"unknown if_exists {if_exists!r}; valid: {', '.join(IF_EXISTS)}")
        self._owns = not isinstance(store, SkillStore)
        self.store = SkillStore(store) if self._owns else store
        self.teacher = describe(teacher)
        self.alpha = alpha
        self.demonstration_id: int | None = None
        self.head_id: int | None = None
        #: ``(demonstration_id, weights, model)`` of an update whose commit was refused.
        self.pending: tuple[int, Any, Any] | None = None
        self._pending_head: int | None = None  # the head the pending update was computed on
        self._requested = name
        self._robot = robot
        self._settings = settings
        self._if_exists = if_exists
        self._pending: list[tuple[str, tuple]] | None = None  # deferred mode: the first context
        self.name: str | None = None
        if model is None:
            self._pending = []
            return
        try:
            with self.store.transaction():
                self.name = self._start(model, tolerance=1e-12)
                self.head_id = self.store.skill(self.name).head_id
        except BaseException:
            self.close()
            raise

    def _start(self, model: ContextualModel, *, tolerance: float, note: str = "") -> str:
        store, name = self.store, self._requested
        if not store.has_skill(name):
            store.create_skill(name, model, robot=self._robot, settings=self._settings, note=note)
            return name
        if self._if_exists == "error":
            raise StoreError(f"a skill named {name!r} already exists in {store.path}")
        if self._if_exists == "new":
            k = 2
            while store.has_skill(f"{name}-{k}"):
                k += 1
            store.create_skill(
                f"{name}-{k}", model, robot=self._robot, settings=self._settings, note=note
            )
            return f"{name}-{k}"
        head = store.head(name)
        diff = models.state_difference(models.state_of(model), store.state(head.id))
        if not diff <= tolerance:
            raise StoreError(
                f"the model differs from the current model of skill {name!r} (relative difference "
                f"{diff:.3g}); continue from store.model({name!r}) or record under a new name"
            )
        return name

    @classmethod
    def for_path(cls, path: str | Path, name: str, **kwargs: Any) -> StoreRecorder:
        """A recorder that opens (and on :meth:`close` closes) the store at ``path``.

        ``kwargs`` as for the constructor (``model=...`` recommended); ``if_exists`` defaults
        to ``"new"`` so that running an experiment twice into one store keeps both runs.
        """
        kwargs.setdefault("if_exists", "new")
        return cls(path, name, **kwargs)

    @classmethod
    def attach(
        cls, session: Any, store: SkillStore | str | Path, name: str, **kwargs
    ) -> StoreRecorder:
        """A recorder for ``session``'s model, teacher, alpha and task, set as its listener."""
        kwargs.setdefault("teacher", getattr(session, "teacher", None))
        kwargs.setdefault("alpha", getattr(session, "alpha", None))
        kwargs.setdefault("robot", type(getattr(session, "robot", None)).__name__.lower())
        kwargs.setdefault("task", getattr(session, "task", None))
        recorder = cls(store, name, session.model, **kwargs)
        session.listener = recorder
        return recorder

    # -- SessionListener -----------------------------------------------------------------------

    def on_context_start(self, context, tau_inferred) -> None:
        """Write a new demonstration row."""
        if self._pending is not None:
            self._pending = [("start", (np.array(context, dtype=float), tau_inferred))]
            self.demonstration_id = -1
            return
        self.demonstration_id = self.store.begin_demonstration(
            self.name, context, tau_inferred, teacher=self.teacher, alpha=self.alpha
        )

    def on_context_resume(self, context, resume) -> None:
        """Continue the interrupted demonstration ``resume.demonstration_id`` (nothing written)."""
        self.demonstration_id = int(resume.demonstration_id)

    def on_iteration(self, context, iteration) -> None:
        """Write one iteration row."""
        if self.demonstration_id is None:
            raise StoreError("on_iteration before on_context_start")
        if self._pending is not None:
            self._pending.append(("iteration", (iteration,)))
            return
        self.store.add_iteration(
            self.demonstration_id, iteration, alpha=self.alpha, score=self.score(context, iteration)
        )

    def score(self, context, iteration) -> Score | None:
        """The task's :class:`~incremp.teaching.protocols.Score` of the iteration's tracked run.

        ``None`` without a task, or if the task could not score the run (logged).
        """
        if self.task is None:
            return None
        try:
            return self.task.score(np.asarray(context, dtype=float), iteration.tracked)
        except Exception:
            log.exception("the task %s could not score iteration %d", self.task, iteration.index)
            return None

    def discard(self) -> int | None:
        """Mark the demonstration being taught as discarded; returns its id (``None``: none).

        The person threw the context away (the console's Discard): its iterations stay in the
        store, marked, and it is never resumed, committed or exported.
        """
        demo, self.demonstration_id = self.demonstration_id, None
        if self._pending is not None:  # deferred mode: nothing was written yet
            self._pending = []
            return None
        if demo is None:
            return None
        self.store.discard_demonstration(demo)
        return demo

    def on_update(self, context, weights, model) -> None:
        """Write the demonstration's weights and the model's new snapshot (one transaction)."""
        if self.demonstration_id is None:
            raise StoreError("on_update before on_context_start")
        w = np.array(weights, dtype=float)
        if self._pending is not None:
            self._flush_first(context, w, model)
            return
        try:
            snap = self.store.commit_update(
                self.demonstration_id, w, model, expected_head=self.head_id, merge=self.merge
            )
        except StoreError:
            self.pending = (self.demonstration_id, w, model.copy())
            self._pending_head = self.head_id  # a reload may move head_id on meanwhile
            raise
        self.pending = None
        if snap.kind == "merge":  # the session goes on from the merged head
            _become(model, self.store.model(snap.skill, snap.id))
        self.head_id = snap.id
        self.demonstration_id = None

    def merge_pending(self) -> tuple[Any, Any]:
        """Merge the update whose commit was just refused into the skill's current head.

        For the person at a console who was told that the skill changed while they taught it:
        their demonstration is added to the new head (a ``merge`` snapshot, see
        :meth:`~incremp.store.skills.SkillStore.commit_update`), also after :attr:`head_id` was
        moved to the new head (a console that reloaded the model): the update is committed
        against the head it was computed on.

        Returns:
            ``(snapshot, model)``: the merge snapshot and its model; make that the session's
            model (``session.model = model``) to go on teaching.

        Raises:
            StoreError: no refused update is pending.
        """
        if self.pending is None:
            raise StoreError("no refused update to merge (the last update was committed)")
        demo, w, model = self.pending
        snap = self.store.commit_update(
            demo, w, model, expected_head=self._pending_head, merge=True
        )
        if snap.kind == "merge":
            model = self.store.model(self.name, snap.id)
        self.pending, self.head_id, self.demonstration_id = None, snap.id, None
        return snap, model

    def _flush_first(self, context, w, model) -> None:
        """Deferred mode: write the skill, its reconstructed prior and the first context."""
        prior = model.copy()
        prior.remove_weights(w, np.asarray(context, dtype=float))
        pending, self._pending = self._pending, None
        with self.store.transaction():
            self.name = self._start(
                prior,
                tolerance=1e-9,
                note="prior reconstructed as the first update minus its demonstration",
            )
            self.head_id = self.store.skill(self.name).head_id
            for kind, payload in pending:
                if kind == "start":
                    self.on_context_start(*payload)
                else:
                    self.on_iteration(context, *payload)
            self.on_update(context, w, model)

    # -- life cycle ----------------------------------------------------------------------------

    def close(self) -> None:
        """Close the store if the recorder opened it."""
        if self._owns and getattr(self, "store", None) is not None:
            self.store.close()

    def __enter__(self) -> StoreRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"StoreRecorder({str(self.store.path)!r}, {self.name!r}, head={self.head_id})"


def _become(model: ContextualModel, other: ContextualModel) -> None:
    """Make ``model`` (the object the session is about to adopt) hold ``other``'s state."""
    if type(model) is not type(other):
        raise StoreError(f"cannot merge a {type(other).__name__} into a {type(model).__name__}")
    state = vars(other)
    vars(model).clear()
    vars(model).update(state)


def recorder_for(
    store: str | Path | SkillStore | None,
    name: str,
    model: ContextualModel | None,
    *,
    robot: str = "",
    teacher: Any = None,
    alpha: float | None = None,
    settings: dict[str, Any] | None = None,
    if_exists: str = "new",
    merge: bool = False,
    task: Task | None = None,
) -> StoreRecorder | None:
    """A :class:`StoreRecorder` for an experiment's ``--store PATH``, or ``None`` without one.

    By default a skill that exists already is not continued: the run records into ``name-2``,
    ``name-3``, ... so that running an experiment twice into one store keeps both runs.
    """
    if store is None or (isinstance(store, str) and not store):
        return None
    return StoreRecorder(
        store,
        name,
        model,
        robot=robot,
        teacher=teacher,
        alpha=alpha,
        settings=settings,
        if_exists=if_exists,
        merge=merge,
        task=task,
    )
