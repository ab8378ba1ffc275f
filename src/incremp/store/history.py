"""The snapshot graph of a skill: which demonstrations a snapshot holds and how to rebuild it.

Every model state of a skill is a row in ``snapshots``, never changed once written:

- ``prior``: a root: the model before any demonstration (the skill's first snapshot), or a
  model that replaced the head (``skills import MODEL.npz`` of an existing skill,
  :meth:`~incremp.store.skills.SkillStore.start_over`; its parent is the head it replaced);
- ``update``: ``parent`` + one demonstration ``[w_M; c]`` (eqs. 18-20, ``partial_fit_weights``);
- ``undo``: ``parent`` - one demonstration (the exact downdate ``remove_weights``);
- ``restore``: the same state as an earlier snapshot ``target``;
- ``merge``: ``parent`` + one demonstration taught on an older head ``base`` (two writers at
  once: the second one's update added to the head the first one wrote).

The head of a skill is its newest snapshot. Following ``restore -> target`` and every other kind
``-> parent`` reaches the prior; replaying the updates and undos met on the way, oldest first,
rebuilds the snapshot from the prior and the stored demonstration weights alone
(:func:`plan`). Those are the same floating-point operations, in the same order, that produced
the stored state, so the rebuilt model equals the stored one.
"""

from __future__ import annotations

from dataclasses import dataclass

from incremp.errors import StoreError

KINDS = ("prior", "update", "undo", "restore", "merge")


@dataclass(frozen=True)
class Snapshot:
    """One stored model state of a skill.

    Attributes:
        id: row id (increases with time across the whole store).
        skill: name of the skill.
        parent_id: the head this snapshot was computed from (``None`` for the prior).
        kind: one of :data:`KINDS`.
        demonstration_id: the demonstration added (``update``) or removed (``undo``).
        target_id: the snapshot a ``restore`` copies.
        n_samples: the model's sample count, if it has one.
        note: free text (e.g. why an undo was made).
        created: ISO 8601 UTC time stamp.
        base_id: ``merge`` only: the older head the demonstration was taught on.
    """

    id: int
    skill: str
    parent_id: int | None
    kind: str
    demonstration_id: int | None
    target_id: int | None
    n_samples: float | None
    note: str
    created: str
    base_id: int | None = None


@dataclass(frozen=True)
class Step:
    """One operation of a rebuild: add (``+1``) or remove (``-1``) a demonstration's weights."""

    sign: int
    demonstration_id: int
    snapshot_id: int


def plan(snapshots: dict[int, Snapshot], snapshot_id: int) -> tuple[int, list[Step]]:
    """The prior a snapshot descends from and the operations that rebuild it from that prior.

    Args:
        snapshots: every snapshot of the skill, by id.
        snapshot_id: the snapshot to rebuild.

    Returns:
        ``(prior_id, steps)`` with the steps oldest first.

    Raises:
        StoreError: the graph is broken (a missing parent, a cycle, an unknown kind).
    """
    steps: list[Step] = []
    seen: set[int] = set()
    current = snapshot_id
    while True:
        if current in seen:
            raise StoreError(
                f"snapshot {snapshot_id}: its history has a cycle at snapshot {current}"
            )
        seen.add(current)
        snap = snapshots.get(current)
        if snap is None:
            raise StoreError(
                f"snapshot {snapshot_id}: its history refers to a missing snapshot {current}"
            )
        if snap.kind == "prior":
            steps.reverse()
            return snap.id, steps
        if snap.kind == "restore":
            if snap.target_id is None:
                raise StoreError(f"restore snapshot {snap.id} names no target")
            current = snap.target_id
            continue
        if snap.kind not in ("update", "undo", "merge") or snap.demonstration_id is None:
            raise StoreError(f"snapshot {snap.id} has kind {snap.kind!r} without a demonstration")
        steps.append(Step(-1 if snap.kind == "undo" else 1, snap.demonstration_id, snap.id))
        if snap.parent_id is None:
            raise StoreError(f"{snap.kind} snapshot {snap.id} has no parent")
        current = snap.parent_id


def active(steps: list[Step]) -> list[int]:
    """The demonstrations held by the model after ``steps``, in the order they were added.

    Raises:
        StoreError: a step removes a demonstration that is not in the model, or adds one twice.
    """
    held: list[int] = []
    for step in steps:
        if step.sign > 0:
            if step.demonstration_id in held:
                raise StoreError(
                    f"snapshot {step.snapshot_id} adds demonstration {step.demonstration_id} twice"
                )
            held.append(step.demonstration_id)
        else:
            if step.demonstration_id not in held:
                raise StoreError(
                    f"snapshot {step.snapshot_id} removes demonstration {step.demonstration_id}, "
                    "which its model does not hold"
                )
            held.remove(step.demonstration_id)
    return held
