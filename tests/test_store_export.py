"""Exports (npz, csv, LeRobot v3) and the npz import round trip.

LeRobot exports are read back the way ``LeRobotDataset`` reads them (lerobot-dataset 0.4.4,
``load_hf_dataset``): ``datasets.Dataset.from_parquet`` with the Hugging Face features that
``meta/info.json``'s ``features`` map to (``shape (1,)`` -> a scalar ``Value``, ``(n,)`` -> a
``List`` of length ``n``). ``LeRobotDataset`` itself imports torch, which is not installed here.
"""

from __future__ import annotations

import csv
import json
import os
import stat
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest

from incremp.core.contextual import ContextualProMP
from incremp.errors import ModelFileError, StoreError
from incremp.store import models, open_store
from incremp.store.export import (
    ONE_WAY,
    default_out,
    export,
    export_lerobot,
    import_npz,
)
from incremp.teaching.protocols import CommandProfile, Execution, Trajectory
from incremp.teaching.refinement import Iteration
from store_helpers import teach_into


@pytest.fixture
def taught(tmp_path):
    path = tmp_path / "skills.db"
    teach_into(path, n_contexts=4)
    with open_store(path) as store:
        store.undo("reach", store.skill("reach").active[1])  # export what the model holds now
    return path


def add_skill(store, name, *, n_context, n_dims, n_u, n_demos, robot="", iterations=1, n=30):
    """A synthetic skill: ``n_demos`` demonstrations with ``iterations`` iterations each."""
    rng = np.random.default_rng(7)
    model = ContextualProMP.with_prior(n_dims, n_context, n_basis=5, weight_std=1.0)
    store.create_skill(name, model, robot=robot)
    head = store.skill(name).head_id
    dt = 0.02
    for _ in range(n_demos):
        c = rng.uniform(1.0, 2.0, n_context)
        tau = model.predict(c, n).mean
        demo = store.begin_demonstration(name, c, tau, dt=dt, teacher="test", alpha=1.0)
        for j in range(iterations):
            tau_r = tau + 0.01 * rng.standard_normal(tau.shape)
            u = rng.standard_normal((n, n_u))
            tracked = Execution(Trajectory(tau_r, dt), CommandProfile(u, dt, "total"))
            it = Iteration(j, Trajectory(tau, dt), tracked, None, False, Trajectory(tau, dt))
            store.add_iteration(demo, it, alpha=1.0)
        w = model.promp.weights(tau)
        model.partial_fit_weights(w, c)
        head = store.commit_update(demo, w, model, expected_head=head, tau_final=tau).id
    return model


# -- npz --------------------------------------------------------------------------------------


def test_npz_export_then_import_rebuilds_the_same_skill(taught, tmp_path):
    out = tmp_path / "reach.npz"
    with open_store(taught) as store:
        assert export(store, "reach", "npz", out) == out
        held = store.active("reach")
        name = import_npz(store, out, name="copy")
        assert name == "copy"
        a, b = store.skill("reach"), store.skill("copy")
        assert b.robot == a.robot and b.n_demonstrations == len(held) and b.n_incomplete == 0
        # the imported model equals the exported one (replayed: up to round-off)
        assert models.state_difference(store.state(b.head_id), store.state(a.head_id)) < 1e-9
        assert store.verify("copy") == 0.0
        prior_a = store.snapshots("reach")[0]
        prior_b = store.snapshots("copy")[0]
        assert models.state_difference(store.state(prior_a.id), store.state(prior_b.id)) == 0.0
        src = [store.demonstration(i) for i in held]
        dst = store.demonstrations("copy")
        for d0, d1 in zip(src, dst, strict=True):
            assert np.array_equal(d0.context, d1.context)
            assert np.array_equal(d0.weights, d1.weights)
            assert np.array_equal(d0.tau_final, d1.tau_final)
            assert d0.started == d1.started and d0.teacher == d1.teacher
            its0, its1 = store.iterations(d0.id), store.iterations(d1.id)
            assert len(its0) == len(its1) > 0
            for i0, i1 in zip(its0, its1, strict=True):
                for key in ("tau_desired", "tau_robot", "u_robot", "tau_desired_next"):
                    assert np.array_equal(getattr(i0, key), getattr(i1, key))
                assert (i0.tau_human is None) == (i1.tau_human is None)
                assert i0.created == i1.created and i0.convention == i1.convention
        with pytest.raises(StoreError, match="already exists"):
            import_npz(store, out)
        assert store.skill_names() == ["reach", "copy"]


def test_npz_export_is_a_model_file_that_load_accepts(taught, tmp_path):
    out = tmp_path / "reach.npz"
    with open_store(taught, read_only=True) as store:
        export(store, "reach", "npz", out)
        model = store.model("reach")
    loaded = ContextualProMP.load(out)  # the same loader as reproduce's model.npz
    assert loaded.n_samples_ == model.n_samples_ == 3
    c = np.array([1.0, -2.0])
    assert np.array_equal(loaded.predict(c, 50).mean, model.predict(c, 50).mean)
    # and the other way round: a model file from model.save is not a skill export
    plain = tmp_path / "model.npz"
    model.save(plain)
    with open_store(taught) as store, pytest.raises(StoreError, match="not a skill export"):
        import_npz(store, plain)


def test_npz_has_no_pickles_and_maps_every_key_to_the_notation(taught, tmp_path):
    out = tmp_path / "reach.npz"
    with open_store(taught, read_only=True) as store:
        export(store, "reach", "npz", out)
    with np.load(out, allow_pickle=False) as npz:
        assert all(npz[k].dtype != object for k in npz.files)
        header = json.loads(str(npz["header"]))
        files = [k for k in npz.files if k != "header"]
        assert npz["skill.weights"].shape[0] == npz["skill.contexts"].shape[0] == 3
    skill = header["skill"]
    assert skill["format"] == "incremp-skill-export" and skill["version"] == 2
    assert skill["torque_convention"] == "force"
    assert skill["columns"]["context"] == [["y1", "units"], ["y2", "units"]]
    patterns = skill["keys"]
    for key in files:  # every array is explained, by name or by pattern
        generic = (
            key.replace("skill.demo", "skill.demo<k>", 1)
            .split("/it", 1)[0]
            .replace("skill.prior/", "skill.prior/<array>#")
        )
        k = key.split("/")
        candidates = {key, generic.split("#")[0]}
        if len(k) >= 2 and k[0].startswith("skill.demo"):
            rest = "/".join(k[1:])
            if k[1].startswith("it"):
                rest = "it<j>/" + "/".join(k[2:])
                if k[2] == "extras":
                    rest = "it<j>/extras/<run>/<name>"
            candidates.add("skill.demo<k>/" + rest)
        assert candidates & set(patterns), key
    assert "kappa0" in patterns["prior_strength"] and "S0" in patterns["prior_cov"]
    assert "eq. 19" in patterns["data_scatter"]


def test_npz_export_is_atomic_and_refuses_to_overwrite(taught, tmp_path, monkeypatch):
    tmp_path = tmp_path / "out"
    tmp_path.mkdir()
    out = tmp_path / "reach.npz"
    out.write_bytes(b"precious")
    with open_store(taught, read_only=True) as store:
        with pytest.raises(StoreError, match="exists.*--force"):
            export(store, "reach", "npz", out)
        assert out.read_bytes() == b"precious"

        def crash(*args, **kwargs):
            raise OSError("disk full")

        monkeypatch.setattr(np, "savez", crash)
        with pytest.raises(OSError, match="disk full"):
            export(store, "reach", "npz", out, force=True)
        assert out.read_bytes() == b"precious"  # the old file is untouched
        assert [p.name for p in tmp_path.iterdir()] == ["reach.npz"]  # no temporary left
        monkeypatch.undo()
        export(store, "reach", "npz", out, force=True)
        assert ContextualProMP.load(out).n_samples_ == 3
        for fmt in ("npz", "csv", "lerobot"):
            missing = tmp_path / "no" / "such" / f"x.{fmt}"
            with pytest.raises(StoreError, match="does not exist; create it first"):
                export(store, "reach", fmt, missing)
        assert not (tmp_path / "no").exists()


@pytest.mark.parametrize(
    ("umask", "file_mode", "dir_mode"), [(0o022, 0o644, 0o755), (0o077, 0o600, 0o700)]
)
def test_exports_get_the_modes_of_a_plain_write(taught, tmp_path, umask, file_mode, dir_mode):
    """An atomic export is not private: its modes are what ``open``/``mkdir`` give under umask."""
    old = os.umask(umask)
    try:
        with open_store(taught, read_only=True) as store:
            for fmt in ("npz", "csv", "lerobot"):
                export(store, "reach", fmt, tmp_path / f"x.{fmt}")
            store.model("reach").save(tmp_path / "x.model.npz")  # reproduce's model.npz
    finally:
        os.umask(old)
    modes = {
        p.relative_to(tmp_path).as_posix(): stat.S_IMODE(p.stat().st_mode)
        for p in tmp_path.rglob("x.*")
    }
    lerobot = tmp_path / "x.lerobot"
    modes.update(
        {
            p.relative_to(tmp_path).as_posix(): stat.S_IMODE(p.stat().st_mode)
            for p in lerobot.rglob("*")
        }
    )
    want = {k: dir_mode if (tmp_path / k).is_dir() else file_mode for k in modes}
    assert len(modes) > 8 and {"x.csv.json", "x.model.npz", "x.lerobot/meta"} <= set(modes)
    assert modes == want


def test_import_refuses_foreign_or_broken_files(taught, tmp_path):
    with open_store(taught) as store:
        foreign = tmp_path / "foreign.npz"
        np.savez(foreign, a=np.zeros(3))
        with pytest.raises(StoreError, match="not an incremp skill export"):
            import_npz(store, foreign)
        with pytest.raises(StoreError, match="no file"):
            import_npz(store, tmp_path / "missing.npz")
        good = tmp_path / "good.npz"
        export(store, "reach", "npz", good)
        with np.load(good) as npz:
            data = {k: npz[k] for k in npz.files}
        header = json.loads(str(data["header"]))

        def variant(name, header=header, **changes):
            path = tmp_path / f"{name}.npz"
            np.savez(path, **{**data, "header": np.array(json.dumps(header)), **changes})
            return path

        newer = {**header, "skill": {**header["skill"], "version": 99}}
        with pytest.raises(StoreError, match="version-99"):
            import_npz(store, variant("newer", newer))
        tampered = variant("tampered", **{"skill.demo0/weights": data["skill.demo0/weights"] + 1})
        with pytest.raises(StoreError, match="does not give its model"):
            import_npz(store, tampered, name="tampered")
        missing = tmp_path / "missing-key.npz"
        np.savez(missing, **{k: v for k, v in data.items() if k != "skill.demo0/context"})
        with pytest.raises(StoreError, match="incomplete skill export"):
            import_npz(store, missing, name="missing")
        bad_json = tmp_path / "bad-json.npz"
        np.savez(bad_json, **{**data, "header": np.array("{not json")})
        with pytest.raises(ModelFileError, match="unreadable header"):
            import_npz(store, bad_json, name="bad-json")
        assert store.skill_names() == ["reach"]  # nothing half-imported


def test_non_npz_imports_say_exports_are_one_way(taught, tmp_path):
    """csv, parquet, a folder, text, a truncated npz: a clear refusal, no pickle talk."""
    with open_store(taught) as store:
        export(store, "reach", "csv", tmp_path / "reach.csv")
        export(store, "reach", "lerobot", tmp_path / "ds")
        export(store, "reach", "npz", tmp_path / "good.npz")
        text = tmp_path / "text.npz"
        text.write_text("nope")
        raw = (tmp_path / "good.npz").read_bytes()
        truncated = tmp_path / "truncated.npz"
        truncated.write_bytes(raw[: len(raw) // 2])
        cases = [
            tmp_path / "reach.csv",
            tmp_path / "ds" / "data" / "chunk-000" / "file-000.parquet",
            tmp_path / "ds",
            text,
        ]
        for path in cases:
            with pytest.raises(StoreError) as err:
                import_npz(store, path)
            assert ONE_WAY in str(err.value), path
            assert "pickle" not in str(err.value)
        with pytest.raises((StoreError, ModelFileError)) as err:
            import_npz(store, truncated)
        assert "BadZipFile" not in repr(err.value) or "truncated" in str(err.value)
        assert "pickle" not in str(err.value)
        assert store.skill_names() == ["reach"]


def _bomb(path: Path, n_bytes: int, *, declared: int | None = None) -> Path:
    """A version-1 export whose prior ``data_scatter`` is ``n_bytes`` of zeros (deflated).

    ``declared``: the shape its ``.npy`` header claims (default: what it holds).
    """
    n = n_bytes // 8
    header = np.lib.format.header_data_from_array_1_0(np.zeros(1))
    header["shape"] = (declared // 8 if declared else n,)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for key, value in {
            "format": np.array("incremp-skill-export"),
            "version": np.array(1),
            "skill": np.array("{}"),
            "prior/header": np.array("{}"),
        }.items():
            with zf.open(key + ".npy", "w") as f:
                np.lib.format.write_array(f, value)
        with zf.open("prior/data_scatter.npy", "w", force_zip64=True) as f:
            np.lib.format.write_array_header_1_0(f, header)
            chunk = bytes(min(n_bytes, 2**20))
            for _ in range(n_bytes // len(chunk)):
                f.write(chunk)
    return path


def test_import_is_bounded_before_decompressing(taught, tmp_path):
    """A small file that decompresses to 256 MB is refused without allocating it."""
    bomb = _bomb(tmp_path / "bomb.npz", 256 * 2**20)
    assert bomb.stat().st_size < 2**20
    with open_store(taught) as store:
        tracemalloc.start()
        try:
            with pytest.raises(
                ModelFileError, match=r"would decompress to 2684\d{5} bytes, more than"
            ):
                import_npz(store, bomb)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert peak < 32 * 2**20, peak
        # an .npy header that claims more than the member holds (the zip says 64 kB)
        liar = _bomb(tmp_path / "liar.npz", 2**16, declared=8 * 10**9)
        tracemalloc.start()
        try:
            with pytest.raises(ModelFileError, match="says 8000000128 bytes in its header"):
                import_npz(store, liar)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert peak < 32 * 2**20, peak


def test_imported_names_are_cleaned_of_terminal_escapes(taught, tmp_path):
    with open_store(taught) as store:
        good = tmp_path / "good.npz"
        export(store, "reach", "npz", good)
        with np.load(good) as npz:
            data = {k: npz[k] for k in npz.files}
        header = json.loads(str(data["header"]))
        header["skill"]["name"] = "evil\x1b[2J\x1b]0;pwned\x07"
        header["skill"]["robot"] = "bot\x1b[31m"
        evil = tmp_path / "evil.npz"
        np.savez(evil, **{**data, "header": np.array(json.dumps(header))})
        name = import_npz(store, evil)
        assert name == "evil_[2J_]0;pwned_"
        assert store.skill(name).robot == "bot_[31m"
        assert import_npz(store, good, name="a\x1bb") == "a_b"


def test_version1_exports_still_import(taught, tmp_path):
    """The first layout (``format``, ``prior/``, ``head/``, ``demo0/meta``) is read too."""
    with open_store(taught) as store:
        good = tmp_path / "good.npz"
        export(store, "reach", "npz", good)
        with np.load(good) as npz:
            data = {k: npz[k] for k in npz.files}
        header = json.loads(str(data.pop("header")))
        skill = header.pop("skill")
        old = {
            "format": np.array("incremp-skill-export"),
            "version": np.array(1),
            "skill": np.array(
                json.dumps(
                    {
                        k: skill[k]
                        for k in ("name", "robot", "model_class", "settings", "created", "head_id")
                    }
                )
            ),
            "prior/header": np.array(json.dumps(skill["prior"])),
            "head/header": np.array(json.dumps(header)),
        }
        for k, v in data.items():
            if k.startswith("skill."):
                old[k[len("skill.") :]] = v
            else:
                old[f"head/{k}"] = v
        for k, meta in enumerate(skill["demonstrations"]):
            its = meta.pop("iterations")
            old[f"demo{k}/meta"] = np.array(json.dumps(meta))
            for j, im in enumerate(its):
                old[f"demo{k}/it{j}/meta"] = np.array(json.dumps(im))
        v1 = tmp_path / "v1.npz"
        np.savez_compressed(v1, **old)
        assert import_npz(store, v1, name="old") == "old"
        assert (
            models.state_difference(
                store.state(store.skill("old").head_id), store.state(store.skill("reach").head_id)
            )
            < 1e-9
        )


# -- csv --------------------------------------------------------------------------------------


def test_csv_export_names_columns_and_writes_a_sidecar(taught, tmp_path):
    out = tmp_path / "reach.csv"
    with open_store(taught, read_only=True) as store:
        export(store, "reach", "csv", out)
        held = [store.demonstration(i) for i in store.active("reach")]
        last = [store.iterations(d.id)[-1] for d in held]
    with out.open() as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    assert header == [
        "episode_index",
        "demonstration_id",
        "step",
        "time",
        "context.y1",
        "context.y2",
        "tau_desired.x",
        "tau_desired.y",
        "tau_robot.x",
        "tau_robot.y",
        "u_robot.force_y",
    ]
    assert len(body) == sum(d.tau_final.shape[0] for d in held)
    assert sorted({int(r[0]) for r in body}) == [0, 1, 2]  # episodes 0..N-1
    assert [int(r[1]) for r in body if r[2] == "0"] == [d.id for d in held]  # store ids kept
    first = [r for r in body if int(r[0]) == 0]
    tau = np.array([[float(r[header.index(f"tau_desired.{n}")]) for n in "xy"] for r in first])
    assert np.array_equal(tau, held[0].tau_final)  # full precision
    tau_r = np.array([[float(r[header.index(f"tau_robot.{n}")]) for n in "xy"] for r in first])
    assert np.array_equal(tau_r, last[0].tau_robot)
    assert float(first[7][3]) == pytest.approx(0.07)
    side = json.loads((tmp_path / "reach.csv.json").read_text())
    assert [c["key"] for c in side["columns"]] == header
    assert side["torque_convention"] == "force" and "force" in side["conventions"]
    units = {c["key"]: c["unit"] for c in side["columns"]}
    assert units["time"] == "s" and units["context.y1"] == "units"
    symbols = {c["key"]: c["symbol"] for c in side["columns"]}
    assert symbols["tau_desired.y"] == "tau_D[1]" and symbols["u_robot.force_y"] == "u_R[0]"


def test_arm_commands_name_the_held_joint(tmp_path):
    """Three taught joints, four commands: the column names and the sidecar say why."""
    with open_store(tmp_path / "s.db") as store:
        add_skill(store, "ladder-test", n_context=2, n_dims=3, n_u=4, n_demos=2)
        export(store, "ladder-test", "csv", tmp_path / "l.csv")
    side = json.loads((tmp_path / "l.csv.json").read_text())
    keys = [c["key"] for c in side["columns"]]
    assert keys[4:6] == ["context.height", "context.left_right"]
    assert keys[6:9] == ["tau_desired.yaw", "tau_desired.shoulder", "tau_desired.elbow"]
    assert keys[-4:] == [
        "u_robot.yaw_motor",
        "u_robot.shoulder_motor",
        "u_robot.elbow_motor",
        "u_robot.wrist_motor",
    ]
    wrist = next(c for c in side["columns"] if c["key"] == "u_robot.wrist_motor")
    assert wrist["unit"] == "Nm" and "wrist joint is not taught" in wrist["meaning"]


# -- LeRobot ----------------------------------------------------------------------------------


def _hf_features(info: dict):
    """What ``get_hf_features_from_features`` (lerobot-dataset 0.4.4) makes of info.json."""
    datasets = pytest.importorskip("datasets")
    out = {}
    for key, ft in info["features"].items():
        value = datasets.Value(dtype=ft["dtype"])
        if tuple(ft["shape"]) == (1,):
            out[key] = value
        else:
            assert len(ft["shape"]) == 1
            out[key] = datasets.Sequence(length=ft["shape"][0], feature=value)
    return datasets.Features(out)


def load_like_lerobot(root: Path, tmp_path: Path):
    """(info, data, episodes, tasks, stats) read the way LeRobotDataset reads a local root."""
    datasets = pytest.importorskip("datasets")
    pd = pytest.importorskip("pandas")
    info = json.loads((root / "meta" / "info.json").read_text())
    paths = sorted(str(p) for p in (root / "data").glob("*/*.parquet"))
    cache = str(tmp_path / "hf-cache")
    data = datasets.Dataset.from_parquet(
        paths, features=_hf_features(info), cache_dir=cache, keep_in_memory=True
    )
    ep_paths = sorted(str(p) for p in (root / "meta" / "episodes").glob("*/*.parquet"))
    episodes = datasets.Dataset.from_parquet(ep_paths, cache_dir=cache, keep_in_memory=True)
    tasks = pd.read_parquet(root / "meta" / "tasks.parquet")
    stats = json.loads((root / "meta" / "stats.json").read_text())
    return info, data, episodes, tasks, stats


def check_lerobot_against_store(root: Path, store, name: str, tmp_path: Path) -> None:
    """Shapes, episode boundaries and values of a LeRobot export against the store."""
    info, data, episodes, tasks, stats = load_like_lerobot(root, tmp_path)
    held = [store.demonstration(i) for i in store.active(name)]
    last = [(store.iterations(d.id) or [None])[-1] for d in held]
    assert info["total_episodes"] == len(held) == len(episodes)
    assert info["total_frames"] == len(data) == sum(d.tau_final.shape[0] for d in held)
    assert list(tasks.index) == [name] and list(tasks["task_index"]) == [0]
    data.set_format("numpy")
    cols = {k: np.asarray(data[k]) for k in info["features"]}
    for key, ft in info["features"].items():
        want = (len(data),) if tuple(ft["shape"]) == (1,) else (len(data), ft["shape"][0])
        assert cols[key].shape == want, (key, cols[key].shape, want)
        assert np.all(np.isfinite(cols[key]))

    def wide(key):
        v = cols[key]
        return v[:, None] if v.ndim == 1 else v

    frm, to = episodes["dataset_from_index"], episodes["dataset_to_index"]
    assert frm[0] == 0 and to[-1] == len(data) and list(frm[1:]) == list(to[:-1])
    for k, (d, it) in enumerate(zip(held, last, strict=True)):
        rows = slice(frm[k], to[k])
        assert np.all(cols["episode_index"][rows] == k)
        assert np.array_equal(cols["frame_index"][rows], np.arange(to[k] - frm[k]))
        assert np.allclose(wide("action")[rows], d.tau_final.astype(np.float32))
        assert np.allclose(wide("observation.environment_state")[rows], d.context[None, :])
        if it is not None:
            assert np.allclose(wide("observation.state")[rows], it.tau_robot.astype(np.float32))
            assert np.allclose(wide("observation.effort")[rows], it.u_robot.astype(np.float32))
    for key, st in stats.items():
        for name_, value in st.items():
            assert np.all(np.isfinite(value)), (key, name_)
    assert np.allclose(stats["action"]["mean"], wide("action").mean(axis=0), rtol=1e-5)
    pq = pytest.importorskip("pyarrow.parquet")
    meta = pq.read_schema(root / "data" / "chunk-000" / "file-000.parquet").metadata
    hf = json.loads(meta[b"huggingface"])["info"]["features"]
    assert set(hf) == set(info["features"])


def test_lerobot_export_loads_the_way_lerobot_loads_it(taught, tmp_path):
    out = tmp_path / "ds"
    with open_store(taught, read_only=True) as store:
        export(store, "reach", "lerobot", out)
        check_lerobot_against_store(out, store, "reach", tmp_path)
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    assert info["fps"] == 100 and info["robot_type"] == "particle"
    assert info["features"]["observation.effort"] == {
        "dtype": "float32",
        "shape": [1],
        "names": ["u_robot.force_y"],
    }
    assert info["features"]["action"]["names"] == ["tau_desired.x", "tau_desired.y"]
    assert info["incremp"]["torque_convention"] == "force"
    assert info["splits"] == {"train": "0:3"}


@pytest.mark.parametrize(
    ("name", "n_context", "n_dims", "n_u"),
    [("golf-test", 1, 3, 4), ("ladder-test", 2, 3, 4), ("one", 1, 1, 1)],
)
def test_lerobot_one_wide_features_are_scalars(tmp_path, name, n_context, n_dims, n_u):
    with open_store(tmp_path / "s.db") as store:
        add_skill(store, name, n_context=n_context, n_dims=n_dims, n_u=n_u, n_demos=3)
        export(store, name, "lerobot", tmp_path / "ds")
        check_lerobot_against_store(tmp_path / "ds", store, name, tmp_path)


def test_lerobot_refuses_an_empty_skill_before_writing(tmp_path):
    with open_store(tmp_path / "s.db") as store:
        tmp_path = tmp_path / "out"
        tmp_path.mkdir()
        add_skill(store, "empty", n_context=1, n_dims=2, n_u=1, n_demos=0)
        for fmt in ("lerobot", "csv"):
            with pytest.raises(StoreError, match="holds no demonstrations"):
                export(store, "empty", fmt, tmp_path / f"out-{fmt}")
        assert list(tmp_path.iterdir()) == []
        export(store, "empty", "npz", tmp_path / "empty.npz")  # the prior alone is a skill
        assert import_npz(store, tmp_path / "empty.npz", name="empty-2") == "empty-2"


def test_lerobot_stats_are_finite_without_iterations(tmp_path):
    """A demonstration accepted as inferred (no iteration) gives tau_R = tau_D, u_R = 0."""
    with open_store(tmp_path / "s.db") as store:
        add_skill(store, "ladder-x", n_context=2, n_dims=3, n_u=4, n_demos=2, iterations=0)
        export(store, "ladder-x", "lerobot", tmp_path / "ds")
        check_lerobot_against_store(tmp_path / "ds", store, "ladder-x", tmp_path)
    info = json.loads((tmp_path / "ds" / "meta" / "info.json").read_text())
    assert info["features"]["observation.effort"]["shape"] == [4]


def test_lerobot_refuses_existing_folders_unless_forced(taught, tmp_path):
    tmp_path = tmp_path / "out"
    tmp_path.mkdir()
    out = tmp_path / "ds"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    with open_store(taught, read_only=True) as store:
        with pytest.raises(StoreError, match="not empty"):
            export_lerobot(store, "reach", out)
        assert [p.name for p in out.iterdir()] == ["keep.txt"]
        export(store, "reach", "lerobot", out, force=True)
    assert not (out / "keep.txt").exists() and (out / "meta" / "info.json").is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["ds"]  # no temporary left


def test_export_arguments(taught, tmp_path):
    assert default_out("a b/c", "lerobot").name == "a_b_c_lerobot"
    assert default_out("reach", "npz").name == "reach.npz"
    with open_store(taught, read_only=True) as store:
        with pytest.raises(
            ValueError, match="unknown export format 'hdf5'; valid: npz, csv, lerobot"
        ):
            export(store, "reach", "hdf5", tmp_path / "x")


def test_cli_export_force_and_import_messages(taught, tmp_path, capsys):
    from incremp.cli import main

    out = tmp_path / "r.npz"
    base = ["skills", "export", "reach", "--store", str(taught), "--format", "npz"]
    assert main([*base, "--out", str(out)]) == 0
    assert main([*base, "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    assert main([*base, "--out", str(out), "--force"]) == 0
    assert main([*base, "--out", str(tmp_path / "nope" / "r.npz")]) == 2
    assert "does not exist; create it first" in capsys.readouterr().err
    assert (
        main(
            [
                "skills",
                "export",
                "reach",
                "--store",
                str(taught),
                "--format",
                "csv",
                "--out",
                str(tmp_path / "r.csv"),
            ]
        )
        == 0
    )
    new_store = tmp_path / "new.db"
    assert main(["skills", "import", str(tmp_path / "r.csv"), "--store", str(new_store)]) == 2
    err = capsys.readouterr().err
    assert ONE_WAY in err and "pickle" not in err and "internal error" not in err
    assert not new_store.exists()  # refused before a store was created
    with open_store(taught, read_only=True) as store:
        store.model("reach").save(tmp_path / "model.npz")
    # a bare model file is imported as a skill only under a name (test_store_model_import.py)
    assert main(["skills", "import", str(tmp_path / "model.npz"), "--store", str(new_store)]) == 2
    assert "is a model file (model.save): it has no skill name; pass --name" in (
        capsys.readouterr().err
    )
    assert not new_store.exists()


# -- every skill the project makes ------------------------------------------------------------


@pytest.fixture(scope="module")
def every_skill(tmp_path_factory):
    """One seed of each experiment recorded into one store (particle, ladder, golf, mixtures)."""
    from incremp import experiments

    root = tmp_path_factory.mktemp("every")
    path = root / "skills.db"
    for name in ("particle", "ladder", "golf", "multimodal"):
        experiments.load(name).run(root / name, seed=0, seeds=1, store=str(path), progress=False)
    return path


@pytest.mark.slow
def test_every_skill_exports_and_reads_back(every_skill, tmp_path):
    from incremp.core.mixture import ContextualMixture

    with open_store(every_skill) as store:
        names = store.skill_names()
        assert {"particle-seed0", "ladder-seed0", "golf-seed0", "golf-distance-seed0"} <= set(names)
        assert any(store.skill(n).model_class == "ContextualMixture" for n in names)
        for name in names:
            out = tmp_path / name
            out.mkdir()
            export(store, name, "lerobot", out / "ds")
            check_lerobot_against_store(out / "ds", store, name, tmp_path)
            export(store, name, "npz", out / "s.npz")
            cls = {"ContextualProMP": ContextualProMP, "ContextualMixture": ContextualMixture}
            loaded = cls[store.skill(name).model_class].load(out / "s.npz")
            assert loaded.n_samples_ == store.model(name).n_samples_
            copy = import_npz(store, out / "s.npz", name=f"{name}-copy")
            assert (
                models.state_difference(
                    store.state(store.skill(copy).head_id), store.state(store.skill(name).head_id)
                )
                < 1e-9
            )
            export(store, name, "csv", out / "s.csv")
            side = json.loads((out / "s.csv.json").read_text())
            assert all(c["unit"] != "?" for c in side["columns"]), name
