"""The skill store: skills, every taught demonstration and iteration, and model snapshots.

A :class:`SkillStore` wraps one SQLite file (see :mod:`incremp.store.db` for the schema and
:mod:`incremp.store.history` for how snapshots link). Every method that writes does so in one
transaction, so a crash leaves either all of a write or none of it.

Typical use::

    from incremp.store import open_store

    with open_store("skills.db") as store:
        store.create_skill("reach", model, robot="particle")   # the prior snapshot
        ...                                                   # a StoreRecorder records teaching
        model = store.model("reach")                          # the current model
        store.undo("reach")                                   # take back the last demonstration
        store.restore("reach", snapshot_id)                   # or go back to any snapshot
"""

from __future__ import annotations

import contextlib
import functools
import json
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from incremp.core.model import ContextualModel
from incremp.errors import StoreError, UnknownNameError
from incremp.store import history, models
from incremp.store.arrays import from_npy, to_npy
from incremp.store.backend import Backend, open_backend
from incremp.store.history import Snapshot
from incremp.teaching.protocols import Score

F = TypeVar("F", bound=Callable[..., Any])

#: The largest relative difference :meth:`SkillStore.verify` accepts between a stored model and
#: the same model rebuilt from the history (same operations in the same order: normally 0).
REBUILD_TOLERANCE = 1e-9
#: Largest ``|value|`` accepted in the weights of a demonstration committed to the store. The
#: robots here work in metres, radians and newtons (weights of order 1 to 1e3); 1e12 leaves room
#: for any unit while the squares in the scatter (eq. 20) stay far from overflow.
MAX_INPUT_MAGNITUDE = 1e12
#: Largest ``|value|`` accepted in any array of a model state written to the store.
MAX_STATE_MAGNITUDE = 1e100


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="microseconds")


def _sqlite_errors(method: F) -> F:
    """Turn database failures inside a store method into one-line :class:`StoreError`s.

    The backend decides the message from the error's code (SQLite's ``sqlite_errorname``, see
    :func:`incremp.store.db.store_error`; PostgreSQL's SQLSTATE), never from its text.
    """

    @functools.wraps(method)
    def wrapper(self: SkillStore, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except self._errors as exc:
            raise self._backend.error(exc) from None

    return wrapper  # type: ignore[return-value]


@dataclass(frozen=True)
class SkillInfo:
    """A skill and a summary of its history.

    Attributes:
        name: unique name.
        robot: the robot it was taught on (free text, e.g. ``"particle"``).
        model_class: short name of the model class (see :data:`incremp.store.models.MODEL_CLASSES`).
        settings: JSON settings: ``"model"`` (the prior's header: basis and model settings) and
            whatever extras the creator gave.
        created: ISO 8601 UTC.
        head_id: the current snapshot.
        n_snapshots: snapshots written so far.
        n_demonstrations: demonstrations whose update was committed.
        n_incomplete: demonstrations started but never committed (e.g. a crash mid-teaching),
            not counting the discarded ones.
        active: ids of the demonstrations held by the current model, in the order they were added.
        n_discarded: demonstrations the person discarded (kept, never added).
        n_imported: samples the current model holds that are in no store demonstration: the
            ``n_samples`` of the root (``prior``) snapshot the head descends from, e.g. a model
            fitted in a script and imported (``skills import MODEL.npz``); 0 for a skill that
            started from an empty prior. They cannot be undone one by one.
    """

    id: int
    name: str
    robot: str
    model_class: str
    settings: dict[str, Any]
    created: str
    head_id: int
    n_snapshots: int
    n_demonstrations: int
    n_incomplete: int
    active: tuple[int, ...]
    n_discarded: int = 0
    n_imported: float = 0.0


@dataclass(frozen=True)
class Demonstration:
    """One taught context.

    Attributes:
        id: row id.
        skill: name of the skill.
        context: ``(n_context,)``.
        tau_inferred: ``(n_steps, n_dims)`` the model's mean for the context before teaching.
        dt: time step of the trajectories.
        teacher: who taught it (free text).
        alpha: step size of eq. 1 used.
        started: ISO 8601 UTC.
        tau_final: the final ``tau_D`` (``None`` until the update was committed).
        weights: ``w_M`` added to the model (``None`` until then).
        finished: ISO 8601 UTC of the update, or ``None``.
        n_iterations: refinement iterations recorded.
        discarded: ISO 8601 UTC of when the person discarded it (the console's Discard: it was
            never committed and never will be), or ``None``.
    """

    id: int
    skill: str
    context: NDArray[np.float64]
    tau_inferred: NDArray[np.float64]
    dt: float | None
    teacher: str
    alpha: float | None
    started: str
    tau_final: NDArray[np.float64] | None
    weights: NDArray[np.float64] | None
    finished: str | None
    n_iterations: int
    discarded: str | None = None

    @property
    def complete(self) -> bool:
        """Whether the demonstration's update was committed."""
        return self.weights is not None

    @property
    def state(self) -> str:
        """``"complete"``, ``"discarded"`` or ``"incomplete"`` (started, neither of the others)."""
        if self.complete:
            return "complete"
        return "discarded" if self.discarded is not None else "incomplete"


@dataclass(frozen=True)
class IterationRecord:
    """One stored refinement iteration (Fig. 2).

    Attributes:
        id: row id.
        demonstration_id: the demonstration it belongs to.
        index: 0-based iteration within the demonstration.
        dt: time step.
        tau_desired: ``tau_D`` tracked in this iteration.
        tau_robot: ``tau_R``.
        u_robot: ``u_R``, in torque convention ``convention``.
        convention: see :data:`incremp.teaching.protocols.CONVENTIONS`.
        tau_human: ``tau_HR`` of the replay, or ``None`` if there was no replay.
        disturbance: the teacher's input at each replay step, or ``None``.
        alpha: step size of eq. 1.
        updated: whether eq. 1 changed ``tau_D``.
        tau_desired_next: ``tau_D`` after the iteration.
        created: ISO 8601 UTC.
        extras: ``{"tracked": {name: array}, "replayed": {name: array}}``.
        score: the task's :class:`~incremp.teaching.protocols.Score` of the tracked run, or
            ``None`` (recorded without a task, or before schema 3).
        projection: what the projection into the joint limits changed: ``{"next": ...}`` for
            eq. 1's ``tau_D``, ``{"start": ...}`` for the first ``tau_D`` of a context (each a
            :meth:`~incremp.teaching.limits.LimitProjection.to_dict`), or ``None``.
    """

    id: int
    demonstration_id: int
    index: int
    dt: float
    tau_desired: NDArray[np.float64]
    tau_robot: NDArray[np.float64]
    u_robot: NDArray[np.float64]
    convention: str
    tau_human: NDArray[np.float64] | None
    disturbance: NDArray[np.float64] | None
    alpha: float | None
    updated: bool
    tau_desired_next: NDArray[np.float64]
    created: str
    extras: dict[str, dict[str, NDArray[np.float64]]] = field(default_factory=dict)
    score: Score | None = None
    projection: dict[str, Any] | None = None

    def to_iteration(self):
        """The same iteration as a :class:`incremp.teaching.refinement.Iteration`."""
        from incremp.teaching.protocols import CommandProfile, Execution, Trajectory
        from incremp.teaching.refinement import Iteration

        commands = CommandProfile(self.u_robot, self.dt, self.convention)
        tracked = Execution(
            Trajectory(self.tau_robot, self.dt), commands, None, self.extras.get("tracked", {})
        )
        replayed = None
        if self.tau_human is not None:
            replayed = Execution(
                Trajectory(self.tau_human, self.dt),
                commands,
                self.disturbance,
                self.extras.get("replayed", {}),
            )
        return Iteration(
            self.index,
            Trajectory(self.tau_desired, self.dt),
            tracked,
            replayed,
            self.updated,
            Trajectory(self.tau_desired_next, self.dt),
        )


@dataclass(frozen=True)
class IterationScore:
    """One iteration's score, without its arrays (:meth:`SkillStore.scores`).

    Attributes:
        index: 0-based iteration within its demonstration.
        updated: whether eq. 1 changed ``tau_D`` in it.
        score: the task's score of the tracked run, or ``None``.
        projection: what the projection into the joint limits changed, or ``None``.
    """

    index: int
    updated: bool
    score: Score | None
    projection: dict[str, Any] | None


@dataclass(frozen=True)
class Incomplete:
    """A demonstration taught but never added to the model; its iterations are in the store.

    Attributes:
        id: the demonstration.
        n_iterations: iterations recorded.
        taught_on: the snapshot that was the skill's head when it started.
        head: the skill's head now.
        accepted: the person accepted its last ``tau_D`` (its last iteration was a tracked run
            without a replay, how the loop ends when the person is satisfied), so only the
            commit is missing (e.g. refused because the skill changed meanwhile).
        resumable: the console resumes it at its next start (it is the skill's newest
            demonstration and started on the current head).
    """

    id: int
    n_iterations: int
    taught_on: int | None
    head: int
    accepted: bool
    resumable: bool

    @property
    def reason(self) -> str:
        """What happened to it, in a line."""
        changed = self.taught_on != self.head
        since = f"the skill changed since (snapshot {self.taught_on} -> {self.head})"
        if self.n_iterations == 0:
            return "started, nothing tracked"
        if self.accepted:
            return "accepted at the console but not recorded: " + (
                since if changed else "the commit failed"
            )
        if self.resumable:
            return "interrupted; the console resumes it at its next start"
        return "interrupted; " + (since if changed else "a newer context was started") + (
            ": the console will not resume it"
        )


def _untracked(name: str, left: Incomplete) -> StoreError:
    """The refusal to accept the interrupted demonstration ``left`` without the flag."""
    return StoreError(
        f"demonstration {left.id} of skill {name!r} was interrupted ({left.reason}): its last "
        f"tau_D is the refinement of iteration {left.n_iterations - 1} (eq. 1), which the robot "
        "never tracked, so nobody saw it run; nothing was committed. Add it anyway with "
        f"'incremp skills accept {name} --demo {left.id} --interrupted' (accept(..., "
        f"interrupted=True)), or set it aside with 'incremp skills discard {name} --demo "
        f"{left.id}' and teach the context again"
    )


def check_update(
    model_class: str,
    weights: NDArray[np.float64] | None,
    header: dict[str, Any],
    arrays: dict[str, NDArray],
    *,
    what: str,
) -> None:
    """Refuse a model state (and the weights that made it) that must not enter the store.

    Checked: ``weights`` finite with ``|w| <=`` :data:`MAX_INPUT_MAGNITUDE`; every numeric array
    of the state finite with ``|x| <=`` :data:`MAX_STATE_MAGNITUDE`; and the state loads back as
    a ``model_class`` (the model's own consistency checks). So a committed head can always be
    loaded, shown and undone.

    Raises:
        StoreError: naming ``what``, the offending array and its largest value.
    """
    refused = f"{what} was refused (nothing was written)"
    if weights is not None:
        w = np.asarray(weights, dtype=float)
        if not np.all(np.isfinite(w)):
            raise StoreError(f"{refused}: its weights are not all finite")
        if w.size and np.max(np.abs(w)) > MAX_INPUT_MAGNITUDE:
            raise StoreError(
                f"{refused}: its weights reach {np.max(np.abs(w)):.3g}, above the store's "
                f"bound {MAX_INPUT_MAGNITUDE:g}"
            )
    for name, a in arrays.items():
        if a.size == 0 or not np.issubdtype(a.dtype, np.number):
            continue
        if not np.all(np.isfinite(a)):
            raise StoreError(f"{refused}: the model's {name} is not finite (it overflowed)")
        peak = float(np.max(np.abs(a)))
        if peak > MAX_STATE_MAGNITUDE:
            raise StoreError(
                f"{refused}: the model's {name} reaches {peak:.3g}, above the store's bound "
                f"{MAX_STATE_MAGNITUDE:g}"
            )
    try:
        models.from_state(model_class, header, arrays)
    except StoreError as exc:
        raise StoreError(f"{refused}: {exc}") from None


def _basis_of(model: ContextualModel) -> tuple[int, int, int, float]:
    """``(n_dims, n_context, n_basis, basis width)``: what the weights of a demonstration mean."""
    return (
        int(model.n_dims), int(model.n_context), int(model.n_basis), float(model.promp.width)
    )


def _check_name(name: str) -> str:
    if not isinstance(name, str) or not name.strip() or name != name.strip():
        raise ValueError(
            f"a skill name must be non-empty text without surrounding spaces, got {name!r}"
        )
    if len(name) > 200 or not name.isprintable():
        raise ValueError(
            "a skill name must be one line of at most 200 printable characters (no control "
            f"characters or terminal escapes), got {name!r}"
        )
    return name


def _score_columns(score: Score | None) -> tuple:
    """``(score, score_success, score_name, score_units)`` of the iterations table."""
    if score is None:
        return (None, None, None, None)
    value = float(score.value)
    return (value if np.isfinite(value) else None, int(bool(score.success)), str(score.name),
            str(score.units))


def _score_of(row: tuple) -> Score | None:
    value, success, name, units = row
    if name is None:
        return None
    return Score(float("nan") if value is None else float(value), bool(success), name, units)


def _projection_json(iteration: Any) -> str | None:
    """``Iteration.kept_inside()`` as JSON (what was kept inside the joint limits), or None."""
    kept = getattr(iteration, "kept_inside", None)
    parts = kept() if callable(kept) else None
    return json.dumps(parts) if parts else None


def _positions(x: Any) -> NDArray[np.float64]:
    """The positions of a Trajectory, or the array itself."""
    return np.asarray(getattr(x, "positions", x), dtype=float)


class SkillStore:
    """One skill store: an SQLite file or a PostgreSQL database.

    Args:
        path: the SQLite file (created with its parent folders if missing and ``create``), or a
            ``postgresql://...`` URL (see :mod:`incremp.store.pg`); any other URL is refused.
        read_only: open for reading only (safe next to a running teaching session).
        create: create the file if it does not exist.

    Raises:
        StoreError: the file is not a store, is damaged, or is from a newer incremp.
    """

    def __init__(self, path: str | Path, *, read_only: bool = False, create: bool = True):
        self.read_only = read_only
        self._backend = open_backend(path, read_only=read_only, create=create)
        self._errors = self._backend.errors
        self._conn: Backend | None = self._backend
        #: The file (SQLite) or the URL without its password (PostgreSQL).
        self.path = self._backend.location
        #: ``"sqlite"`` or ``"postgresql"``.
        self.kind = self._backend.kind
        self._base_column = "base_id" if self._backend.version >= 2 else "NULL"
        v3 = self._backend.version >= 3  # an older store opened read-only is read as it is
        self._v3_iteration_columns = (
            "i.score, i.score_success, i.score_name, i.score_units, i.projection" if v3
            else "NULL, NULL, NULL, NULL, NULL"
        )
        self._discarded_column = "d.discarded" if v3 else "NULL"

    # -- life cycle --------------------------------------------------------------------------

    def close(self) -> None:
        """Close the file or connection (also done by ``with``); idempotent."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def __enter__(self) -> SkillStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"SkillStore({str(self.path)!r}{', read_only=True' if self.read_only else ''})"

    @property
    def conn(self) -> Backend:
        """The open backend (``execute`` with ``?`` placeholders; see :mod:`.backend`)."""
        if self._conn is None:
            raise StoreError(f"the skill store {self.path} is closed")
        return self._conn

    @contextlib.contextmanager
    def transaction(self) -> Iterator[Backend]:
        """One write transaction around several store calls (all of them or none are kept).

        Calls made inside it join it instead of committing on their own.
        """
        if self.read_only:
            raise StoreError(f"the skill store {self.path} is open read-only")
        conn = self.conn
        if conn.in_transaction:
            yield conn
            return
        with conn.write():
            yield conn

    _write = transaction

    @contextlib.contextmanager
    def read_transaction(self) -> Iterator[Backend]:
        """One read transaction around several store calls, or the open transaction if any.

        The calls inside it see one consistent state while a writer appends.
        """
        conn = self.conn
        if conn.in_transaction:
            yield conn
            return
        with conn.read():
            yield conn

    # -- skills ------------------------------------------------------------------------------

    @_sqlite_errors
    def create_skill(
        self,
        name: str,
        model: ContextualModel,
        *,
        robot: str,
        settings: dict[str, Any] | None = None,
        note: str = "",
    ) -> SkillInfo:
        """Add a skill whose prior snapshot is ``model``'s current state.

        Args:
            name: unique name.
            model: a model of a class in :data:`~incremp.store.models.MODEL_CLASSES`.
            robot: the robot it is taught on.
            settings: extra JSON settings to keep with the skill (e.g. ``n_steps``, ``alpha``).
            note: kept with the prior snapshot.

        Raises:
            StoreError: a skill of that name exists.
        """
        _check_name(name)
        cls = models.class_name(model)
        header, arrays = models.state_of(model)
        check_update(cls, None, header, arrays, what=f"the prior of skill {name!r}")
        all_settings = {"model": header, **(settings or {})}
        text = models.dumps(all_settings)
        with self._write() as conn:
            if conn.execute("SELECT 1 FROM skills WHERE name = ?", (name,)).fetchone():
                raise StoreError(f"a skill named {name!r} already exists in {self.path}")
            skill_id = conn.insert(
                "INSERT INTO skills (name, robot, model_class, settings, created)"
                " VALUES (?,?,?,?,?)",
                (name, str(robot), cls, text, _now()),
            )
            self._insert_snapshot(
                conn,
                skill_id,
                None,
                "prior",
                None,
                None,
                header,
                arrays,
                getattr(model, "n_samples_", None),
                note,
            )
        return self.skill(name)

    @_sqlite_errors
    def skill_names(self) -> list[str]:
        """Names of every skill, oldest first."""
        return [r[0] for r in self.conn.execute("SELECT name FROM skills ORDER BY id")]

    def has_skill(self, name: str) -> bool:
        """Whether a skill of that name exists."""
        return name in self.skill_names()

    @_sqlite_errors
    def skills(self) -> list[SkillInfo]:
        """Every skill with its summary, oldest first."""
        return [self.skill(n) for n in self.skill_names()]

    def _skill_row(self, name: str) -> tuple:
        row = self.conn.execute(
            "SELECT id, name, robot, model_class, settings, created FROM skills WHERE name = ?",
            (name,),
        ).fetchone()
        if row is None:
            raise UnknownNameError("skill", name, self.skill_names())
        return row

    @_sqlite_errors
    def skill(self, name: str) -> SkillInfo:
        """The skill ``name`` and its summary.

        Raises:
            UnknownNameError: no such skill (the message lists the skills in the store).
        """
        with self.read_transaction() as conn:  # one consistent read of several tables
            sid, name, robot, cls, settings, created = self._skill_row(name)
            snaps = self._snapshot_map(sid, name)
            head = max(snaps)
            discarded = self._discarded_column.replace("d.", "")
            complete, incomplete, n_discarded = conn.execute(
                f"SELECT count(weights), count(*) - count(weights) - count({discarded}), "
                f"count({discarded}) FROM demonstrations WHERE skill_id = ?",
                (sid,),
            ).fetchone()
        root, steps = history.plan(snaps, head)
        return SkillInfo(
            sid,
            name,
            robot,
            cls,
            json.loads(settings),
            created,
            head,
            len(snaps),
            complete,
            incomplete,
            tuple(history.active(steps)),
            n_discarded,
            float(snaps[root].n_samples or 0.0),
        )

    # -- snapshots ---------------------------------------------------------------------------

    def _insert_snapshot(
        self,
        conn,
        skill_id,
        parent_id,
        kind,
        demo_id,
        target_id,
        header,
        arrays,
        n_samples,
        note,
        base_id=None,
    ) -> int:
        base = ", base_id" if base_id is not None else ""
        snap_id = conn.insert(
            "INSERT INTO snapshots (skill_id, parent_id, kind, demonstration_id, target_id, header,"
            f" n_samples, note, created{base}) VALUES (?,?,?,?,?,?,?,?,?{',?' if base else ''})",
            (
                skill_id,
                parent_id,
                kind,
                demo_id,
                target_id,
                models.dumps(header),
                None if n_samples is None else float(n_samples),
                note,
                _now(),
                *(() if base_id is None else (int(base_id),)),
            ),
        )
        if arrays is None:  # a restore: copy the target's bytes exactly
            conn.execute(
                "INSERT INTO snapshot_arrays (snapshot_id, name, data) "
                "SELECT CAST(? AS BIGINT), name, data FROM snapshot_arrays WHERE snapshot_id = ?",
                (snap_id, target_id),
            )
        else:
            conn.executemany(
                "INSERT INTO snapshot_arrays (snapshot_id, name, data) VALUES (?,?,?)",
                [(snap_id, k, to_npy(v)) for k, v in arrays.items()],
            )
        return snap_id

    def _snapshot_map(self, skill_id: int, skill_name: str) -> dict[int, Snapshot]:
        rows = self.conn.execute(
            "SELECT id, parent_id, kind, demonstration_id, target_id, n_samples, note, created, "
            f"{self._base_column} FROM snapshots WHERE skill_id = ? ORDER BY id",
            (skill_id,),
        ).fetchall()
        if not rows:
            raise StoreError(f"skill {skill_name!r} has no snapshot (the store is inconsistent)")
        return {
            r[0]: Snapshot(r[0], skill_name, r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8])
            for r in rows
        }

    @_sqlite_errors
    def snapshots(self, name: str) -> list[Snapshot]:
        """Every snapshot of skill ``name``, oldest first (the last one is the head)."""
        sid = self._skill_row(name)[0]
        return list(self._snapshot_map(sid, name).values())

    @_sqlite_errors
    def snapshot(self, snapshot_id: int) -> Snapshot:
        """One snapshot by id.

        Raises:
            UnknownNameError: no snapshot with that id.
        """
        r = self.conn.execute(
            "SELECT s.id, k.name, s.parent_id, s.kind, s.demonstration_id, s.target_id,"
            f" s.n_samples, s.note, s.created, {self._base_column.replace('base', 's.base')}"
            " FROM snapshots s JOIN skills k ON k.id = s.skill_id"
            " WHERE s.id = ?",
            (int(snapshot_id),),
        ).fetchone()
        if r is None:
            raise UnknownNameError("snapshot", snapshot_id, self._snapshot_id_range())
        return Snapshot(*r)

    def _snapshot_id_range(self) -> list[str]:
        lo, hi = self.conn.execute("SELECT MIN(id), MAX(id) FROM snapshots").fetchone()
        return [] if lo is None else [f"an id from {lo} to {hi}"]

    @_sqlite_errors
    def head(self, name: str) -> Snapshot:
        """The current snapshot of skill ``name``."""
        return self.snapshots(name)[-1]

    @_sqlite_errors
    def state(self, snapshot_id: int) -> models.State:
        """The stored ``(header, arrays)`` of a snapshot, exactly as written.

        Raises:
            UnknownNameError: no snapshot with that id.
        """
        row = self.conn.execute(
            "SELECT header FROM snapshots WHERE id = ?", (int(snapshot_id),)
        ).fetchone()
        if row is None:
            raise UnknownNameError("snapshot", snapshot_id, self._snapshot_id_range())
        arrays = {
            name: from_npy(data, what=f"array {name!r} of snapshot {snapshot_id}")
            for name, data in self.conn.execute(
                "SELECT name, data FROM snapshot_arrays WHERE snapshot_id = ? ORDER BY name",
                (int(snapshot_id),),
            )
        }
        return json.loads(row[0]), arrays

    def _snapshot_of(self, name: str, snapshot: int | None) -> tuple[SkillInfo, Snapshot, dict]:
        info = self.skill(name)
        snaps = self._snapshot_map(info.id, name)
        sid = info.head_id if snapshot is None else int(snapshot)
        if sid not in snaps:
            raise UnknownNameError(f"snapshot of skill {name!r}", sid, [str(s) for s in snaps])
        return info, snaps[sid], snaps

    @_sqlite_errors
    def model(self, name: str, snapshot: int | None = None) -> ContextualModel:
        """The model of skill ``name`` as stored in ``snapshot`` (default: the head)."""
        info, snap, _ = self._snapshot_of(name, snapshot)
        return models.from_state(info.model_class, *self.state(snap.id))

    @_sqlite_errors
    def model_and_head(self, name: str) -> tuple[ContextualModel, Snapshot]:
        """The head model of skill ``name`` and its snapshot, read in one transaction.

        Use this (not :meth:`model` then :meth:`head`) when the model will be updated and
        committed with ``commit_update(..., expected_head=snapshot.id)``: a concurrent undo or
        restore between two separate reads would otherwise pair a model with the wrong head.
        """
        with self.read_transaction():
            info, snap, _ = self._snapshot_of(name, None)
            return models.from_state(info.model_class, *self.state(snap.id)), snap

    @_sqlite_errors
    def active(self, name: str, snapshot: int | None = None) -> list[int]:
        """Ids of the demonstrations a snapshot's model holds (default: the head), oldest first."""
        _, snap, snaps = self._snapshot_of(name, snapshot)
        return history.active(history.plan(snaps, snap.id)[1])

    @_sqlite_errors
    def rebuild(self, name: str, snapshot: int | None = None) -> ContextualModel:
        """Recompute a snapshot's model from the skill's prior and the demonstrations' weights.

        Replays every ``update`` (``partial_fit_weights``) and ``undo`` (``remove_weights``) on
        the way from the prior to the snapshot, oldest first; ``restore`` snapshots are followed
        to their target. Uses no stored state but the prior's.
        """
        info, snap, snaps = self._snapshot_of(name, snapshot)
        prior_id, steps = history.plan(snaps, snap.id)
        model = models.from_state(info.model_class, *self.state(prior_id))
        for step in steps:
            w, c = self._weights(step.demonstration_id)
            if step.sign > 0:
                model.partial_fit_weights(w, c)
            else:
                model.remove_weights(w, c)
        return model

    @_sqlite_errors
    def verify(self, name: str, snapshot: int | None = None) -> float:
        """Largest relative difference between a stored model and its :meth:`rebuild`.

        0.0 means bit-identical. See :data:`REBUILD_TOLERANCE`.
        """
        _, snap, _ = self._snapshot_of(name, snapshot)
        rebuilt = models.state_of(self.rebuild(name, snap.id))
        return models.state_difference(rebuilt, self.state(snap.id))

    def _weights(self, demo_id: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        row = self.conn.execute(
            "SELECT weights, context FROM demonstrations WHERE id = ?", (demo_id,)
        ).fetchone()
        if row is None or row[0] is None:
            raise StoreError(f"demonstration {demo_id} has no committed weights")
        return (
            from_npy(row[0], what=f"weights of demonstration {demo_id}"),
            from_npy(row[1], what=f"context of demonstration {demo_id}"),
        )

    # -- undo / restore ----------------------------------------------------------------------

    @_sqlite_errors
    def undo(self, name: str, demonstration: int | None = None, *, note: str = "") -> Snapshot:
        """Take one demonstration out of the current model, as a new head snapshot.

        The new state is the head's model with the demonstration's ``[w; c]`` removed by the
        model's exact downdate (``remove_weights``); every earlier row stays.

        Args:
            name: the skill.
            demonstration: the demonstration id; default: the one added last among those the
                current model holds.
            note: kept with the snapshot.

        Raises:
            StoreError: the current model holds no demonstration, or not this one.
        """
        with self._write() as conn:
            info = self.skill(name)
            if not info.active:
                raise StoreError(f"skill {name!r} holds no demonstration: nothing to undo")
            demo = info.active[-1] if demonstration is None else int(demonstration)
            if demo not in info.active:
                raise StoreError(
                    f"demonstration {demo} is not in the current model of skill {name!r}; "
                    f"it holds: {', '.join(map(str, info.active))}"
                )
            model = models.from_state(info.model_class, *self.state(info.head_id))
            w, c = self._weights(demo)
            model.remove_weights(w, c)
            header, arrays = models.state_of(model)
            check_update(
                info.model_class, None, header, arrays, what=f"undoing demonstration {demo}"
            )
            snap_id = self._insert_snapshot(
                conn,
                info.id,
                info.head_id,
                "undo",
                demo,
                None,
                header,
                arrays,
                getattr(model, "n_samples_", None),
                note,
            )
        return self.snapshot(snap_id)

    @_sqlite_errors
    def restore(self, name: str, snapshot: int, *, note: str = "") -> Snapshot:
        """Make an earlier snapshot current again, as a new head snapshot with its exact bytes.

        Raises:
            UnknownNameError: ``snapshot`` is not one of the skill's snapshots.
        """
        with self._write() as conn:
            info, target, _ = self._snapshot_of(name, snapshot)
            header = json.loads(
                conn.execute("SELECT header FROM snapshots WHERE id = ?", (target.id,)).fetchone()[
                    0
                ]
            )
            snap_id = self._insert_snapshot(
                conn,
                info.id,
                info.head_id,
                "restore",
                None,
                target.id,
                header,
                None,
                target.n_samples,
                note,
            )
        return self.snapshot(snap_id)

    @_sqlite_errors
    def start_over(self, name: str, model: ContextualModel, *, note: str = "") -> Snapshot:
        """Make ``model`` (e.g. one trained in a script, ``skills import MODEL.npz``) current.

        Written as a new root of the history: a ``prior`` snapshot whose parent is the head it
        replaces. The demonstrations the old head held stay in the store (``restore`` brings
        that head back); the new model holds none of them, so what follows it is undone and
        rebuilt from its own state. ``model`` must be of the skill's class and have its sizes
        and basis (``n_dims``, ``n_context``, ``n_basis``, basis width): a demonstration taught
        on either is then a valid update of the other (``--merge``).

        Raises:
            StoreError: another class, other sizes or basis (the message names each), or a
                state :func:`check_update` refuses; nothing is written.
        """
        cls = models.class_name(model)
        header, arrays = models.state_of(model)
        with self._write() as conn:
            info = self.skill(name)
            if cls != info.model_class:
                raise StoreError(
                    f"skill {name!r} holds a {info.model_class}, not a {cls}: import it as a new "
                    "skill (another name)"
                )
            head = models.from_state(info.model_class, *self.state(info.head_id))
            differ = [
                f"{key} {got!r} (the skill has {want!r})"
                for key, got, want in zip(
                    ("n_dims", "n_context", "n_basis", "basis width"),
                    _basis_of(model),
                    _basis_of(head),
                    strict=True,
                )
                if got != want
            ]
            if differ:
                raise StoreError(
                    f"the model does not fit skill {name!r}: {', '.join(differ)}; import it as a "
                    "new skill (another name)"
                )
            check_update(cls, None, header, arrays, what=f"the new model of skill {name!r}")
            snap_id = self._insert_snapshot(
                conn, info.id, info.head_id, "prior", None, None, header, arrays,
                getattr(model, "n_samples_", None), note,
            )
        return self.snapshot(snap_id)

    # -- recording ---------------------------------------------------------------------------

    @_sqlite_errors
    def begin_demonstration(
        self,
        name: str,
        context: Any,
        tau_inferred: Any,
        *,
        dt: float | None = None,
        teacher: str = "",
        alpha: float | None = None,
        started: str | None = None,
    ) -> int:
        """Record the start of a new taught context; returns the demonstration id.

        ``started`` (ISO 8601) defaults to now; an import passes the original time.
        """
        c = np.asarray(context, dtype=float).reshape(-1)
        tau = _positions(tau_inferred)
        if dt is None:
            dt = getattr(tau_inferred, "dt", None)
        with self._write() as conn:
            sid = self._skill_row(name)[0]
            demo_id = conn.insert(
                "INSERT INTO demonstrations (skill_id, context, tau_inferred, dt, teacher, alpha,"
                " started) VALUES (?,?,?,?,?,?,?)",
                (
                    sid,
                    to_npy(c),
                    to_npy(tau),
                    None if dt is None else float(dt),
                    str(teacher),
                    None if alpha is None else float(alpha),
                    started or _now(),
                ),
            )
            return int(demo_id)

    @_sqlite_errors
    def add_iteration(
        self,
        demonstration_id: int,
        iteration: Any,
        *,
        alpha: float | None = None,
        created: str | None = None,
        score: Score | None = None,
    ) -> int:
        """Record one refinement iteration (an :class:`~incremp.teaching.refinement.Iteration`).

        Args:
            demonstration_id: the demonstration it belongs to.
            iteration: the iteration; its ``projection`` (into the joint limits), if any, is
                kept too.
            alpha: step size of eq. 1.
            created: ISO 8601 time (default: now).
            score: the task's score of the iteration's tracked run (``Task.score``).

        Returns:
            The iteration's row id.
        """
        tracked, replayed = iteration.tracked, iteration.replayed
        dt = float(iteration.tau_desired.dt)
        row = (
            int(demonstration_id),
            int(iteration.index),
            dt,
            to_npy(_positions(iteration.tau_desired)),
            to_npy(_positions(tracked.trajectory)),
            to_npy(np.asarray(tracked.commands.values, dtype=float)),
            str(tracked.commands.convention),
            None if replayed is None else to_npy(_positions(replayed.trajectory)),
            None
            if replayed is None or replayed.disturbance is None
            else to_npy(replayed.disturbance),
            None if alpha is None else float(alpha),
            int(bool(iteration.updated)),
            to_npy(_positions(iteration.tau_desired_next)),
            created or _now(),
            *_score_columns(score),
            _projection_json(iteration),
        )
        with self._write() as conn:
            it_id = conn.insert(
                "INSERT INTO iterations (demonstration_id, idx, dt, tau_desired, tau_robot,"
                " u_robot, convention, tau_human, disturbance, alpha, updated, tau_desired_next,"
                " created, score, score_success, score_name, score_units, projection)"
                " VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                row,
            )
            extras = [("tracked", k, v) for k, v in dict(tracked.extras).items()]
            if replayed is not None:
                extras += [("replayed", k, v) for k, v in dict(replayed.extras).items()]
            conn.executemany(
                "INSERT INTO iteration_extras (iteration_id, execution, name, data)"
                " VALUES (?,?,?,?)",
                [(it_id, ex, k, to_npy(v)) for ex, k, v in extras],
            )
            return int(it_id)

    @_sqlite_errors
    def commit_update(
        self,
        demonstration_id: int,
        weights: Any,
        model: ContextualModel,
        *,
        expected_head: int,
        merge: bool = False,
        tau_final: Any = None,
        finished: str | None = None,
        note: str | None = None,
    ) -> Snapshot:
        """Record that ``model`` was updated with the demonstration; writes its new snapshot.

        Fills in the demonstration's weights and final ``tau_D`` (default: the last recorded
        iteration's ``tau_desired_next``) and writes ``model``'s state as an ``update``
        snapshot, all in one transaction. Before anything is written the update is checked
        (:func:`check_update`): weights and model state finite and within
        :data:`MAX_INPUT_MAGNITUDE` / :data:`MAX_STATE_MAGNITUDE`, and the state loads back.

        Args:
            demonstration_id: from :meth:`begin_demonstration`.
            weights: ``w_M`` that was added to the model.
            model: the model after the update.
            expected_head: the head snapshot the caller's model was at before the update
                (:meth:`model_and_head`); if the skill's head is another one (someone taught,
                undid or restored meanwhile), nothing is written and :class:`StoreError` is
                raised, unless ``merge``.
            merge: if the head moved, add this demonstration to the current head instead
                (:func:`~incremp.store.models.merged`: the head's sufficient statistics merged
                with the demonstration's), written as a ``merge`` snapshot whose ``base_id``
                is ``expected_head``; ``model`` is then only checked, not stored. The result
                equals teaching both demonstrations on one machine.
            tau_final: the final desired trajectory, if known.
            finished: ISO 8601 time of the update (default: now).
            note: kept with the snapshot (default: none; a merge names the head it was taught
                on).

        Raises:
            StoreError: the head moved, the demonstration was committed already, or the update
                was refused by :func:`check_update` (then the store is unchanged).
        """
        w = np.asarray(weights, dtype=float)
        cls = models.class_name(model)
        header, arrays = models.state_of(model)
        check_update(cls, w, header, arrays, what=f"the update of demonstration {demonstration_id}")
        final = None if tau_final is None else to_npy(_positions(tau_final))
        n_samples = getattr(model, "n_samples_", None)
        with self._write() as conn:
            skill_id, name = self._uncommitted(conn, demonstration_id)
            head = self._head_id(conn, skill_id)
            kind, base = "update", None
            if head != expected_head:
                if not merge:
                    n = conn.execute(
                        "SELECT count(*) FROM iterations WHERE demonstration_id = ?",
                        (int(demonstration_id),),
                    ).fetchone()[0]
                    raise StoreError(
                        f"skill {name!r} changed while it was being taught (its head is snapshot "
                        f"{head}, the session's model started from snapshot {expected_head}); "
                        f"nothing was committed, but demonstration {demonstration_id} and "
                        f"its {n} iterations are kept in the store: add it to the current model "
                        f"with 'incremp skills accept {name} --demo {demonstration_id}' (or merge "
                        "it: commit_update(..., merge=True), --merge), or reload the model and "
                        "teach the context again"
                    )
                kind, base = "merge", int(expected_head)
                header, arrays, n_samples = self._merged(cls, head, demonstration_id, w)
            if final is None:
                final = self._last_tau(conn, demonstration_id)
            conn.execute(
                "UPDATE demonstrations SET weights = ?, tau_final = ?, finished = ? WHERE id = ?",
                (to_npy(w), final, finished or _now(), int(demonstration_id)),
            )
            snap_id = self._insert_snapshot(
                conn,
                skill_id,
                head,
                kind,
                int(demonstration_id),
                None,
                header,
                arrays,
                n_samples,
                note if note is not None
                else ("" if base is None else f"merged: taught on snapshot {base}"),
                base_id=base,
            )
        return self.snapshot(snap_id)

    def _merged(self, cls: str, head: int, demonstration_id: int, w: NDArray) -> tuple:
        """``(header, arrays, n_samples)`` of the head ``head`` plus the demonstration."""
        context = from_npy(
            self.conn.execute(
                "SELECT context FROM demonstrations WHERE id = ?", (int(demonstration_id),)
            ).fetchone()[0],
            what=f"context of demonstration {demonstration_id}",
        )
        model = models.merged(cls, *self.state(head), w, context)
        header, arrays = models.state_of(model)
        check_update(cls, w, header, arrays, what=f"merging demonstration {demonstration_id}")
        return header, arrays, getattr(model, "n_samples_", None)

    def _uncommitted(self, conn, demonstration_id: int) -> tuple[int, str]:
        """``(skill_id, skill name)`` of a demonstration whose update is not committed yet."""
        row = conn.execute(
            "SELECT d.skill_id, s.name, d.weights FROM demonstrations d "
            "JOIN skills s ON s.id = d.skill_id WHERE d.id = ?",
            (int(demonstration_id),),
        ).fetchone()
        if row is None:
            raise UnknownNameError("demonstration", demonstration_id, [])
        if row[2] is not None:
            raise StoreError(f"demonstration {demonstration_id} was already committed")
        if self._discarded_column != "NULL" and conn.execute(
            "SELECT discarded FROM demonstrations WHERE id = ?", (int(demonstration_id),)
        ).fetchone()[0] is not None:
            raise StoreError(f"demonstration {demonstration_id} was discarded")
        return int(row[0]), str(row[1])

    @_sqlite_errors
    def incomplete(self, name: str) -> list[Incomplete]:
        """The incomplete demonstrations of skill ``name`` (not discarded), oldest first."""
        with self.read_transaction() as conn:
            sid = self._skill_row(name)[0]
            snaps = self._snapshot_map(sid, name)
            demos = self.demonstrations(name)
            rows = conn.execute(
                "SELECT i.demonstration_id, i.updated, i.tau_human IS NOT NULL FROM iterations i "
                "JOIN demonstrations d ON d.id = i.demonstration_id WHERE d.skill_id = ? AND "
                "d.weights IS NULL ORDER BY i.demonstration_id, i.idx",
                (sid,),
            ).fetchall()
        last = {int(r[0]): (bool(r[1]), bool(r[2])) for r in rows}  # the last iteration wins
        head = snaps[max(snaps)]
        out = []
        for d in demos:
            if d.state != "incomplete":
                continue
            updated, replayed = last.get(d.id, (True, True))
            before = [i for i, snap in snaps.items() if snap.created <= d.started]
            out.append(Incomplete(
                d.id, d.n_iterations, max(before) if before else None, head.id,
                accepted=d.n_iterations > 0 and not updated and not replayed,
                resumable=d is demos[-1] and d.started >= head.created,
            ))
        return out

    @_sqlite_errors
    def accept(
        self, name: str, demonstration_id: int, *, note: str = "", interrupted: bool = False
    ) -> Snapshot:
        """Add an incomplete demonstration of skill ``name`` to its current model.

        For a demonstration whose accept was refused because the skill changed while it was
        taught (a ``skills undo`` in another terminal, a second console), or that was
        interrupted and will not be resumed: its last recorded ``tau_D`` (the last iteration's
        ``tau_desired_next``, the one the person accepted) gives ``w_M`` (eq. 4, with the
        current model's basis) and is committed against the head it was taught on, as the
        console's ``--merge`` would have: an ``update`` snapshot if the head has not moved, else
        a ``merge`` snapshot onto the current head (``base_id`` = the head it was taught on).

        An interrupted demonstration (its last iteration was a replay, not the tracked run the
        person accepted: :attr:`Incomplete.accepted` is false) ends on a refinement (eq. 1)
        that the robot never tracked; it is added only with ``interrupted=True``.

        Raises:
            StoreError: the demonstration is not one of the skill's, was committed or discarded,
                has no iteration (nothing was tracked: teach the context again), or was
                interrupted and ``interrupted`` is false (nothing is written).
            UnknownNameError: no such skill or demonstration.
        """
        with self._write() as conn:
            demo = self.demonstration(demonstration_id)
            if demo.skill != name:
                raise StoreError(
                    f"demonstration {demonstration_id} belongs to skill {demo.skill!r}, not "
                    f"{name!r}"
                )
            pending = {i.id: i for i in self.incomplete(name)}
            if demo.state != "incomplete" or demonstration_id not in pending:
                what = {"complete": "was committed already", "discarded": "was discarded"}
                raise StoreError(
                    f"demonstration {demonstration_id} of skill {name!r} "
                    f"{what.get(demo.state, 'is not incomplete')}; incomplete ones: "
                    f"{', '.join(map(str, pending)) or 'none'}"
                )
            last = conn.execute(
                "SELECT tau_desired_next FROM iterations WHERE demonstration_id = ? "
                "ORDER BY idx DESC LIMIT 1",
                (int(demonstration_id),),
            ).fetchone()
            if last is None:
                raise StoreError(
                    f"demonstration {demonstration_id} has no iteration (nothing was tracked); "
                    "teach the context again"
                )
            if not pending[demonstration_id].accepted and not interrupted:
                raise _untracked(name, pending[demonstration_id])
            tau = from_npy(last[0], what=f"tau_D of demonstration {demonstration_id}")
            info = self.skill(name)
            model = models.from_state(info.model_class, *self.state(info.head_id))
            w = np.asarray(model.promp.weights(tau))  # eq. 4
            model.partial_fit_weights(w, demo.context)  # eqs. 18-20
            base = pending[demonstration_id].taught_on
            return self.commit_update(
                demonstration_id, w, model, merge=True, tau_final=tau,
                expected_head=info.head_id if base is None else base,
                note=note or f"accepted later (taught on snapshot {base})",
            )

    @_sqlite_errors
    def discard_demonstration(self, demonstration_id: int, *, when: str | None = None) -> None:
        """Mark an uncommitted demonstration as discarded (the console's Discard).

        Its iterations stay in the store; it is never resumed, committed or exported, and
        ``skills history`` shows it as discarded.

        Raises:
            StoreError: it was committed or discarded already.
            UnknownNameError: no such demonstration.
        """
        with self._write() as conn:
            self._uncommitted(conn, demonstration_id)
            conn.execute(
                "UPDATE demonstrations SET discarded = ? WHERE id = ?",
                (when or _now(), int(demonstration_id)),
            )

    @staticmethod
    def _head_id(conn, skill_id: int) -> int:
        return int(
            conn.execute(
                "SELECT max(id) FROM snapshots WHERE skill_id = ?", (skill_id,)
            ).fetchone()[0]
        )

    @staticmethod
    def _last_tau(conn, demonstration_id: int) -> bytes | None:
        last = conn.execute(
            "SELECT tau_desired_next FROM iterations WHERE demonstration_id = ? "
            "ORDER BY idx DESC LIMIT 1",
            (int(demonstration_id),),
        ).fetchone()
        return last[0] if last else None

    # -- reading demonstrations --------------------------------------------------------------

    @property
    def _demo_columns(self) -> str:
        return (
            "d.id, s.name, d.context, d.tau_inferred, d.dt, d.teacher, d.alpha, d.started, "
            "d.tau_final, d.weights, d.finished, "
            "(SELECT count(*) FROM iterations i WHERE i.demonstration_id = d.id), "
            f"{self._discarded_column}"
        )

    @staticmethod
    def _demo(row) -> Demonstration:
        did = row[0]
        return Demonstration(
            did,
            row[1],
            from_npy(row[2], what=f"context of demonstration {did}"),
            from_npy(row[3], what=f"tau_inferred of demonstration {did}"),
            row[4],
            row[5],
            row[6],
            row[7],
            from_npy(row[8], what=f"tau_final of demonstration {did}"),
            from_npy(row[9], what=f"weights of demonstration {did}"),
            row[10],
            row[11],
            row[12],
        )

    @_sqlite_errors
    def demonstrations(self, name: str, *, complete_only: bool = False) -> list[Demonstration]:
        """Every demonstration of skill ``name``, oldest first."""
        sid = self._skill_row(name)[0]
        where = " AND d.weights IS NOT NULL" if complete_only else ""
        rows = self.conn.execute(
            f"SELECT {self._demo_columns} FROM demonstrations d JOIN skills s ON s.id = d.skill_id "
            f"WHERE d.skill_id = ?{where} ORDER BY d.id",
            (sid,),
        ).fetchall()
        return [self._demo(r) for r in rows]

    @_sqlite_errors
    def demonstration(self, demonstration_id: int) -> Demonstration:
        """One demonstration by id."""
        row = self.conn.execute(
            f"SELECT {self._demo_columns} FROM demonstrations d JOIN skills s ON s.id = d.skill_id "
            "WHERE d.id = ?",
            (int(demonstration_id),),
        ).fetchone()
        if row is None:
            raise UnknownNameError("demonstration", demonstration_id, [])
        return self._demo(row)

    @_sqlite_errors
    def iterations(self, demonstration_id: int) -> list[IterationRecord]:
        """Every recorded iteration of a demonstration, in order."""
        return list(self._iterations("i.demonstration_id = ?", (int(demonstration_id),)))

    def _iterations(self, where: str, params: tuple) -> Iterator[IterationRecord]:
        rows = self.conn.execute(
            "SELECT i.id, i.demonstration_id, i.idx, i.dt, i.tau_desired, i.tau_robot, i.u_robot,"
            " i.convention, i.tau_human, i.disturbance, i.alpha, i.updated, i.tau_desired_next,"
            f" i.created, {self._v3_iteration_columns} FROM iterations i WHERE {where}"
            " ORDER BY i.demonstration_id, i.idx",
            params,
        ).fetchall()
        for r in rows:
            extras: dict[str, dict[str, NDArray]] = {}
            for ex, k, data in self.conn.execute(
                "SELECT execution, name, data FROM iteration_extras WHERE iteration_id = ? "
                "ORDER BY execution, name",
                (r[0],),
            ):
                extras.setdefault(ex, {})[k] = from_npy(
                    data, what=f"extra {k!r} of iteration {r[0]}"
                )
            what = f"iteration {r[0]}"
            yield IterationRecord(
                r[0],
                r[1],
                r[2],
                r[3],
                from_npy(r[4], what=what),
                from_npy(r[5], what=what),
                from_npy(r[6], what=what),
                r[7],
                from_npy(r[8], what=what),
                from_npy(r[9], what=what),
                r[10],
                bool(r[11]),
                from_npy(r[12], what=what),
                r[13],
                extras,
                _score_of(r[14:18]),
                None if r[18] is None else json.loads(r[18]),
            )

    @_sqlite_errors
    def scores(self, name: str) -> dict[int, list[IterationScore]]:
        """Every iteration's score of skill ``name``, by demonstration id (no arrays are read).

        Demonstrations without iterations are left out; an iteration recorded without a task
        (or before schema 3) has ``score=None``.
        """
        sid = self._skill_row(name)[0]
        rows = self.conn.execute(
            f"SELECT i.demonstration_id, i.idx, i.updated, {self._v3_iteration_columns} "
            "FROM iterations i JOIN demonstrations d ON d.id = i.demonstration_id "
            "WHERE d.skill_id = ? ORDER BY i.demonstration_id, i.idx",
            (sid,),
        ).fetchall()
        out: dict[int, list[IterationScore]] = {}
        for r in rows:
            projection = None if r[7] is None else json.loads(r[7])
            out.setdefault(int(r[0]), []).append(
                IterationScore(int(r[1]), bool(r[2]), _score_of(r[3:7]), projection)
            )
        return out

    @_sqlite_errors
    def count_iterations(self, name: str) -> int:
        """How many iterations skill ``name`` has recorded (all demonstrations)."""
        sid = self._skill_row(name)[0]
        return int(
            self.conn.execute(
                "SELECT count(*) FROM iterations i"
                " JOIN demonstrations d ON d.id = i.demonstration_id WHERE d.skill_id = ?",
                (sid,),
            ).fetchone()[0]
        )

    @_sqlite_errors
    def integrity(self) -> str:
        """The backend's check: ``"ok"`` or the first problem (SQLite: ``integrity_check``)."""
        return self.conn.integrity()
