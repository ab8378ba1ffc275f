"""Export a skill to npz, CSV or a LeRobot v3 dataset, and import an npz export back.

What is exported is the skill *as it is now*: the demonstrations its current model holds (in the
order they were added), each with every refinement iteration, plus the prior and current model
states. Every export is written to a temporary name next to ``out`` and renamed into place, so a
crash never leaves half an export; an existing ``out`` is refused unless ``force``; the folder
``out`` goes into must exist (nothing is created silently).

- **npz** (:func:`export_npz`): a model file (:mod:`incremp.core.modelfile`) of the skill's
  current model, which ``ContextualProMP.load`` / ``ContextualMixture.load`` read as they read
  ``model.npz`` from ``reproduce``; everything else about the skill is in arrays named
  ``skill.<name>`` and in the header key ``"skill"`` (the loaders ignore both).
  :func:`import_npz` turns it back into a skill by replaying the demonstrations onto the prior
  and checks the result against the exported model.
- **csv** (:func:`export_csv`): one row per time step of each demonstration's final ``tau_D``,
  with the context, the tracked ``tau_R`` and ``u_R`` of its last iteration; a sidecar
  ``<out>.json`` gives every column's symbol, unit and meaning.
- **lerobot** (:func:`export_lerobot`): the LeRobotDataset v3.0 layout, written with pyarrow
  (imported only here) and without the ``lerobot`` package::

      meta/info.json  meta/stats.json  meta/tasks.parquet
      meta/episodes/chunk-000/file-000.parquet  data/chunk-000/file-000.parquet

  One episode per demonstration, one frame per time step: ``action`` = the final desired
  positions ``tau_D``, ``observation.state`` = the positions the robot tracked (``tau_R`` of the
  last iteration), ``observation.effort`` = its commands ``u_R``, ``observation.environment_state``
  = the context ``c`` (constant over an episode). The task is the skill's name.

Column names and units come from the skill's scene (:mod:`incremp.store.scene`); ``docs/store.md``
says why each column exists.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shutil
import tempfile
import tokenize
import unicodedata
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from incremp.core import modelfile
from incremp.errors import ModelFileError, StoreError, UnknownNameError
from incremp.progress import progress
from incremp.store import history, models
from incremp.store.scene import SceneColumns, columns, scene_of
from incremp.store.skills import Demonstration, IterationRecord, SkillStore

FORMATS = ("npz", "csv", "lerobot")
#: Marks an npz file written by :func:`export_npz` (``header["skill"]["format"]``).
NPZ_FORMAT = "incremp-skill-export"
#: 2: a model file with ``skill.*`` arrays; 1: the first layout (``prior/``, ``head/``; read only).
NPZ_VERSION = 2
#: LeRobot dataset layout written by :func:`export_lerobot`.
LEROBOT_VERSION = "v3.0"
#: Prefix of the skill's arrays in an npz export (the model's own arrays have none).
SKILL_PREFIX = "skill."
#: An import refuses files whose skill data (the ``skill.*`` members of a version-2 export, every
#: member of a version-1 one) would decompress to more than this many bytes: the limit of the
#: model file reader (:data:`incremp.core.modelfile.MAX_EXTRA_BYTES`), so that every file
#: ``skills import`` accepts, ``ContextualProMP.load`` accepts too, and the other way round.
MAX_IMPORT_BYTES = modelfile.MAX_EXTRA_BYTES
#: ... or to more than this many times the file's size (real exports are near 1; v1 ones < 10).
MAX_EXPANSION = 50
#: The message for anything that is not an npz export.
ONE_WAY = "only npz exports can be imported (csv and lerobot exports are one-way)"

_ITERATION_ARRAYS = (
    "tau_desired",
    "tau_robot",
    "u_robot",
    "tau_human",
    "disturbance",
    "tau_desired_next",
)

#: The model-state arrays of a model file and the docs' symbols (``docs/notation.md``).
MODEL_KEYS = {
    "n": "M: situations (demonstrations) experienced so far, eq. 18 (plus kappa0 with a prior)",
    "data_mean": "mean of x = [w; c] over the demonstrations, eq. 18 (mu_joint without the prior)",
    "data_scatter": "S: scatter of x = [w; c], eq. 19 (Sigma = S / (M - 1), eq. 20)",
    "forgetting": "lambda: forgetting factor (1 = none)",
    "prior_strength": "kappa0: strength of the prior in pseudo-observations",
    "prior_mean": "m0: prior mean of x = [w; c]",
    "prior_cov": "S0: prior covariance of x = [w; c]",
    "samples": "x_m = [w_m; c_m] of every demonstration (mixture; eq. 10 per component)",
    "labels": "the mixture component of each sample",
}
_TEMPLATE = "template."


def default_out(name: str, fmt: str) -> Path:
    """Default output of ``skills export``: ``NAME.npz``, ``NAME.csv`` or ``NAME_lerobot/``."""
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)
    return Path(f"{safe}_lerobot" if fmt == "lerobot" else f"{safe}.{fmt}")


def export(
    store: SkillStore,
    name: str,
    fmt: str,
    out: str | Path | None = None,
    *,
    force: bool = False,
    show_progress: bool | None = False,
) -> Path:
    """Export skill ``name`` as ``fmt`` (one of :data:`FORMATS`) to ``out``; returns the path.

    Raises:
        ValueError: an unknown format.
        StoreError: ``out`` exists (and not ``force``), its folder does not exist, or the skill
            cannot be written in that format (e.g. no demonstrations for csv and lerobot).
    """
    writers: dict[str, Callable[..., Path]] = {
        "npz": export_npz,
        "csv": export_csv,
        "lerobot": export_lerobot,
    }
    if fmt not in writers:
        raise ValueError(f"unknown export format {fmt!r}; valid: {', '.join(FORMATS)}")
    path = Path(out) if out is not None else default_out(name, fmt)
    return writers[fmt](store, name, path, force=force, show_progress=show_progress)


# -- what is exported -------------------------------------------------------------------------


@dataclass(frozen=True)
class _Skill:
    """One consistent read of a skill: info, held demonstrations, their iterations, states."""

    info: Any
    active: list[Demonstration]
    iterations: list[list[IterationRecord]]
    prior: models.State
    head: models.State

    @property
    def scene(self) -> str:
        return scene_of(self.info.name, self.info.robot, self.info.settings)

    @property
    def n_commands(self) -> int:
        """Width of ``u_R``: from a recorded iteration, else the scene's actuators (else 1)."""
        last = next((i[-1] for i in self.iterations if i), None)
        if last is not None:
            return int(last.u_robot.shape[1])
        return len(columns(self.scene, 0, 0, -1).commands) or 1

    def columns(self) -> SceneColumns:
        """Names and units of the columns, from the scene and the arrays' widths."""
        n_context = int(self.active[0].context.size) if self.active else 0
        n_dims = int(self.active[0].tau_inferred.shape[1]) if self.active else 0
        return columns(self.scene, n_context, n_dims, self.n_commands)

    @property
    def convention(self) -> str:
        conventions = {it.convention for its in self.iterations for it in its}
        return ",".join(sorted(conventions)) or self.columns().convention


def _collect(store: SkillStore, name: str, show_progress: bool | None) -> _Skill:
    """The skill, its active demonstrations (in order) and each one's iterations, in one read."""
    with store.read_transaction():
        info = store.skill(name)
        demos = {d.id: d for d in store.demonstrations(name, complete_only=True)}
        active = [demos[i] for i in info.active]
        its = [
            store.iterations(d.id)
            for d in progress(active, desc=f"reading {name}", enabled=show_progress)
        ]
        # the root the head descends from (a skill imported anew has more than one prior)
        prior_id, _ = history.plan({s.id: s for s in store.snapshots(name)}, info.head_id)
        prior = store.state(prior_id)
        head = store.state(info.head_id)
    return _Skill(info, active, its, prior, head)


def _refuse_empty(skill: _Skill, fmt: str) -> None:
    if not skill.active:
        raise StoreError(
            f"skill {skill.info.name!r} holds no demonstrations: a {fmt} export would be empty "
            "(nothing written; the npz export keeps its prior)"
        )


# -- writing safely ---------------------------------------------------------------------------


def _check_out(out: Path, force: bool, *, folder: bool) -> None:
    """Refuse an existing ``out`` (unless ``force``) and a missing parent folder."""
    parent = out.parent
    if not parent.is_dir():
        raise StoreError(
            f"the folder {parent} of --out {out} does not exist; create it first "
            "(exports do not create folders)"
        )
    if not (out.exists() or out.is_symlink()):
        return
    if folder and out.is_dir() and not any(out.iterdir()):
        return  # an empty folder is replaced
    if not force:
        raise StoreError(f"{out} exists and is not empty; choose another --out or pass --force")
    if folder != out.is_dir():
        kind = "a folder" if out.is_dir() else "a file"
        raise StoreError(f"{out} is {kind}; --force replaces only an export of the same kind")


def _plain_modes(path: Path) -> None:
    """Give ``path`` (and, for a folder, all it holds) the modes ``open``/``mkdir`` would.

    ``tempfile`` makes its files 0600 and folders 0700; an export renamed from one would be
    private to its writer, unlike any file written in place.
    """
    mask = modelfile.umask()
    items = [path, *path.rglob("*")] if path.is_dir() else [path]
    for p in items:
        p.chmod((0o777 if p.is_dir() else 0o666) & ~mask)


def _atomic_file(out: Path, write: Callable[[io.BufferedWriter], None]) -> Path:
    """Call ``write(f)`` on a temporary file next to ``out``, fsync it, rename it to ``out``."""
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        _plain_modes(Path(tmp))
        os.replace(tmp, out)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return out


def _atomic_folder(out: Path, build: Callable[[Path], None]) -> Path:
    """Build a folder with ``build(tmp)`` next to ``out`` and rename it to ``out``."""
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    old = None
    try:
        build(tmp)
        _plain_modes(tmp)
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
            os.replace(out, old / "x")
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and not out.exists():
            os.replace(old / "x", out)  # put the previous export back
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    return out


# -- column descriptions (the sidecar) ----------------------------------------------------------


def column_table(skill: _Skill) -> list[dict[str, str]]:
    """Every per-time-step column of the csv / LeRobot exports: key, symbol, unit, meaning."""
    cols = skill.columns()
    rows = [
        _col("episode_index", "", "", "0..N-1, the demonstration's position in the model"),
        _col("demonstration_id", "", "", "the demonstration's id in the skill store"),
        _col("step", "t", "", "time step 0..T-1 (docs/notation.md)"),
        _col("time", "t dt", "s", "time since the start of the movement"),
    ]
    rows += [
        _col(f"context.{n}", f"c[{i}]", u, "context of the demonstration (constant)")
        for i, (n, u) in enumerate(cols.context)
    ]
    rows += [
        _col(f"tau_desired.{n}", f"tau_D[{i}]", u, "final desired trajectory, the one learned")
        for i, (n, u) in enumerate(cols.joints)
    ]
    rows += [
        _col(f"tau_robot.{n}", f"tau_R[{i}]", u, "what the robot did tracking the final tau_D")
        for i, (n, u) in enumerate(cols.joints)
    ]
    note = f"; {cols.commands_note}" if cols.commands_note else ""
    rows += [
        _col(
            f"u_robot.{n}",
            f"u_R[{i}]",
            u,
            f"command sent while tracking, torque convention {skill.convention!r}{note}",
        )
        for i, (n, u) in enumerate(cols.commands)
    ]
    return rows


def _col(key: str, symbol: str, unit: str, meaning: str) -> dict[str, str]:
    return {"key": key, "symbol": symbol, "unit": unit, "meaning": meaning}


def _model_keys(arrays: dict[str, np.ndarray]) -> dict[str, str]:
    out = {}
    for key in arrays:
        base = key[len(_TEMPLATE) :] if key.startswith(_TEMPLATE) else key
        meaning = MODEL_KEYS.get(base, "model state")
        out[key] = f"prior template: {meaning}" if key.startswith(_TEMPLATE) else meaning
    return out


def _skill_keys() -> dict[str, str]:
    p = SKILL_PREFIX
    return {
        f"{p}prior/<array>": "the prior model's state (same keys as the model's arrays)",
        f"{p}contexts": "c_m of each held demonstration, (N, C)",
        f"{p}weights": "w_m of each held demonstration (eq. 4), (N, D*n_basis)",
        f"{p}demonstration_ids": "the demonstrations' ids in the store",
        f"{p}demo<k>/context": "c of demonstration k",
        f"{p}demo<k>/tau_inferred": "mu_tau given c before teaching (eqs. 14-17), (T, D)",
        f"{p}demo<k>/tau_final": "the final tau_D, the trajectory learned, (T, D)",
        f"{p}demo<k>/weights": "w_M added to the model",
        f"{p}demo<k>/it<j>/tau_desired": "tau_D tracked in iteration j",
        f"{p}demo<k>/it<j>/tau_robot": "tau_R",
        f"{p}demo<k>/it<j>/u_robot": "u_R (torque convention in the iteration's meta)",
        f"{p}demo<k>/it<j>/tau_human": "tau_HR, the replay with the person",
        f"{p}demo<k>/it<j>/disturbance": "the person's input at each replay step",
        f"{p}demo<k>/it<j>/tau_desired_next": "tau_D + alpha (tau_HR - tau_R), eq. 1",
        f"{p}demo<k>/it<j>/extras/<run>/<name>": "arrays the robot recorded (e.g. ee path)",
    }


# -- npz --------------------------------------------------------------------------------------


def export_npz(
    store: SkillStore,
    name: str,
    out: str | Path,
    *,
    force: bool = False,
    show_progress: bool | None = False,
) -> Path:
    """Write skill ``name`` as a model file that :func:`import_npz` reads back.

    The file is the current model as ``model.save`` writes it (its header and arrays), plus the
    header key ``"skill"`` (name, robot, scene, settings, the prior's header, every
    demonstration's and iteration's metadata, a map of every key to the docs' symbols) and the
    arrays ``skill.prior/<array>``, ``skill.contexts``, ``skill.weights``,
    ``skill.demonstration_ids``, ``skill.demo<k>/...`` (see :func:`_skill_keys`).
    """
    out = Path(out)
    _check_out(out, force, folder=False)
    skill = _collect(store, name, show_progress)
    header, arrays = _npz_payload(skill)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    os.close(fd)
    try:
        modelfile.write(tmp, header, arrays)  # fsynced, with the modes of a plain write
        _check_importable(Path(tmp), name)
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def _check_importable(file: Path, name: str) -> None:
    """Refuse to write an export whose skill data :func:`import_npz` would refuse."""
    with zipfile.ZipFile(file) as zf:
        size = sum(i.file_size for i in zf.infolist() if i.filename.startswith(SKILL_PREFIX))
    if size > MAX_IMPORT_BYTES:
        raise StoreError(
            f"skill {name!r} has {size} bytes of skill data, more than the {MAX_IMPORT_BYTES} an "
            "npz export may hold to be imported again; export it as csv or lerobot instead"
        )


def _npz_payload(skill: _Skill) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    info = skill.info
    head_header, head_arrays = skill.head
    prior_header, prior_arrays = skill.prior
    p = SKILL_PREFIX
    arrays: dict[str, np.ndarray] = dict(head_arrays)
    arrays[f"{p}demonstration_ids"] = np.array([d.id for d in skill.active], dtype=np.int64)
    for key, value in prior_arrays.items():
        arrays[f"{p}prior/{key}"] = value
    if skill.active:
        arrays[f"{p}contexts"] = np.stack([d.context for d in skill.active])
        arrays[f"{p}weights"] = np.stack([d.weights for d in skill.active])
    demos = []
    for k, (demo, iterations) in enumerate(zip(skill.active, skill.iterations, strict=True)):
        demos.append(_demo_meta(demo, iterations))
        arrays.update(_demo_arrays(f"{p}demo{k}", demo, iterations))
    cols = skill.columns()
    header = dict(head_header)
    header["skill"] = json.loads(
        models.dumps(
            {
                "format": NPZ_FORMAT,
                "version": NPZ_VERSION,
                "name": info.name,
                "robot": info.robot,
                "scene": cols.scene,
                "model_class": info.model_class,
                "settings": info.settings,
                "created": info.created,
                "head_id": info.head_id,
                "prior": prior_header,
                "demonstrations": demos,
                "torque_convention": skill.convention,
                "columns": {
                    "context": cols.context,
                    "joints": cols.joints,
                    "commands": cols.commands,
                    "commands_note": cols.commands_note,
                },
                "keys": {**_model_keys(head_arrays), **_skill_keys()},
            }
        )
    )
    return header, arrays


def _demo_meta(demo: Demonstration, iterations: list[IterationRecord]) -> dict[str, Any]:
    return {
        "id": demo.id,
        "teacher": demo.teacher,
        "alpha": demo.alpha,
        "dt": demo.dt,
        "started": demo.started,
        "finished": demo.finished,
        "n_iterations": len(iterations),
        "iterations": [
            {
                "index": it.index,
                "dt": it.dt,
                "convention": it.convention,
                "alpha": it.alpha,
                "updated": it.updated,
                "created": it.created,
                "extras": {ex: sorted(d) for ex, d in it.extras.items()},
            }
            for it in iterations
        ],
    }


def _demo_arrays(
    p: str, demo: Demonstration, iterations: list[IterationRecord]
) -> dict[str, np.ndarray]:
    data = {
        f"{p}/context": demo.context,
        f"{p}/tau_inferred": demo.tau_inferred,
        f"{p}/weights": demo.weights,
    }
    if demo.tau_final is not None:
        data[f"{p}/tau_final"] = demo.tau_final
    for j, it in enumerate(iterations):
        q = f"{p}/it{j}"
        for key in _ITERATION_ARRAYS:
            value = getattr(it, key)
            if value is not None:
                data[f"{q}/{key}"] = value
        for ex, arrays in it.extras.items():
            for key, value in arrays.items():
                data[f"{q}/extras/{ex}/{key}"] = value
    return data


# -- npz import -------------------------------------------------------------------------------


def _clean_text(text: Any, what: str) -> str:
    """``text`` with control and format characters (terminal escapes, ...) replaced by ``_``."""
    if not isinstance(text, str):
        raise StoreError(f"the exported {what} is not text: {text!r}")
    return "".join("_" if unicodedata.category(ch).startswith("C") else ch for ch in text)


def _member_bytes(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> int:
    """The bytes an ``.npy`` member's own header says it holds; checked against the zip's size."""
    fmt = np.lib.format
    with zf.open(info) as f:
        readers = {(1, 0): fmt.read_array_header_1_0, (2, 0): fmt.read_array_header_2_0}
        version = fmt.read_magic(f)
        if version not in readers:
            raise ModelFileError(f"member {info.filename} has .npy version {version}")
        shape, _, dtype = readers[version](f)  # reads the header only, not the data
        offset = f.tell()
    if dtype.hasobject:
        raise ModelFileError(f"member {info.filename} holds Python objects (pickle); refused")
    n = math.prod(shape) * dtype.itemsize
    if offset + n != info.file_size:
        raise ModelFileError(
            f"member {info.filename} says {offset + n} bytes in its header but "
            f"{info.file_size} in the zip directory"
        )
    return n


def _check_bounded(file: Path) -> None:
    """Refuse an npz whose members would decompress to more than the limits, before loading."""
    size = file.stat().st_size
    with zipfile.ZipFile(file) as zf:
        members = zf.infolist()
        declared = sum(m.file_size for m in members)
        limit = max(MAX_EXPANSION * size, 2**20)
        if declared > limit:
            raise ModelFileError(
                f"{file} ({size} bytes) would decompress to {declared} bytes, more than the "
                f"{limit} allowed (at most {MAX_EXPANSION} times the file); not loaded"
            )
        v2 = any(m.filename == "header.npy" for m in members)
        skill = sum(m.file_size for m in members if not v2 or m.filename.startswith(SKILL_PREFIX))
        if skill > MAX_IMPORT_BYTES:
            raise ModelFileError(
                f"{file}: its skill data would decompress to {skill} bytes, more than the "
                f"{MAX_IMPORT_BYTES} allowed (the model file limit); not loaded"
            )
        for m in members:
            if not m.filename.endswith(".npy"):
                raise ModelFileError(f"{file} has a member {m.filename!r} that is not an array")
            _member_bytes(zf, m)


def check_import_file(file: str | Path) -> str:
    """The cheap checks of an import, before anything is decompressed or a store is opened.

    Returns:
        ``"export"`` for a skill export (:func:`export_npz`, either version), ``"model"`` for
        a bare model file (``model.save``: a ``ContextualProMP`` or ``ContextualMixture``,
        imported by :func:`incremp.store.modelimport.import_model`).

    Raises:
        StoreError: the file is missing, a folder, not an npz (:data:`ONE_WAY`), or an npz
            that is neither a skill export nor an incremp model file.
        ModelFileError: a damaged, truncated or oversized npz.
    """
    file = Path(file)
    if file.is_dir():
        raise StoreError(f"{file} is a folder: {ONE_WAY}")
    if not file.exists():
        raise StoreError(f"no file {file} to import")
    if not zipfile.is_zipfile(file):
        raise StoreError(f"{file} is not an npz file: {ONE_WAY}")
    try:
        _check_bounded(file)
        return _check_kind(file)
    except (
        zipfile.BadZipFile,
        EOFError,
        OSError,
        ValueError,
        SyntaxError,
        tokenize.TokenError,
    ) as exc:  # the last two: a damaged .npy header
        if isinstance(exc, ModelFileError):
            raise
        raise ModelFileError(
            f"{file} is a damaged or truncated npz ({exc}); not imported"
        ) from None


#: ``header["format"]`` of a model file (``model.save``) -> the store's model class name.
MODEL_FORMATS = {
    "incremp.ContextualProMP": "ContextualProMP",
    "incremp.ContextualMixture": "ContextualMixture",
}


def _check_kind(file: Path) -> str:
    """``"export"`` or ``"model"`` from the file's small header alone; a foreign npz is refused."""
    with zipfile.ZipFile(file) as zf:
        names = set(zf.namelist())
        if "header.npy" not in names:
            if "format.npy" not in names:
                raise StoreError(
                    f"{file} is not an incremp skill export (no '{NPZ_FORMAT}' marker) nor an "
                    "incremp model file (no header)"
                )
            return "export"  # version 1 (checked when it is read)
        info = zf.getinfo("header.npy")
        if info.file_size > modelfile.MAX_HEADER_BYTES:
            raise ModelFileError(
                f"{file}: the header entry is {info.file_size} bytes, above "
                f"{modelfile.MAX_HEADER_BYTES}"
            )
        with zf.open(info) as f:
            text = str(np.lib.format.read_array(f, allow_pickle=False)[()])
    try:
        header = json.loads(text)
    except ValueError as exc:
        raise ModelFileError(f"{file} has an unreadable header ({exc})") from None
    if not isinstance(header, dict):
        raise ModelFileError(f"{file} has a header that is not a JSON object")
    skill = header.get("skill")
    if isinstance(skill, dict) and skill.get("format") == NPZ_FORMAT:
        return "export"
    if header.get("format") in MODEL_FORMATS:
        return "model"
    raise StoreError(
        f"{file} is neither an incremp skill export nor an incremp model file (its header's "
        f"format is {header.get('format')!r}; a model file has one of "
        f"{', '.join(map(repr, MODEL_FORMATS))})"
    )


def read_export(file: str | Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """``(header, arrays)`` of an npz export, checked for size before anything is decompressed.

    Version-1 exports (``format``/``skill`` arrays, ``prior/``, ``head/``) are converted to the
    version-2 layout.

    Raises:
        StoreError: the file is missing, a folder, not an npz (:data:`ONE_WAY`), or not an
            incremp skill export.
        ModelFileError: a damaged, truncated or oversized npz.
    """
    file = Path(file)
    if check_import_file(file) == "model":
        raise StoreError(
            f"{file} is an incremp model file (model.save), not a skill export: import it with "
            "incremp.store.modelimport.import_model (incremp skills import FILE --name NAME "
            "--scenario SCENARIO)"
        )
    with zipfile.ZipFile(file) as zf:
        version2 = "header.npy" in zf.namelist()
    if version2:  # a model file: the model file format's own bounded reader
        return modelfile.read(file, _export_limits, extras=True)
    try:
        with np.load(file, allow_pickle=False) as npz:  # sizes checked by check_import_file
            arrays = {k: npz[k] for k in npz.files}
    except (zipfile.BadZipFile, EOFError, ValueError, OSError) as exc:
        raise ModelFileError(
            f"{file} is a damaged or truncated npz ({exc}); not imported"
        ) from None
    return _from_version1(file, arrays)


def _export_limits(header: dict[str, Any]) -> dict[str, int]:
    """The head model's ``file_limits`` (its class named in the export's ``skill`` header)."""
    skill = header.get("skill")
    name = skill.get("model_class") if isinstance(skill, dict) else None
    if not isinstance(name, str):
        raise ModelFileError("the skill export's header names no model class")
    return models.model_class(name).file_limits(header)


def _from_version1(file: Path, a: dict[str, np.ndarray]) -> tuple[dict, dict]:
    """Convert a version-1 export's arrays to the version-2 ``(header, arrays)``."""
    if "format" not in a or str(a["format"]) != NPZ_FORMAT:
        raise StoreError(f"{file} is not an incremp skill export (no '{NPZ_FORMAT}' marker)")
    try:
        if int(a["version"]) != 1:
            raise StoreError(f"{file}: version {int(a['version'])} without a model header")
        skill = json.loads(str(a["skill"]))
        head_header = json.loads(str(a["head/header"]))
        skill["prior"] = json.loads(str(a["prior/header"]))
        n = len(a["demonstration_ids"])
        demos = []
        for k in range(n):
            meta = json.loads(str(a[f"demo{k}/meta"]))
            meta["iterations"] = [
                json.loads(str(a[f"demo{k}/it{j}/meta"])) for j in range(meta["n_iterations"])
            ]
            demos.append(meta)
    except KeyError as exc:
        raise StoreError(f"{file} is an incomplete skill export (missing {exc})") from None
    except json.JSONDecodeError as exc:
        raise StoreError(f"{file} is a damaged skill export (bad JSON: {exc})") from None
    except (TypeError, ValueError, AttributeError) as exc:  # e.g. a `version` array, a list meta
        raise StoreError(f"{file} is a damaged skill export ({exc})") from None
    skill.update(format=NPZ_FORMAT, version=1, demonstrations=demos)
    arrays = {k[5:]: v for k, v in a.items() if k.startswith("head/") and k != "head/header"}
    for k, v in a.items():
        if k.startswith(("prior/", "demo")) and not k.endswith(("/meta", "/header")):
            arrays[SKILL_PREFIX + k] = v
        elif k in ("contexts", "weights", "demonstration_ids"):
            arrays[SKILL_PREFIX + k] = v
    return {**head_header, "skill": skill}, arrays


def import_npz(
    store: SkillStore,
    file: str | Path,
    *,
    name: str | None = None,
    show_progress: bool | None = False,
) -> str:
    """Create a skill from an :func:`export_npz` file; returns its name.

    The skill gets the exported prior as its prior snapshot, then every demonstration with its
    iterations and an ``update`` snapshot computed by ``partial_fit_weights`` (so its history is
    a valid replay). The final model must equal the exported current model to
    :data:`~incremp.store.skills.REBUILD_TOLERANCE` (relative), else nothing is imported. The
    name and robot are cleaned of control characters (terminal escapes).

    Raises:
        StoreError: not an incremp export (csv, parquet, a folder: :data:`ONE_WAY`), a newer
            export version, inconsistent contents, or a skill of that name exists already.
        ModelFileError: a damaged, truncated or oversized npz.
    """
    file = Path(file)
    header, arrays = read_export(file)
    skill = header["skill"]
    version = skill.get("version")
    if not isinstance(version, int) or version > NPZ_VERSION:
        raise StoreError(
            f"{file} is a version-{version} export; this incremp reads version {NPZ_VERSION}"
        )
    try:
        return _replay(store, file, header, arrays, name, show_progress)
    except UnknownNameError:
        raise
    except KeyError as exc:
        raise StoreError(f"{file} is an incomplete skill export (missing {exc})") from None
    except (TypeError, ValueError) as exc:
        raise StoreError(f"{file} is a damaged skill export ({exc})") from None


def _replay(store, file, header, arrays, name, show_progress) -> str:
    from incremp.store.skills import REBUILD_TOLERANCE

    skill = header["skill"]
    p = SKILL_PREFIX
    head = ({k: v for k, v in header.items() if k != "skill"}, _model_arrays(arrays))
    prior = (
        skill["prior"],
        {k[len(p) + 6 :]: v for k, v in arrays.items() if k.startswith(f"{p}prior/")},
    )
    target = _clean_text(name if name is not None else skill["name"], "skill name")
    robot = _clean_text(skill["robot"], "robot")
    model = models.from_state(skill["model_class"], *prior)
    extra = {k: v for k, v in skill["settings"].items() if k != "model"}
    demos = skill["demonstrations"]
    with store.transaction():
        if store.has_skill(target):
            raise StoreError(
                f"a skill named {target!r} already exists in {store.path}; "
                "import it under another name (--name)"
            )
        store.create_skill(
            target, models.from_state(skill["model_class"], *prior), robot=robot, settings=extra
        )
        head_id = store.skill(target).head_id
        for k in progress(range(len(demos)), desc=f"importing {target}", enabled=show_progress):
            head_id = _replay_demo(store, target, arrays, f"{p}demo{k}", demos[k], model, head_id)
        diff = models.state_difference(models.state_of(model), head)
        if not diff <= REBUILD_TOLERANCE:
            raise StoreError(
                f"{file}: replaying its {len(demos)} demonstrations does not give its model "
                f"(relative difference {diff:.3g} > {REBUILD_TOLERANCE:g}); not imported"
            )
    return target


def _model_arrays(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {k: v for k, v in arrays.items() if not k.startswith(SKILL_PREFIX)}


def _replay_demo(store, target, arrays, p, meta, model, head_id) -> int:
    demo_id = store.begin_demonstration(
        target,
        arrays[f"{p}/context"],
        arrays[f"{p}/tau_inferred"],
        dt=meta["dt"],
        teacher=meta["teacher"],
        alpha=meta["alpha"],
        started=meta["started"],
    )
    for j, im in enumerate(meta["iterations"]):
        store.add_iteration(
            demo_id, _iteration(arrays, f"{p}/it{j}", im), alpha=im["alpha"], created=im["created"]
        )
    w = arrays[f"{p}/weights"]
    model.partial_fit_weights(w, arrays[f"{p}/context"])
    return store.commit_update(
        demo_id,
        w,
        model,
        expected_head=head_id,
        tau_final=arrays.get(f"{p}/tau_final"),
        finished=meta["finished"],
    ).id


def _iteration(arrays, q: str, im: dict[str, Any]):
    from incremp.teaching.protocols import CommandProfile, Execution, Trajectory
    from incremp.teaching.refinement import Iteration

    def get(key):
        return arrays.get(f"{q}/{key}")

    def extras(ex):
        return {key: arrays[f"{q}/extras/{ex}/{key}"] for key in im.get("extras", {}).get(ex, [])}

    dt = im["dt"]
    commands = CommandProfile(get("u_robot"), dt, im["convention"])
    tracked = Execution(Trajectory(get("tau_robot"), dt), commands, None, extras("tracked"))
    replayed = None
    if get("tau_human") is not None:
        replayed = Execution(
            Trajectory(get("tau_human"), dt), commands, get("disturbance"), extras("replayed")
        )
    return Iteration(
        im["index"],
        Trajectory(get("tau_desired"), dt),
        tracked,
        replayed,
        bool(im["updated"]),
        Trajectory(get("tau_desired_next"), dt),
    )


# -- csv --------------------------------------------------------------------------------------


def _last(iterations: list[IterationRecord]) -> IterationRecord | None:
    return iterations[-1] if iterations else None


def _episode_arrays(demo: Demonstration, last: IterationRecord | None):
    """A demonstration's final ``tau_D``, its last iteration's ``tau_R`` and ``u_R``, and ``dt``.

    A demonstration without iterations (its ``tau_D`` was accepted as inferred, nothing was
    tracked) gets ``tau_R = tau_D`` and ``u_R = 0``: nothing was run, so nothing deviated.
    """
    tau_d = demo.tau_final if demo.tau_final is not None else demo.tau_inferred
    dt = demo.dt if demo.dt is not None else (last.dt if last is not None else None)
    if dt is None:
        raise StoreError(f"demonstration {demo.id} has no time step")
    if last is None:
        return tau_d, tau_d.copy(), None, float(dt)
    return tau_d, last.tau_robot, last.u_robot, float(dt)


def _episodes(skill: _Skill) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, float]]:
    """Per held demonstration: ``tau_D``, ``tau_R``, ``u_R``, ``dt`` (one width for all)."""
    raw = [
        _episode_arrays(d, _last(i)) for d, i in zip(skill.active, skill.iterations, strict=True)
    ]
    n_u = skill.n_commands
    out = [(a, b, u if u is not None else np.zeros((a.shape[0], n_u)), dt) for a, b, u, dt in raw]
    shapes = {(a.shape[1], b.shape[1], u.shape[1]) for a, b, u, _ in out}
    if len(shapes) > 1:
        raise StoreError(f"the demonstrations of {skill.info.name!r} have different dimensions")
    return out


def export_csv(
    store: SkillStore,
    name: str,
    out: str | Path,
    *,
    force: bool = False,
    show_progress: bool | None = False,
) -> Path:
    """One CSV row per time step of each demonstration the current model holds.

    Columns (see :func:`column_table`, written to the sidecar ``<out>.json``):
    ``episode_index`` (0..N-1), ``demonstration_id`` (the store's), ``step``, ``time``,
    ``context.<name>``, ``tau_desired.<joint>``, ``tau_robot.<joint>``, ``u_robot.<actuator>``
    (``tau_desired`` is the final ``tau_D``; ``tau_robot``/``u_robot`` come from the last
    iteration, which tracked it). Numbers are written with full precision.
    """
    out = Path(out)
    sidecar = out.with_name(out.name + ".json")
    _check_out(out, force, folder=False)
    _check_out(sidecar, force, folder=False)
    skill = _collect(store, name, show_progress)
    _refuse_empty(skill, "csv")
    table = column_table(skill)
    text = io.StringIO(newline="")
    writer = csv.writer(text)
    writer.writerow([c["key"] for c in table])
    for k, (demo, (tau_d, tau_r, u, dt)) in enumerate(
        zip(skill.active, _episodes(skill), strict=True)
    ):
        for t in range(tau_d.shape[0]):
            writer.writerow(
                [k, demo.id, t, repr(round(t * dt, 12))]
                + [repr(float(x)) for x in demo.context]
                + [repr(float(x)) for x in tau_d[t]]
                + [repr(float(x)) for x in tau_r[t]]
                + [repr(float(x)) for x in u[t]]
            )
    meta = _sidecar(skill, table)
    _atomic_file(sidecar, lambda f: f.write((json.dumps(meta, indent=1) + "\n").encode()))
    return _atomic_file(out, lambda f: f.write(text.getvalue().encode()))


def _sidecar(skill: _Skill, table: list[dict[str, str]]) -> dict[str, Any]:
    return {
        "skill": skill.info.name,
        "robot": skill.info.robot,
        "scene": skill.columns().scene,
        "torque_convention": skill.convention,
        "conventions": {
            "total": "u_R is everything the actuators produce, gravity compensation included",
            "gravity_excluded": "u_R excludes gravity, which the robot adds itself (Franka)",
            "force": "u_R are generalized forces on a point mass (the 2D particle)",
        },
        "notation": "docs/notation.md; why each column exists: docs/store.md",
        "columns": table,
    }


# -- LeRobot v3 -------------------------------------------------------------------------------


def _stats(values: np.ndarray) -> dict[str, list]:
    """LeRobot per-feature statistics of ``(n_frames, dim)`` finite values."""
    v = np.asarray(values, dtype=np.float64)
    if v.ndim == 1:
        v = v[:, None]
    q = {
        f"q{int(p * 100):02d}": np.quantile(v, p, axis=0).tolist()
        for p in (0.01, 0.1, 0.5, 0.9, 0.99)
    }
    return {
        "min": v.min(axis=0).tolist(),
        "max": v.max(axis=0).tolist(),
        "mean": v.mean(axis=0).tolist(),
        "std": v.std(axis=0).tolist(),
        "count": [int(v.shape[0])],
        **q,
    }


def _fps(dt: float) -> int | float:
    exact = 1.0 / dt
    return round(exact) if math.isclose(exact, round(exact), rel_tol=1e-9) else exact


def _hf_feature(ft: dict[str, Any]) -> dict[str, Any]:
    """The Hugging Face ``datasets`` feature LeRobot makes of a feature (shape (1,): a scalar)."""
    value = {"dtype": ft["dtype"], "_type": "Value"}
    if tuple(ft["shape"]) == (1,):
        return value
    return {"feature": value, "length": int(ft["shape"][0]), "_type": "List"}


def _frames(skill: _Skill) -> tuple[dict[str, np.ndarray], list[int], float]:
    """The per-frame columns ``(n_frames, width)`` of a LeRobot export, lengths, dt."""
    episodes = _episodes(skill)
    dts = {round(e[3], 12) for e in episodes}
    if len(dts) > 1:
        raise StoreError(
            f"the demonstrations of {skill.info.name!r} have different time steps {sorted(dts)}"
        )
    lengths = [e[0].shape[0] for e in episodes]
    frame_index = np.concatenate([np.arange(n) for n in lengths]).astype(np.int64)
    dt = episodes[0][3]
    values = {
        "action": np.concatenate([e[0] for e in episodes]),
        "observation.state": np.concatenate([e[1] for e in episodes]),
        "observation.effort": np.concatenate([e[2] for e in episodes]),
        "observation.environment_state": np.concatenate(
            [
                np.repeat(d.context[None, :], n, 0)
                for d, n in zip(skill.active, lengths, strict=True)
            ]
        ),
        "timestamp": (frame_index * dt).astype(np.float32),
        "frame_index": frame_index,
        "episode_index": np.concatenate([np.full(n, k, np.int64) for k, n in enumerate(lengths)]),
        "index": np.arange(sum(lengths), dtype=np.int64),
        "task_index": np.zeros(sum(lengths), np.int64),
    }
    return values, lengths, dt


def _features(skill: _Skill) -> dict[str, dict[str, Any]]:
    cols = skill.columns()
    names = {
        "action": [f"tau_desired.{n}" for n, _ in cols.joints],
        "observation.state": [f"tau_robot.{n}" for n, _ in cols.joints],
        "observation.effort": [f"u_robot.{n}" for n, _ in cols.commands],
        "observation.environment_state": [f"context.{n}" for n, _ in cols.context],
    }
    features: dict[str, dict[str, Any]] = {
        key: {"dtype": "float32", "shape": [len(v)], "names": v} for key, v in names.items()
    }
    features["timestamp"] = {"dtype": "float32", "shape": [1], "names": None}
    for key in ("frame_index", "episode_index", "index", "task_index"):
        features[key] = {"dtype": "int64", "shape": [1], "names": None}
    return features


def export_lerobot(
    store: SkillStore,
    name: str,
    out: str | Path,
    *,
    force: bool = False,
    show_progress: bool | None = False,
) -> Path:
    """Write skill ``name`` as a LeRobotDataset v3.0 folder ``out`` (see the module docstring).

    A feature one value wide (the particle's one command, a golf skill's one context) is a plain
    float column declared ``shape: [1]``, as LeRobot's own writer stores it; the parquet files
    carry the ``huggingface`` features entry in their schema metadata.

    Raises:
        StoreError: pyarrow is missing (``pip install incremp[export]``), ``out`` exists and is
            not empty (and not ``force``), the skill holds no demonstrations, or the
            demonstrations do not share one time step and shape.
    """
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        raise StoreError(
            "the LeRobot export needs pyarrow: pip install 'incremp[export]'"
        ) from None
    out = Path(out)
    _check_out(out, force, folder=True)
    skill = _collect(store, name, show_progress)
    _refuse_empty(skill, "lerobot")
    values, lengths, dt = _frames(skill)
    features = _features(skill)
    return _atomic_folder(
        out, lambda root: _write_lerobot(root, skill, values, lengths, dt, features)
    )


def _write_lerobot(root: Path, skill: _Skill, values, lengths, dt, features) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    def column(key: str, v: np.ndarray):
        ft = features[key]
        dtype = pa.float32() if ft["dtype"] == "float32" else pa.int64()
        flat = np.asarray(v).astype(np.float32 if ft["dtype"] == "float32" else np.int64)
        if tuple(ft["shape"]) == (1,):
            return pa.array(flat.reshape(-1), dtype)
        return pa.FixedSizeListArray.from_arrays(pa.array(flat.reshape(-1), dtype), ft["shape"][0])

    data = pa.table({k: column(k, v) for k, v in values.items()})
    hf = {"info": {"features": {k: _hf_feature(ft) for k, ft in features.items()}}}
    data = data.replace_schema_metadata({b"huggingface": json.dumps(hf).encode()})
    (root / "data" / "chunk-000").mkdir(parents=True)
    (root / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    pq.write_table(data, root / "data" / "chunk-000" / "file-000.parquet")
    pq.write_table(
        _episodes_table(skill, values, lengths),
        root / "meta" / "episodes" / "chunk-000" / "file-000.parquet",
    )
    pq.write_table(_tasks_table(skill.info.name), root / "meta" / "tasks.parquet")
    info = _info_json(skill, features, lengths, dt)
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4) + "\n")
    stats = {k: _stats(v) for k, v in values.items()}
    (root / "meta" / "stats.json").write_text(json.dumps(stats, indent=4) + "\n")


def _episodes_table(skill: _Skill, values, lengths):
    import pyarrow as pa

    n = len(lengths)
    starts = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    cols: dict[str, list] = {
        "episode_index": list(range(n)),
        "tasks": [[skill.info.name] for _ in range(n)],
        "length": lengths,
        "data/chunk_index": [0] * n,
        "data/file_index": [0] * n,
        "dataset_from_index": starts[:-1].tolist(),
        "dataset_to_index": starts[1:].tolist(),
        "meta/episodes/chunk_index": [0] * n,
        "meta/episodes/file_index": [0] * n,
        "incremp/demonstration_id": [d.id for d in skill.active],
        "incremp/context": [d.context.tolist() for d in skill.active],
    }
    for k in range(n):
        for key, v in values.items():
            for stat, value in _stats(v[starts[k] : starts[k + 1]]).items():
                cols.setdefault(f"stats/{key}/{stat}", []).append(value)
    return pa.table(
        {
            k: pa.array(v, pa.list_(pa.string())) if k == "tasks" else pa.array(v)
            for k, v in cols.items()
        }
    )


def _tasks_table(task: str):
    """tasks.parquet: LeRobot reads it with pandas, the task string as the index named "task"."""
    import pyarrow as pa

    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": "task",
                "field_name": "task",
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }
    tasks = pa.table({"task_index": pa.array([0], pa.int64()), "task": pa.array([task])})
    return tasks.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


def _info_json(skill: _Skill, features, lengths, dt) -> dict[str, Any]:
    n = len(lengths)
    table = column_table(skill)
    return {
        "codebase_version": LEROBOT_VERSION,
        "robot_type": skill.info.robot or None,
        "total_episodes": n,
        "total_frames": int(sum(lengths)),
        "total_tasks": 1,
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": _fps(dt),
        "splits": {"train": f"0:{n}"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": None,
        "features": features,
        "incremp": {
            "skill": skill.info.name,
            "model_class": skill.info.model_class,
            "dt": dt,
            "head_snapshot": skill.info.head_id,
            **{k: v for k, v in _sidecar(skill, table).items() if k not in ("skill",)},
        },
    }
