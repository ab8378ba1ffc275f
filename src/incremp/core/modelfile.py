"""The model file format shared by every model: an ``.npz`` of arrays plus a JSON header.

No pickle anywhere: arrays are plain numeric ``.npy`` entries, the header is one unicode string
entry named ``header``. Writes go to a temporary name, are flushed to disk and renamed, so a crash
never leaves half a file under the target name (the old file stays whole until the rename).

**Reading is bounded before anything is decompressed.** :func:`read` opens the zip directory,
reads the header entry (at most :data:`MAX_HEADER_BYTES`), lets the model class turn the header
into the largest number of elements each array may have (:func:`check_header` and the model's
``file_limits``; header dimensions are bounded by :data:`MAX_DIM`), and refuses any entry whose
declared size or ``.npy`` shape exceeds its limit, before reading its data. A zip entry cannot
decompress to more than its declared size (the zip reader stops there and checks the CRC), so a
2 MB "decompression bomb" is refused at its directory entry instead of taking 2 GB of memory.
Entries whose name starts with :data:`EXTRA_PREFIX` (``skill.``: what a skill export adds beside
the model) are skipped by model loading (bounded in total by :data:`MAX_EXTRA_BYTES`), or read
with ``extras=True``; header keys a model does not know are ignored, so one file serves
``ContextualProMP.load`` and ``skills import``. Every failure is a
:class:`~incremp.errors.ModelFileError`, never a MemoryError or an internal TypeError.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import tokenize
import zipfile
import zlib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from incremp.errors import ModelFileError

#: Largest header entry read (bytes of its ``.npy``).
MAX_HEADER_BYTES = 1 << 20
#: Largest joint dimension (``n_dims * n_basis + n_context``) a header may declare.
MAX_DIM = 4096
#: Largest total size of all arrays read from one file, in bytes.
MAX_FILE_BYTES = 1 << 30
#: Prefix of the extra entries a skill export writes beside the model's arrays.
EXTRA_PREFIX = "skill."
#: Largest total declared size of the extra entries.
MAX_EXTRA_BYTES = 64 << 20
_NPY_OVERHEAD = 4096  # bytes of an .npy header beyond the data, at most
_NUMERIC_KINDS = "biuf"

#: ``header -> {array name: largest number of elements}`` (a model class's ``file_limits``).
Limits = Callable[[dict[str, Any]], Mapping[str, int]]


def write(path: str | os.PathLike, header: dict[str, Any], arrays: dict[str, NDArray]) -> Path:
    """Write ``header`` (JSON-able) and ``arrays`` to ``path`` atomically; returns the path.

    The file is written under a temporary name in the same folder, flushed to disk
    (``fsync``) and renamed over ``path``: readers see the old file or the new one, whole.
    """
    path = Path(path)
    if "header" in arrays:
        raise ValueError("'header' is reserved for the JSON header; rename that array")
    payload = {"header": np.array(json.dumps(header, sort_keys=True))}
    payload.update(arrays)
    folder = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **payload)
            f.flush()
            os.fsync(f.fileno())  # the bytes are on disk before the name points at them
        os.chmod(tmp, 0o666 & ~umask())  # mkstemp's 0600 would make the file private
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    _fsync_dir(folder)
    return path


def umask() -> int:
    """The process's umask: the mode bits a file or folder created in place would not get.

    Read from ``/proc/self/status`` where it can be (setting it to read it, the fallback, changes
    it for every thread for a moment).
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _fsync_dir(folder: Path) -> None:
    """Make the rename durable (best effort: not every platform can open a folder)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def check_header(header: Any, fmt: str, schema_version: int, *, what: str = "model") -> int:
    """Check a header's ``format`` and ``schema_version``; returns the version.

    Raises:
        ModelFileError: for a header that is not a JSON object, a foreign format, an invalid
            version or one newer than ``schema_version``.
    """
    if not isinstance(header, dict) or header.get("format") != fmt:
        got = header.get("format") if isinstance(header, dict) else type(header).__name__
        raise ModelFileError(
            f"not an incremp {fmt.split('.')[-1]} (format {got!r}, expected {fmt!r})"
        )
    version = header.get("schema_version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise ModelFileError(f"invalid schema_version {version!r} (expected an integer >= 1)")
    if version > schema_version:
        raise ModelFileError(
            f"{what} file has schema_version {version}, newer than the supported "
            f"{schema_version}: upgrade incremp to read it"
        )
    return version


def header_int(header: dict[str, Any], key: str, low: int, high: int) -> int:
    """``header[key]`` as an int in ``[low, high]``; ModelFileError naming the key otherwise."""
    value = header.get(key)
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ModelFileError(
            f"header entry {key!r} must be an integer in [{low}, {high}], got {value!r}"
        )
    return value


def check_dims(header: dict[str, Any]) -> int:
    """The joint dimension ``n_dims * n_basis + n_context`` of a header, bounded by MAX_DIM."""
    n_dims = header_int(header, "n_dims", 1, MAX_DIM)
    n_basis = header_int(header, "n_basis", 1, MAX_DIM)
    n_context = header_int(header, "n_context", 1, MAX_DIM)
    dim = n_dims * n_basis + n_context
    if dim > MAX_DIM:
        raise ModelFileError(
            f"header declares a joint of dimension {dim} (n_dims {n_dims} x n_basis {n_basis} + "
            f"n_context {n_context}), above the limit {MAX_DIM}"
        )
    return dim


def read(
    path: str | os.PathLike, limits: Limits | None = None, *, extras: bool = False
) -> tuple[dict[str, Any], dict[str, NDArray]]:
    """Read ``(header, arrays)`` written by :func:`write`, bounded (see the module docstring).

    Args:
        path: the file.
        limits: the model class's ``header -> {name: max elements}``; arrays not named there are
            not read. None reads every entry (each bounded by :data:`MAX_FILE_BYTES` in total).
        extras: also read the ``skill.`` entries (bounded by :data:`MAX_EXTRA_BYTES`).

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        ModelFileError: if the file is truncated, not an ``.npz``, has no readable header, or an
            entry is larger than its header allows.
    """
    path = Path(path)
    if path.is_dir():
        raise ModelFileError(f"{path} is a folder, not an incremp model file")
    try:
        with zipfile.ZipFile(path) as zf:
            return _read_zip(path, zf, limits, extras)
    except (FileNotFoundError, PermissionError, ModelFileError):
        raise
    except zipfile.BadZipFile as err:
        if _is_npy(path):
            raise ModelFileError(
                f"{path} is a single .npy array, not an incremp model file"
            ) from err
        raise ModelFileError(f"{path} is not a readable incremp model file ({err})") from err
    except (
        zlib.error,
        EOFError,
        OSError,
        ValueError,
        KeyError,
        NotImplementedError,
        RuntimeError,
        OverflowError,
        TypeError,
        SyntaxError,  # a damaged .npy header (numpy parses it with ast/tokenize)
        tokenize.TokenError,
    ) as err:
        raise ModelFileError(f"{path} is not a readable incremp model file ({err})") from err


def _is_npy(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(6) == b"\x93NUMPY"
    except OSError:
        return False


def _read_zip(
    path: Path, zf: zipfile.ZipFile, limits: Limits | None, extras: bool
) -> tuple[dict[str, Any], dict[str, NDArray]]:
    infos = {i.filename[:-4]: i for i in zf.infolist() if i.filename.endswith(".npy")}
    if "header" not in infos:
        raise ModelFileError(f"{path} has no 'header' entry: not an incremp model file")
    header = _read_header(path, zf, infos.pop("header"))
    budget = _budget(path, header, infos, limits)
    arrays: dict[str, NDArray] = {}
    extra_total = 0
    for name, info in infos.items():
        if name.startswith(EXTRA_PREFIX):
            extra_total += info.file_size
            if extra_total > MAX_EXTRA_BYTES:
                raise ModelFileError(
                    f"{path}: the {EXTRA_PREFIX}* entries declare more than {MAX_EXTRA_BYTES} bytes"
                )
            if extras:
                arrays[name] = _read_npy(path, zf, info, info.file_size, allow_text=True)
        elif name in budget:
            arrays[name] = _read_npy(path, zf, info, budget[name])
    return header, arrays


def _budget(
    path: Path, header: dict[str, Any], infos: dict[str, zipfile.ZipInfo], limits: Limits | None
) -> dict[str, int]:
    """``{name: max elements}`` of the entries to read, each checked against its declared size."""
    if limits is None:
        budget = {n: MAX_FILE_BYTES for n in infos if not n.startswith(EXTRA_PREFIX)}
        total = sum(infos[n].file_size for n in budget)
        if total > MAX_FILE_BYTES:
            raise ModelFileError(f"{path} declares {total} bytes of arrays, above {MAX_FILE_BYTES}")
        return budget
    budget = dict(limits(header))
    for name, count in budget.items():
        info = infos.get(name)
        if info is not None and info.file_size > 8 * count + _NPY_OVERHEAD:
            raise ModelFileError(
                f"{path}: entry {name!r} declares {info.file_size} bytes; its header allows at "
                f"most {count} elements"
            )
    return budget


def _read_header(path: Path, zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> dict[str, Any]:
    if info.file_size > MAX_HEADER_BYTES:
        raise ModelFileError(
            f"{path}: the header entry is {info.file_size} bytes, above {MAX_HEADER_BYTES}"
        )
    raw = _read_npy(path, zf, info, MAX_HEADER_BYTES, allow_text=True)
    if raw.ndim != 0 or raw.dtype.kind != "U":
        raise ModelFileError(
            f"{path} has an unreadable header (a {raw.dtype} array of shape {raw.shape}, "
            "expected one JSON string)"
        )
    try:
        header = json.loads(str(raw[()]))
    except (ValueError, RecursionError) as err:
        raise ModelFileError(f"{path} has an unreadable header ({err})") from err
    if not isinstance(header, dict):
        raise ModelFileError(f"{path} has a header that is not a JSON object")
    return header


def _read_npy(
    path: Path,
    zf: zipfile.ZipFile,
    info: zipfile.ZipInfo,
    max_count: int,
    *,
    allow_text: bool = False,
) -> NDArray:
    """One ``.npy`` entry, its shape and dtype checked before its data is read."""
    name = info.filename[:-4]
    with zf.open(info) as f:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
        else:
            raise ModelFileError(f"{path}: entry {name!r} has .npy version {version}")
        kinds = _NUMERIC_KINDS + ("U" if allow_text else "")
        if dtype.hasobject or dtype.kind not in kinds or dtype.fields is not None:
            raise ModelFileError(f"{path}: entry {name!r} has dtype {dtype}, expected numbers")
        count = math.prod(shape)
        if count > max_count:
            raise ModelFileError(
                f"{path}: entry {name!r} has shape {shape}, above the {max_count} elements its "
                "header allows"
            )
        nbytes = count * dtype.itemsize
        if nbytes > info.file_size:
            raise ModelFileError(f"{path}: entry {name!r} is truncated")
        data = f.read(nbytes)
        if len(data) != nbytes or f.read(1):
            raise ModelFileError(
                f"{path}: entry {name!r} does not match its declared shape {shape}"
            )
    order = "F" if fortran else "C"
    return np.frombuffer(data, dtype=dtype).reshape(shape, order=order).copy()
