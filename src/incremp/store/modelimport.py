"""``incremp skills import MODEL.npz``: a model trained in a script becomes a skill.

A researcher who fitted a :class:`~incremp.core.contextual.ContextualProMP` or a
:class:`~incremp.core.mixture.ContextualMixture` in their own code and wrote it with
``model.save("model.npz")`` imports it into the store:

- as a **new skill** (``--name`` not in the store): the model is the skill's first snapshot
  (``prior``: the root its history grows from), recorded with the suite scenario it is taught
  in (``settings["scene"]``) and the console robot that teaches that scenario, so ``incremp
  teach particle --skill NAME`` (``teach arm`` for ``ladder``), ``skills eval`` and the exports
  take it from there;
- as a **new version** of an existing skill: a new root snapshot whose parent is the head it
  replaces (:meth:`~incremp.store.skills.SkillStore.start_over`); ``skills restore`` brings the
  old head back.

The demonstrations the model was fitted on are not in the file (a ``ContextualProMP`` keeps only
their sufficient statistics, eqs. 18-20), so they cannot be undone one by one; the ones taught
on top of the imported model can.

The file is checked as every import is (:func:`incremp.store.export.check_import_file`: the zip
directory before anything is decompressed, at most :data:`~incremp.store.export.MAX_EXPANSION`
times its size) and read by the model file format's own bounded reader
(:func:`incremp.core.modelfile.read` with the class's ``file_limits``, as ``ContextualProMP.load``
reads it). A model whose sizes do not fit the scenario (``n_dims`` joints, ``n_context`` context
values) is refused, naming both and the scenarios it would fit.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

from incremp.core import modelfile
from incremp.core.model import ContextualModel
from incremp.errors import StoreError, UnknownNameError
from incremp.store import models
from incremp.store.export import MODEL_FORMATS, check_import_file
from incremp.store.history import Snapshot
from incremp.store.scene import columns, joints, scene_names, scene_of
from incremp.store.skills import SkillStore

#: The robot name a scenario's console records (``incremp teach arm`` teaches ``ladder``); any
#: other scenario is recorded under its own name.
CONSOLE_ROBOTS = {"ladder": "arm"}


@dataclass(frozen=True)
class ModelImport:
    """What :func:`import_model` did.

    Attributes:
        name: the skill.
        snapshot: the snapshot that holds the imported model (the skill's head).
        new_skill: ``True`` if the skill was created, ``False`` for a new version.
        replaced: the head the new version replaced (``None`` for a new skill).
        scene: the skill's scenario (``""`` if it has none).
        model_class: ``"ContextualProMP"`` or ``"ContextualMixture"``.
        n_samples: the demonstrations the model was fitted on (plus its prior's strength).
    """

    name: str
    snapshot: Snapshot
    new_skill: bool
    replaced: int | None
    scene: str
    model_class: str
    n_samples: float


def read_model(file: str | Path) -> ContextualModel:
    """The model of a model file written by ``model.save``, read bounded.

    Raises:
        StoreError: the file is missing, not an npz, a skill export (imported by
            :func:`incremp.store.export.import_npz`), or its state is inconsistent.
        ModelFileError: a damaged, truncated or oversized file (a decompression bomb).
    """
    file = Path(file)
    if check_import_file(file) != "model":
        raise StoreError(
            f"{file} is a skill export, not a model file: import it without --scenario/--robot"
        )
    header = modelfile.read(file, lambda h: {})[0]  # the header alone (no array is read)
    name = MODEL_FORMATS[header["format"]]
    header, arrays = modelfile.read(file, models.model_class(name).file_limits)
    return models.from_state(name, header, arrays)


def scenario_sizes(scene: str) -> tuple[int, int]:
    """``(n_dims, n_context)`` a model of suite scenario ``scene`` must have.

    Raises:
        UnknownNameError: ``scene`` is not a scenario the store knows (the message lists them).
    """
    from incremp import suite

    if scene not in scene_names():
        raise UnknownNameError("scenario", scene, scene_names())
    return len(joints(scene)), len(suite.task(scene).context_names)


def check_fits(model: ContextualModel, scene: str, file: str | Path) -> None:
    """Refuse a model whose ``n_dims`` / ``n_context`` are not those of scenario ``scene``.

    Raises:
        StoreError: naming the model's sizes, the scenario's (with their names) and the
            scenarios the model would fit.
    """
    n_dims, n_context = scenario_sizes(scene)
    if (model.n_dims, model.n_context) == (n_dims, n_context):
        return
    cols = columns(scene, n_context, n_dims, 0)
    fits = [s for s in scene_names() if scenario_sizes(s) == (model.n_dims, model.n_context)]
    raise StoreError(
        f"{file}: the model has n_dims {model.n_dims} and n_context {model.n_context}; scenario "
        f"{scene!r} needs n_dims {n_dims} ({', '.join(n for n, _ in cols.joints)}) and n_context "
        f"{n_context} ({', '.join(n for n, _ in cols.context)}); "
        + (f"it fits: {', '.join(fits)}" if fits else "it fits none of "
           f"{', '.join(scene_names())} (import it with --robot only)")
        + "; nothing imported"
    )


def _note(file: Path, model: ContextualModel) -> str:
    digest = hashlib.sha256(file.read_bytes()).hexdigest()[:12]
    return (
        f"imported from {file.name} (sha256 {digest}): a {type(model).__name__} fitted on "
        f"{float(model.n_samples_):g} samples outside the store (not undoable one by one)"
    )


def import_model(
    store: SkillStore,
    file: str | Path,
    *,
    name: str,
    scenario: str | None = None,
    robot: str | None = None,
) -> ModelImport:
    """Import the model file ``file`` (``model.save``) as skill ``name`` or its new version.

    Args:
        store: the store (open for writing).
        file: the model file.
        name: the skill: created if missing, else given the model as its new head.
        scenario: the suite scenario (one of :func:`incremp.store.scene.scene_names`): the
            model's sizes are checked against it. Needed for a new skill unless ``robot`` is
            given (a robot of no scenario, e.g. ``teach mujoco``'s); for an existing skill it
            must be the skill's own.
        robot: the robot recorded with a new skill (default: the scenario's console robot,
            :data:`CONSOLE_ROBOTS`, else the scenario's name); for an existing skill it must be
            the skill's.

    Raises:
        StoreError: see :func:`read_model`, :func:`check_fits` and
            :meth:`~incremp.store.skills.SkillStore.start_over`; a new skill without
            ``scenario`` or ``robot``; a scenario or robot other than an existing skill's.
        UnknownNameError: an unknown scenario.
        ModelFileError: a damaged, truncated or oversized file.
    """
    file = Path(file)
    if scenario is not None:
        scenario_sizes(scenario)  # an unknown name fails before the file is read
    model = read_model(file)
    if store.has_skill(name):
        return _new_version(store, file, model, name, scenario, robot)
    if scenario is None and robot is None:
        raise StoreError(
            f"no skill {name!r} in {store.path}: to create it, name the scenario it is taught in "
            f"(--scenario, one of {', '.join(scene_names())}) or, for a robot of none of them, "
            "--robot"
        )
    if scenario is not None:
        check_fits(model, scenario, file)
    robot = robot if robot is not None else CONSOLE_ROBOTS.get(scenario or "", scenario or "")
    settings = {"imported": file.name, **({"scene": scenario} if scenario else {})}
    store.create_skill(name, model, robot=robot, settings=settings, note=_note(file, model))
    snap = store.head(name)
    return ModelImport(name, snap, True, None, scenario or "", models.class_name(model),
                       float(model.n_samples_))


def _new_version(store, file, model, name, scenario, robot) -> ModelImport:
    info = store.skill(name)
    scene = scene_of(info.name, info.robot, info.settings)
    if scenario is not None and scenario != scene:
        raise StoreError(
            f"skill {name!r} is taught in scenario {scene or 'none'!r}, not {scenario!r}; leave "
            "--scenario out to give it a new version, or import under another --name"
        )
    if robot is not None and robot != info.robot:
        raise StoreError(
            f"skill {name!r} is taught on robot {info.robot!r}, not {robot!r}; leave --robot "
            "out, or import under another --name"
        )
    if scene in scene_names():
        check_fits(model, scene, file)
    snap = store.start_over(name, model, note=_note(file, model))
    return ModelImport(name, snap, False, info.head_id, scene, models.class_name(model),
                       float(model.n_samples_))
