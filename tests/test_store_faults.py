"""Issue 15, store side: nothing in a file, a stale writer or an extreme demonstration breaks it.

- every commit names the head it was based on; a stale writer is refused and history never
  diverges from the model;
- an update whose result overflows (or is out of the stated bounds) is refused before anything
  is written; the skill keeps loading, showing and undoing;
- names from the store are printed escaped; a damaged ``.npy`` header is a ``StoreError``;
- SQLite failures are told apart by their error name: busy, read-only file system, disk full;
- durability settings and rollback are what the docs say (mutants ``synchronous=OFF`` and
  ``ROLLBACK -> COMMIT`` fail here).
"""

from __future__ import annotations

import contextlib
import inspect
import os
import sqlite3
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest

from incremp.cli import main
from incremp.core.contextual import ContextualProMP
from incremp.errors import NonFiniteError, StoreError
from incremp.store import SkillStore, db, models, open_store, skills
from incremp.store.arrays import from_npy, to_npy
from store_helpers import BACKENDS, store_location, teach_into

IS_ROOT = os.geteuid() == 0


@pytest.fixture(params=BACKENDS)
def location(request, tmp_path):
    """A new store location, once per backend (an SQLite file; a PostgreSQL database)."""
    return store_location(request.param, tmp_path)


@pytest.fixture
def taught(location):
    """Skill 'reach' with 3 contexts, once per backend."""
    teach_into(location, n_contexts=3)
    return location


@pytest.fixture
def taught_file(tmp_path):
    """The same in an SQLite file (tests that edit or break the file itself)."""
    path = tmp_path / "skills.db"
    teach_into(path, n_contexts=3)
    return path


def _teach_one(store: SkillStore, name: str, seed: int, base=None):
    """Begin a demonstration and update a copy of the head model with made-up weights."""
    model, head = base if base is not None else store.model_and_head(name)
    rng = np.random.default_rng(seed)
    c = rng.uniform(-2, 2, size=model.n_context)
    demo = store.begin_demonstration(name, c, np.zeros((10, model.n_dims)), dt=0.01)
    w = rng.normal(size=model.n_weights)
    new = model.copy()
    new.partial_fit_weights(w, c)
    return demo, w, new, head


def _rows(where) -> dict[str, list]:
    """Every row of the tables that hold skills and model states (either backend)."""
    order = {"skills": "id", "snapshots": "id", "snapshot_arrays": "snapshot_id, name"}
    with open_store(where, read_only=True) as store:
        return {
            t: [tuple(r) for r in store.conn.execute(f"SELECT * FROM {t} ORDER BY {o}").fetchall()]
            for t, o in order.items()
        }


# -- head-checked commits -----------------------------------------------------------------


def test_commit_update_requires_the_expected_head(taught):
    param = inspect.signature(SkillStore.commit_update).parameters["expected_head"]
    assert param.default is inspect.Parameter.empty
    with open_store(taught) as store:
        demo, w, model, _ = _teach_one(store, "reach", 1)
        with pytest.raises(TypeError, match="expected_head"):
            store.commit_update(demo, w, model)


def test_two_stale_writers_cannot_diverge_history_from_the_model(taught):
    with open_store(taught) as a, open_store(taught) as b:
        base_a, base_b = a.model_and_head("reach"), b.model_and_head("reach")
        assert base_a[1].id == base_b[1].id
        demo_a, w_a, model_a, head_a = _teach_one(a, "reach", 1, base_a)
        demo_b, w_b, model_b, head_b = _teach_one(b, "reach", 2, base_b)
        a.commit_update(demo_a, w_a, model_a, expected_head=head_a.id)
        n = len(b.snapshots("reach"))
        with pytest.raises(StoreError, match="changed while it was being taught"):
            b.commit_update(demo_b, w_b, model_b, expected_head=head_b.id)
        assert len(b.snapshots("reach")) == n
        assert not b.demonstration(demo_b).complete
        assert b.verify("reach") == 0.0
        model, head = b.model_and_head("reach")
        assert models.state_difference(models.state_of(model), b.state(head.id)) == 0.0
        assert models.state_difference(models.state_of(model), models.state_of(model_a)) == 0.0


# -- every update is checked before it is committed ----------------------------------------


def test_extreme_weights_are_refused_and_the_skill_keeps_working(taught, capsys):
    rng = np.random.default_rng(0)
    before = _rows(taught)
    with open_store(taught) as store:
        for _ in range(3):  # teaching these would overflow the scatter to inf (issue 15)
            model, head = store.model_and_head("reach")
            c = rng.normal(size=model.n_context)
            demo = store.begin_demonstration("reach", c, np.zeros((10, model.n_dims)), dt=0.01)
            new = model.copy()
            with pytest.raises(NonFiniteError, match="bound"):  # the core refuses 1e160 itself
                new.partial_fit_weights(1e160 * rng.normal(size=model.n_weights), c)
            # below the core's bound, above the store's: the store is the second line of defence
            w = 1e20 * rng.normal(size=model.n_weights)
            new.partial_fit_weights(w, c)
            with pytest.raises(StoreError, match="refused.*bound"):
                store.commit_update(demo, w, new, expected_head=head.id)
            assert not store.demonstration(demo).complete
    assert _rows(taught) == before  # model and history untouched (only incomplete demos added)
    with open_store(taught) as store:
        store.model("reach")
        assert store.verify("reach") == 0.0
    assert main(["skills", "show", "reach", "--store", str(taught)]) == 0
    assert main(["skills", "undo", "reach", "--store", str(taught)]) == 0
    capsys.readouterr()


def test_check_update_bounds():
    model = ContextualProMP.with_prior(1, 1, n_basis=4)
    header, arrays = models.state_of(model)
    check_update, bound = skills.check_update, skills.MAX_INPUT_MAGNITUDE
    check_update("ContextualProMP", np.ones(model.n_weights), header, arrays, what="x")
    with pytest.raises(StoreError, match="weights reach 2e\\+12"):
        check_update("ContextualProMP", np.full(4, 2 * bound), header, arrays, what="x")
    with pytest.raises(StoreError, match="not all finite"):
        check_update("ContextualProMP", np.array([np.nan]), header, arrays, what="x")
    for bad in (np.inf, 1e150):
        damaged = {**arrays, "data_scatter": np.full_like(arrays["data_scatter"], bad)}
        with pytest.raises(StoreError, match="data_scatter"):
            check_update("ContextualProMP", None, header, damaged, what="x")


# -- what is printed and what is read --------------------------------------------------------


def test_names_from_the_store_are_printed_escaped(taught_file, capsys):
    conn = sqlite3.connect(taught_file)  # as an imported or hand-made store could hold them
    conn.execute("UPDATE skills SET name = ?, robot = ?", ("ev\x1b[2Jil", "bot\x1b]0;pwned\x07"))
    conn.commit()
    conn.close()
    for argv in (["list"], ["show", "ev\x1b[2Jil"], ["history", "ev\x1b[2Jil"]):
        assert main(["skills", *argv, "--store", str(taught_file)]) == 0
        out, _ = capsys.readouterr()
        assert "\x1b" not in out and "\x07" not in out, argv
        if argv[0] != "history":
            assert "ev\\x1b[2Jil" in out
    with open_store(taught_file) as store:
        with pytest.raises(ValueError, match="printable"):
            store.create_skill("a\x1b[31m", store.model("ev\x1b[2Jil"), robot="x")


def test_a_damaged_npy_header_is_a_store_error(taught_file):
    good = to_npy(np.arange(6.0).reshape(2, 3))
    brace = good.index(b"{")
    unclosed = good[: brace + 1] + b"'descr': ('" + good[brace + 12 :]
    for bad in (unclosed, good[:20], good[:-8], good.replace(b"(2, 3)", b"(9, 3)")):
        with pytest.raises(StoreError, match="damaged array"):
            from_npy(bad)
    conn = sqlite3.connect(taught_file)
    conn.execute(
        "UPDATE snapshot_arrays SET data = ? WHERE name = 'data_mean' AND snapshot_id = "
        "(SELECT max(id) FROM snapshots)",
        (unclosed,),
    )
    conn.commit()
    conn.close()
    with open_store(taught_file, read_only=True) as store:
        with pytest.raises(StoreError, match="damaged"):
            store.model("reach")


def test_an_export_with_a_damaged_npy_header_is_refused_clearly(taught_file, tmp_path, capsys):
    """An intact zip whose member's .npy header is damaged: numpy raises TokenError/SyntaxError."""
    import zipfile

    from incremp.store.export import export_npz

    with open_store(taught_file) as store:
        export_npz(store, "reach", tmp_path / "skill.npz")
    with zipfile.ZipFile(tmp_path / "skill.npz") as zf:
        entries = {i.filename: zf.read(i) for i in zf.infolist()}
    for k, (name, cut) in enumerate([("data_mean.npy", b"(3,"), ("data_mean.npy", b")}")]):
        raw = entries[name]
        damaged = raw[:10] + b"{'descr': '<f8', 'shape': " + cut + raw[60:]
        path = tmp_path / f"damaged{k}.npz"
        with zipfile.ZipFile(path, "w") as zf:
            for n, data in entries.items():
                zf.writestr(n, damaged if n == name else data)
        assert (
            main(
                ["skills", "import", "--store", str(tmp_path / "in.db"), "--no-progress", str(path)]
            )
            != 0
        )
        err = capsys.readouterr().err
        assert "damaged or truncated npz" in err and "internal error" not in err, err


def test_a_version1_export_with_odd_entries_is_refused_clearly(tmp_path, capsys):
    """Issue 15: a ``version`` array gave "internal error (TypeError)"."""
    from incremp.store.export import NPZ_FORMAT

    fmt = np.array(NPZ_FORMAT)
    cases = {
        "array": {"format": fmt, "version": np.array([1, 2])},
        "listmeta": {
            "format": fmt,
            "version": np.array(1),
            "skill": np.array("{}"),
            "head/header": np.array("{}"),
            "prior/header": np.array("{}"),
            "demonstration_ids": np.array([1]),
            "demo0/meta": np.array("[1]"),
        },
    }
    for name, entries in cases.items():
        path = tmp_path / f"{name}.npz"
        np.savez(path, **entries)
        assert (
            main(
                ["skills", "import", "--store", str(tmp_path / "in.db"), "--no-progress", str(path)]
            )
            != 0
        )
        err = capsys.readouterr().err
        assert "damaged skill export" in err and "internal error" not in err, err


# -- SQLite failures, by error name ---------------------------------------------------------


def test_a_busy_store_says_so(taught_file, monkeypatch):
    monkeypatch.setattr(db, "BUSY_TIMEOUT", 0.05)
    blocker = sqlite3.connect(taught_file, isolation_level=None)
    with open_store(taught_file) as store:
        blocker.execute("BEGIN IMMEDIATE")
        try:
            with pytest.raises(StoreError, match="busy.*SQLITE_BUSY"):
                store.undo("reach")
        finally:
            blocker.execute("ROLLBACK")
            blocker.close()
        store.undo("reach")


def test_error_kind_comes_from_the_error_name_not_its_text(tmp_path):
    conn = sqlite3.connect(":memory:")
    with pytest.raises(sqlite3.Error) as info:
        conn.execute("SELECT * FROM readonly_locked")  # text says 'readonly', 'locked'
    error = db.store_error(info.value, tmp_path / "s.db")
    assert "SQLITE_ERROR" in str(error)
    assert "busy" not in str(error) and "read-only" not in str(error)


@contextlib.contextmanager
def _small_file_system(size: str = "2m"):
    """A fresh tmpfs of ``size`` (needs root: mounting)."""
    if not IS_ROOT:
        pytest.skip("mounting a small file system needs root")
    where = Path(tempfile.mkdtemp(prefix="incremp-fs-"))
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)], capture_output=True
    )
    if done.returncode != 0:
        where.rmdir()
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode().strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)
        where.rmdir()


def _fill(folder: Path) -> None:
    with contextlib.suppress(OSError), (folder / "filler").open("wb") as f:
        while True:
            f.write(b"\0" * 65536)
            f.flush()


def test_a_store_on_a_full_disk_is_read_and_writes_say_the_disk_is_full():
    with _small_file_system() as fs:
        path = fs / "skills.db"
        teach_into(path, n_contexts=2)
        assert not path.with_name("skills.db-shm").exists()
        _fill(fs)
        with open_store(path, read_only=True) as store:  # no -shm can be created: still read
            assert store.skill_names() == ["reach"]
            assert store.verify("reach") == 0.0
        with pytest.raises(StoreError, match="disk holding .* is full") as info:
            with open_store(path) as store:
                store.undo("reach")
        assert "damaged" not in str(info.value)


def test_a_read_only_store_is_read_and_writes_say_why_not():
    with _small_file_system() as fs:
        path = fs / "skills.db"
        teach_into(path, n_contexts=2)
        subprocess.run(["mount", "-o", "remount,ro", str(fs)], check=True)
        with open_store(path, read_only=True) as store:
            assert store.skill_names() == ["reach"]
            assert store.model("reach").n_samples_ == 2
        with pytest.raises(StoreError, match="mounted read-only.*reading it"):
            open_store(path)
        assert main(["skills", "list", "--store", str(path)]) == 0
        assert main(["skills", "undo", "reach", "--store", str(path)]) == 2


def test_write_blocker_names_the_file_mode(tmp_path):
    """As a non-root user: a file of mode 0444 is read, and writing it says why it fails."""
    path = tmp_path / "skills.db"
    teach_into(path, n_contexts=1)
    path.chmod(0o444)
    try:
        if IS_ROOT:  # root writes any file: the check must not invent a blocker
            assert db.write_blocker(path) is None
            return
        assert "not writable" in db.write_blocker(path)
        with open_store(path, read_only=True) as store:
            assert store.skill_names() == ["reach"]
        with pytest.raises(StoreError, match="not writable by this user"):
            open_store(path)
    finally:
        path.chmod(0o644)


# -- durability and rollback (mutants synchronous=OFF, ROLLBACK -> COMMIT) -------------------


def test_writers_use_wal_and_synchronous_full(taught_file):
    with open_store(taught_file) as store:
        assert store.conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert store.conn.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL


def test_a_failed_transaction_leaves_nothing(taught):
    before = _rows(taught)
    with open_store(taught) as store:
        model = store.model("reach")
        with pytest.raises(RuntimeError, match="boom"), store.transaction():
            store.create_skill("other", model, robot="x")
            store.undo("reach")
            raise RuntimeError("boom")
        assert store.skill_names() == ["reach"]
    assert _rows(taught) == before


def test_a_commit_failing_halfway_writes_nothing(taught, monkeypatch):
    """The demonstration row is updated first, the snapshot second: a failure in between."""
    with open_store(taught) as store:
        demo, w, model, head = _teach_one(store, "reach", 3)
        before = _rows(taught)

        def fail(*args, **kwargs):
            raise RuntimeError("simulated failure after the first write")

        monkeypatch.setattr(SkillStore, "_insert_snapshot", fail)
        with pytest.raises(RuntimeError, match="simulated failure"):
            store.commit_update(demo, w, model, expected_head=head.id)
        monkeypatch.undo()
        assert not store.demonstration(demo).complete
        assert _rows(taught) == before
        store.commit_update(demo, w, model, expected_head=head.id)  # and it can be retried
        assert store.verify("reach") == 0.0
