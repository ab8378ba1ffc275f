"""Model files as an attacker or a careless user makes them (issue 15): bounded, atomic, clear."""

import io
import json
import os
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from incremp.core import modelfile
from incremp.core.contextual import ContextualProMP
from incremp.core.mixture import ContextualMixture
from incremp.errors import ModelFileError


def small_model(n=4):
    rng = np.random.default_rng(0)
    model = ContextualProMP(2, 2, n_basis=5)
    for _ in range(n):
        model.partial_fit(rng.normal(size=(20, 2)), rng.normal(size=2))
    return model


def write_npz(path, entries: dict, compress=True):
    """An npz written entry by entry (``entries``: name -> array or raw bytes)."""
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(path, "w", method) as zf:
        for name, value in entries.items():
            if isinstance(value, bytes):
                zf.writestr(name + ".npy", value)
            else:
                buf = io.BytesIO()
                np.save(buf, value, allow_pickle=False)
                zf.writestr(name + ".npy", buf.getvalue())
    return path


def model_entries(model):
    header, arrays = model.to_state()
    return {"header": np.array(json.dumps(header)), **arrays}, header


def test_decompression_bomb_is_refused_before_it_is_read(tmp_path, monkeypatch):
    model = small_model()
    entries, header = model_entries(model)
    entries["data_scatter"] = np.zeros((4000, 4000))  # 128 MB of zeros, ~120 kB compressed
    path = write_npz(tmp_path / "bomb.npz", entries)
    assert path.stat().st_size < 1_000_000
    read = []
    real = modelfile._read_npy
    monkeypatch.setattr(modelfile, "_read_npy", lambda *a, **k: read.append(a[2]) or real(*a, **k))
    with pytest.raises(ModelFileError, match="data_scatter.*declares"):
        ContextualProMP.load(path)
    assert [i.filename for i in read] == ["header.npy"]  # the bomb was never decompressed


def test_npy_shape_beyond_the_header_is_refused(tmp_path):
    model = small_model()
    entries, _ = model_entries(model)
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": "<f8", "fortran_order": False, "shape": (10**9,)}
    )
    entries["data_mean"] = buf.getvalue() + b"\0" * 64  # claims 8 GB, holds 64 bytes
    path = write_npz(tmp_path / "liar.npz", entries)
    with pytest.raises(ModelFileError, match="data_mean"):
        ContextualProMP.load(path)


@pytest.mark.parametrize(
    ("key", "value"),
    [("n_dims", 10**7), ("n_basis", 10**6), ("n_context", -1), ("n_dims", "7"), ("n_dims", [7])],
)
def test_absurd_header_dimensions_are_a_model_file_error(tmp_path, key, value):
    model = small_model()
    entries, header = model_entries(model)
    entries["header"] = np.array(json.dumps(dict(header, **{key: value})))
    with pytest.raises(ModelFileError, match=key):
        ContextualProMP.load(write_npz(tmp_path / "m.npz", entries))


@pytest.mark.parametrize(
    "header",
    [
        np.array([1, 2, 3]),  # a version array instead of the JSON header
        np.array(["a", "b"]),
        np.array(3.0),
        np.array(json.dumps([1, 2])),
        np.array(json.dumps({"format": "incremp.ContextualProMP", "schema_version": [1]})),
        np.array(json.dumps({"format": "incremp.ContextualProMP", "schema_version": True})),
        np.array("[" * 5000),
    ],
)
def test_bad_headers_are_model_file_errors(tmp_path, header):
    model = small_model()
    entries, _ = model_entries(model)
    entries["header"] = header
    path = write_npz(tmp_path / "m.npz", entries)
    for cls in (ContextualProMP, ContextualMixture):
        with pytest.raises(ModelFileError):
            cls.load(path)


def test_object_arrays_and_pickles_are_refused(tmp_path):
    model = small_model()
    entries, _ = model_entries(model)
    buf = io.BytesIO()
    np.save(buf, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    entries["data_mean"] = buf.getvalue()
    with pytest.raises(ModelFileError, match="dtype"):
        ContextualProMP.load(write_npz(tmp_path / "m.npz", entries))


def test_skill_export_entries_and_header_keys_are_accepted_and_ignored(tmp_path):
    for model in (
        small_model(),
        ContextualMixture(2, 2, n_basis=5).fit(
            [np.ones((20, 2)), np.zeros((20, 2))], [[0.0, 0.0], [1.0, 1.0]]
        ),
    ):
        header, arrays = model.to_state()
        header = dict(header, skill={"name": "reach", "iterations": 3})
        extra = {
            "skill.history.weights": np.ones((3, model.n_weights)),
            "skill.names": np.array(["a", "bc"]),
        }
        path = modelfile.write(tmp_path / "skill.npz", header, {**arrays, **extra})
        loaded = type(model).load(path)
        c = np.array([0.3, 0.4])
        np.testing.assert_array_equal(loaded.predict(c, 20).mean, model.predict(c, 20).mean)
        h, a = modelfile.read(path, type(model).file_limits, extras=True)
        assert h["skill"]["name"] == "reach"
        np.testing.assert_array_equal(a["skill.names"], ["a", "bc"])
        assert "skill.names" not in modelfile.read(path, type(model).file_limits)[1]


def test_extra_entries_are_bounded_too(tmp_path):
    model = small_model()
    header, arrays = model.to_state()
    arrays["skill.big"] = np.zeros(modelfile.MAX_EXTRA_BYTES // 8 + 1000)
    path = modelfile.write(tmp_path / "skill.npz", header, arrays)
    with pytest.raises(ModelFileError, match="skill"):
        ContextualProMP.load(path)


def test_write_is_atomic_a_crash_mid_write_keeps_the_old_file(tmp_path, monkeypatch):
    # a non-atomic write (open(path, "wb") then np.savez) leaves a truncated file here
    old, new = small_model(3), small_model(6)
    path = old.save(tmp_path / "skill.npz")
    before = path.read_bytes()
    real = np.savez

    def crash(f, **arrays):  # half the bytes reach the file, then the process "dies"
        buf = io.BytesIO()
        real(buf, **arrays)
        f.write(buf.getvalue()[: len(buf.getvalue()) // 2])
        raise KeyboardInterrupt("killed mid-write")

    monkeypatch.setattr(np, "savez", crash)
    with pytest.raises(KeyboardInterrupt):
        new.save(path)
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert ContextualProMP.load(path).n_samples_ == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["skill.npz"]  # no temporary left


def test_fingerprints_survive_the_file_and_old_files_still_load(tmp_path):
    rng = np.random.default_rng(1)
    model = ContextualProMP(2, 2, n_basis=5)
    taus = [rng.normal(size=(20, 2)) for _ in range(4)]
    cs = rng.normal(size=(4, 2))
    model.fit(taus, cs)
    loaded = ContextualProMP.load(model.save(tmp_path / "m.npz"))
    with pytest.raises(ValueError, match="not one of the 4"):
        loaded.remove(rng.normal(size=(20, 2)), cs[0])
    loaded.remove(taus[2], cs[2])
    header, arrays = model.to_state()
    del arrays["fingerprints"]
    header.pop("n_fingerprints")  # a file written before fingerprints existed
    legacy = ContextualProMP.load(modelfile.write(tmp_path / "old.npz", header, arrays))
    legacy.remove(taus[1], cs[1])
    assert legacy.n_samples_ == 3


@pytest.fixture(scope="module")
def valid_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("valid")
    mix = ContextualMixture(2, 2, n_basis=5).fit(
        [np.ones((20, 2)), np.zeros((20, 2)), 2 * np.ones((20, 2))],
        [[0.0, 0.0], [1.0, 1.0], [0.5, -1.0]],
    )
    return [
        small_model().save(folder / "promp.npz").read_bytes(),
        mix.save(folder / "mix.npz").read_bytes(),
    ]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    which=st.integers(0, 1),
    edits=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), min_size=1, max_size=8),
    cut=st.one_of(st.none(), st.floats(0, 1)),
)
def test_fuzzed_model_files_load_or_raise_model_file_error(
    valid_files, tmp_path_factory, which, edits, cut
):
    data = bytearray(valid_files[which])
    for where, byte in edits:
        data[int(where * (len(data) - 1))] = byte
    if cut is not None:
        data = data[: int(cut * len(data))]
    path = tmp_path_factory.mktemp("fuzz") / "f.npz"
    path.write_bytes(bytes(data))
    for cls in (ContextualProMP, ContextualMixture):
        try:
            model = cls.load(path)
        except ModelFileError:
            continue
        assert model.is_fitted or model.n_samples_ == 0  # a file that loads is a usable model
    os.unlink(path)


def test_a_damaged_npy_header_inside_an_entry_is_a_model_file_error(tmp_path):
    """The zip is intact (CRCs valid): numpy's header parser raises TokenError/SyntaxError."""
    entries, _ = model_entries(small_model())
    buf = io.BytesIO()
    np.save(buf, entries["data_mean"])
    raw = buf.getvalue()
    for damaged in (
        raw[:10] + b"{'descr': '<f8', 'shape': (3," + raw[60:],  # TokenError
        raw[:10] + b"{'descr': '<f8' 'shape': )}" + raw[60:],
    ):  # SyntaxError
        path = write_npz(tmp_path / "d.npz", {**entries, "data_mean": damaged})
        with pytest.raises(ModelFileError, match="not a readable incremp model file"):
            ContextualProMP.load(path)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    which=st.integers(0, 1),
    entry=st.floats(0, 1),
    in_header=st.booleans(),
    edits=st.lists(  # any byte, or the header's own punctuation
        st.tuples(st.floats(0, 1), st.integers(0, 255) | st.sampled_from(list(b"(){},:'\" 0"))),
        min_size=1,
        max_size=8,
    ),
    cut=st.one_of(st.none(), st.floats(0, 1)),
)
def test_fuzzed_entries_of_an_intact_zip_load_or_raise_model_file_error(
    valid_files, tmp_path_factory, which, entry, in_header, edits, cut
):
    """Edits inside one ``.npy`` entry, re-zipped with valid CRCs (byte edits of the zip itself
    mostly stop at its CRC check), reach numpy's header parser and the model's own checks."""
    with zipfile.ZipFile(io.BytesIO(valid_files[which])) as zf:
        entries = {i.filename[:-4]: zf.read(i) for i in zf.infolist()}
    name = sorted(entries)[int(entry * (len(entries) - 1))]
    data = bytearray(entries[name])
    span = min(len(data), 128) if in_header else len(data)  # the .npy header, or anywhere
    for where, byte in edits:
        data[int(where * (span - 1))] = byte
    if cut is not None:
        data = data[: int(cut * len(data))]
    path = write_npz(tmp_path_factory.mktemp("fuzz") / "f.npz", {**entries, name: bytes(data)})
    for cls in (ContextualProMP, ContextualMixture):
        try:
            model = cls.load(path)
        except ModelFileError:
            continue
        assert model.is_fitted or model.n_samples_ == 0
    os.unlink(path)


def test_a_mixture_file_with_a_sample_beyond_the_magnitude_bound_is_a_model_file_error(
    valid_files, tmp_path
):
    """A sample of 1.4e101 in an intact mixture file (found by the fuzz test above) is the file's
    fault: ``ModelFileError`` naming the value and the bound, not the teaching-time check's
    ``NonFiniteError``."""
    with zipfile.ZipFile(io.BytesIO(valid_files[1])) as zf:
        entries = {i.filename[:-4]: zf.read(i) for i in zf.infolist()}
    samples = np.load(io.BytesIO(entries["samples"]))
    samples[0, -1] = 1.4e101
    path = write_npz(tmp_path / "big.npz", {**entries, "samples": samples})
    with pytest.raises(ModelFileError, match=r"magnitude 1\.4e\+101, above the bound 1e\+100"):
        ContextualMixture.load(path)
