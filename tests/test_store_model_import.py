"""``incremp skills import model.npz``: a model trained in a script becomes a skill or a version.

The researcher fits a ContextualProMP (or a ContextualMixture) in their own code, calls
``model.save("model.npz")``, imports it with ``skills import model.npz --name NAME --scenario S``
and teaches on from it; the store's model predicts what the saved one predicted.
"""

from __future__ import annotations

import json
import tracemalloc
import zipfile

import numpy as np
import pytest

from incremp import suite
from incremp.cli import main
from incremp.core.contextual import ContextualProMP
from incremp.errors import ModelFileError, StoreError
from incremp.robots.particle import Particle
from incremp.store import models, open_store
from incremp.store.export import export, import_npz
from incremp.store.modelimport import import_model
from incremp.teaching.protocols import Trajectory
from store_helpers import teach_into

CONTEXTS = np.array([[3.0, -2.0], [-4.0, 1.0], [0.5, 0.5], [4.5, 4.0]])


def _script_model(kind: str, seed: int = 0, n: int = 8):
    """What a researcher's own script would do: build a model, fit trajectories, save it."""
    robot = Particle()
    x = robot.x()
    model = suite.make_model("obstacle", Trajectory(np.column_stack([x, 0 * x]), robot.dt),
                             kind=kind)
    rng = np.random.default_rng(seed)
    for _ in range(n):
        c = rng.uniform(-5, 5, 2)
        side = 1.0 if c.sum() < 0 else -1.0  # two modes for the mixture
        y = np.interp(x, [0, 0.3, 0.5, 0.7, 1], [0, c[0], c.mean() + 2 * side, c[1], 0])
        model.partial_fit(np.column_stack([x, y]), c)
    return model


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _one_line_error(code: int, err: str, *parts: str) -> str:
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("incremp: error: "), err
    for part in parts:
        assert part in lines[0], lines[0]
    return lines[0]


def _same_predictions(a, b, tol: float = 1e-12) -> None:
    for c in CONTEXTS:
        pa, pb = a.predict(c, 60), b.predict(c, 60)
        assert np.max(np.abs(pa.mean - pb.mean)) <= tol
        assert np.max(np.abs(pa.std - pb.std)) <= tol


@pytest.mark.parametrize("kind", ["single", "mixture"])
def test_a_saved_model_imports_as_a_skill_that_predicts_what_it_predicted(kind, capsys, tmp_path):
    model = _script_model(kind)
    file = model.save(tmp_path / "model.npz")
    store = tmp_path / "skills.db"
    code, out, err = run(capsys, "skills", "import", str(file), "--name", "reach",
                         "--scenario", "particle", "--store", str(store))
    assert code == 0, err
    assert "as skill 'reach' (scenario particle, robot particle)" in out
    assert f"teach on with: incremp teach particle --skill reach --store {store}" in out
    with open_store(store, read_only=True) as s:
        stored = s.model("reach")
        info = s.skill("reach")
        assert type(stored) is type(model) and stored.n_samples_ == model.n_samples_
        assert info.settings["scene"] == "particle" and info.robot == "particle"
        assert [snap.kind for snap in s.snapshots("reach")] == ["prior"]
        assert "imported from model.npz" in s.head("reach").note
        assert s.verify("reach") == 0.0
    _same_predictions(stored, model)
    code, out, _ = run(capsys, "skills", "show", "reach", "--store", str(store))
    assert code == 0 and "consistent" in out


def test_a_model_that_does_not_fit_the_scenario_is_refused_naming_both(capsys, tmp_path):
    arm = ContextualProMP.with_prior(3, 2, n_basis=10)  # three joints: the ladder's sizes
    file = arm.save(tmp_path / "arm.npz")
    store = tmp_path / "skills.db"
    code, _, err = run(capsys, "skills", "import", str(file), "--name", "reach",
                       "--scenario", "particle", "--store", str(store))
    _one_line_error(code, err, "n_dims 3 and n_context 2", "scenario 'particle' needs n_dims 2 "
                    "(x, y) and n_context 2 (y1, y2)", "it fits: ladder", "nothing imported")
    assert not store.exists()  # refused before the store was opened
    golf = ContextualProMP.with_prior(2, 1, n_basis=10)
    code, _, err = run(capsys, "skills", "import", str(golf.save(tmp_path / "g.npz")), "--name",
                       "g", "--scenario", "golf", "--store", str(store))
    _one_line_error(code, err, "n_dims 2 and n_context 1", "needs n_dims 3 (shoulder, elbow, "
                    "wrist) and n_context 1 (distance)", "it fits none of")
    with pytest.raises(SystemExit) as exit_:
        main(["skills", "import", str(file), "--name", "reach", "--scenario", "moon",
              "--store", str(store)])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and "invalid choice: 'moon'" in err and "'particle'" in err
    code, _, err = run(capsys, "skills", "import", str(file), "--store", str(store))
    _one_line_error(code, err, "model file (model.save)", "pass --name NAME")
    code, _, err = run(capsys, "skills", "import", str(file), "--name", "reach",
                       "--store", str(store))
    _one_line_error(code, err, "no skill 'reach'", "--scenario, one of particle, obstacle, "
                    "ladder, golf, golf-distance", "--robot")


def test_damaged_oversized_and_bomb_model_files_are_refused_before_the_store(capsys, tmp_path):
    model = _script_model("single")
    good = model.save(tmp_path / "model.npz")
    store = tmp_path / "skills.db"
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    code, _, err = run(capsys, "skills", "import", str(truncated), "--name", "a", "--scenario",
                       "particle", "--store", str(store))
    assert code == 2 and "incremp: error:" in err and "Traceback" not in err
    # a header that declares 10**7 dimensions
    header, arrays = model.to_state()
    from incremp.core import modelfile

    huge = modelfile.write(tmp_path / "huge.npz", {**header, "n_dims": 10**7}, arrays)
    code, _, err = run(capsys, "skills", "import", str(huge), "--name", "a", "--scenario",
                       "particle", "--store", str(store))
    _one_line_error(code, err, "'n_dims' must be an integer in [1, 4096], got 10000000")
    # a decompression bomb: a small file whose data_scatter inflates to 256 MB of zeros
    bomb = tmp_path / "bomb.npz"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as zf:
        for info in src.infolist():
            if info.filename != "data_scatter.npy":
                zf.writestr(info.filename, src.read(info))
        npy = np.lib.format.header_data_from_array_1_0(np.zeros(1))
        npy["shape"] = (2**25,)
        with zf.open("data_scatter.npy", "w", force_zip64=True) as f:
            np.lib.format.write_array_header_1_0(f, npy)
            for _ in range(256):
                f.write(bytes(2**20))
    assert bomb.stat().st_size < 2**20
    with open_store(tmp_path / "other.db") as s:
        tracemalloc.start()
        try:
            with pytest.raises(ModelFileError, match=r"would decompress to \d+ bytes, more than"):
                import_model(s, bomb, name="a", scenario="particle")
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert peak < 32 * 2**20, peak
        assert s.skill_names() == []
    assert not store.exists()


def test_a_model_file_is_a_new_version_of_a_skill_and_restore_brings_the_old_one_back(
    capsys, tmp_path
):
    store = tmp_path / "skills.db"
    teach_into(store, n_contexts=3)  # skill "reach" (particle), 3 demonstrations
    with open_store(store, read_only=True) as s:
        old_head, old_model = s.skill("reach").head_id, s.model("reach")
    model = _script_model("single", seed=4)
    file = model.save(tmp_path / "retrained.npz")
    code, out, err = run(capsys, "skills", "import", str(file), "--name", "reach",
                         "--store", str(store))
    assert code == 0, err
    assert f"new version of skill 'reach': snapshot {old_head + 1} replaces snapshot {old_head}"\
        in out and f"incremp skills restore reach {old_head}" in out
    with open_store(store) as s:
        head = s.head("reach")
        assert head.kind == "prior" and head.parent_id == old_head
        assert s.skill("reach").active == ()  # the script's demonstrations are not in the store
        assert s.verify("reach") == 0.0
        _same_predictions(s.model("reach"), model)
        with pytest.raises(StoreError, match="holds no demonstration"):
            s.undo("reach")
        s.restore("reach", old_head)
        assert s.skill("reach").active == (1, 2, 3) and s.verify("reach") == 0.0
        _same_predictions(s.model("reach"), old_model, tol=0.0)
        # another class, another basis: refused, naming what differs
        mixture = _script_model("mixture").save(tmp_path / "mix.npz")
        with pytest.raises(StoreError, match="holds a ContextualProMP, not a ContextualMixture"):
            import_model(s, mixture, name="reach")
        coarse = ContextualProMP.with_prior(2, 2, n_basis=7).save(tmp_path / "coarse.npz")
        with pytest.raises(StoreError, match=r"n_basis 7 \(the skill has 20\)"):
            import_model(s, coarse, name="reach")
        with pytest.raises(StoreError, match="taught in scenario 'particle', not 'obstacle'"):
            import_model(s, file, name="reach", scenario="obstacle")
        n = len(s.snapshots("reach"))
    with open_store(store, read_only=True) as s:
        assert len(s.snapshots("reach")) == n  # nothing written by the refusals


def test_a_reimported_skill_taught_on_exports_and_imports_again(tmp_path):
    """The export's prior is the root the head descends from (the second prior, not the first)."""
    from incremp.store import StoreRecorder
    from store_helpers import particle_session

    store = tmp_path / "skills.db"
    teach_into(store, n_contexts=2)
    with open_store(store) as s:
        import_model(s, _script_model("single").save(tmp_path / "m.npz"), name="reach")
        session = particle_session(1)
        session.model = s.model("reach")
        StoreRecorder.attach(session, s, "reach")
        session.teach(np.array([2.0, -1.0]))  # a demonstration on top of the imported model
        assert len(s.skill("reach").active) == 1 and s.verify("reach") == 0.0
        out = export(s, "reach", "npz", tmp_path / "reach.npz")
        assert import_npz(s, out, name="copy") == "copy"
        state = models.state_of(s.model("copy"))
        assert models.state_difference(state, models.state_of(s.model("reach"))) <= 1e-12


def test_the_console_teaches_on_from_an_imported_model(tmp_path):
    """``incremp teach particle --skill NAME`` continues the imported model."""
    from incremp.web.app import create_app
    from incremp.web.server import ServerThread
    from test_web import Client, make_manager, teach_one_push

    model = _script_model("single")
    store = tmp_path / "skills.db"
    with open_store(store) as s:
        import_model(s, model.save(tmp_path / "model.npz"), name="mine", scenario="particle")
    manager = make_manager(store, skill="mine")
    with ServerThread(create_app(manager)) as srv:
        client = Client(srv)
        _same_predictions(manager.model, model)
        teach_one_push(client)
        client.send({"type": "accept"})
        update = client.until(lambda m: m["type"] == "update")
        assert update["n_samples"] == model.n_samples_ + 1
        client.close()
    with open_store(store, read_only=True) as s:
        assert [snap.kind for snap in s.snapshots("mine")] == ["prior", "update"]
        assert s.verify("mine") == 0.0 and s.model("mine").n_samples_ == model.n_samples_ + 1


def _list_rows(out: str) -> dict[str, dict[str, str]]:
    lines = [line.split() for line in out.splitlines() if line and not line.startswith("(")]
    head = lines[0]
    return {r[0]: dict(zip(head, r, strict=False)) for r in lines[1:]}


def test_list_and_show_say_how_many_imported_samples_a_skill_holds(capsys, tmp_path):
    """An imported model's samples are in no demonstration: DEMOS 0/0 alone would hide them."""
    store = tmp_path / "skills.db"
    teach_into(store, n_contexts=3)  # "reach": 3 store demonstrations, nothing imported
    model = _script_model("single", n=8)
    with open_store(store) as s:
        old_head = s.skill("reach").head_id
        import_model(s, model.save(tmp_path / "model.npz"), name="mine", scenario="particle")
    code, out, _ = run(capsys, "skills", "list", "--store", str(store))
    assert code == 0
    rows = _list_rows(out)
    assert (rows["mine"]["DEMOS"], rows["mine"]["IMPORTED"]) == ("0/0", "8")
    assert (rows["reach"]["DEMOS"], rows["reach"]["IMPORTED"]) == ("3/3", "-")
    assert ("(IMPORTED: samples the model was fitted on outside the store, in no demonstration "
            "(skills import MODEL.npz), not undoable one by one: mine 8;") in out
    code, out, _ = run(capsys, "skills", "list", "--store", str(store), "--json")
    by_name = {i["name"]: i for i in json.loads(out)}
    assert by_name["mine"]["imported_samples"] == 8 and by_name["reach"]["imported_samples"] == 0
    code, out, _ = run(capsys, "skills", "show", "mine", "--store", str(store))
    assert code == 0
    assert "model      ContextualProMP, 8 samples" in out
    assert ("imported   8 samples fitted outside the store (model.npz), in no demonstration: "
            "not undoable one by one") in out
    code, out, _ = run(capsys, "skills", "show", "reach", "--store", str(store))
    assert "imported " not in out
    code, out, _ = run(capsys, "skills", "show", "mine", "--store", str(store), "--json")
    shown = json.loads(out)
    assert shown["imported_samples"] == 8 and shown["n_samples"] == 8
    # a new version of "reach" from a script: its 3 demonstrations leave the model, 8 samples come
    code, _, err = run(capsys, "skills", "import", str(tmp_path / "model.npz"), "--name", "reach",
                       "--store", str(store))
    assert code == 0, err
    rows = _list_rows(run(capsys, "skills", "list", "--store", str(store))[1])
    assert (rows["reach"]["DEMOS"], rows["reach"]["IMPORTED"]) == ("0/3", "8")
    # restoring the old head brings back its root: nothing imported
    assert run(capsys, "skills", "restore", "reach", str(old_head), "--store", str(store))[0] == 0
    rows = _list_rows(run(capsys, "skills", "list", "--store", str(store))[1])
    assert (rows["reach"]["DEMOS"], rows["reach"]["IMPORTED"]) == ("3/3", "-")
