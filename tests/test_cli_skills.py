"""``incremp skills ...`` through the real entry point: every subcommand, success and failure.

Exit codes: 0 success, 2 bad input (one line on stderr, no traceback unless ``--debug``).
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from incremp.cli import main
from incremp.errors import StoreError
from incremp.store import STORE_ENV, models, open_store
from store_helpers import teach_into


@pytest.fixture
def store_path(tmp_path):
    path = tmp_path / "skills.db"
    teach_into(path, n_contexts=4)
    return path


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code: int, err: str, match: str) -> None:
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("incremp: error: ") and match in lines[0], lines[0]
    assert "Traceback" not in err


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# -- list / show / history -----------------------------------------------------------------


def test_list(capsys, store_path, tmp_path):
    code, out, err = run(capsys, "skills", "list", "--store", str(store_path))
    assert code == 0 and err == ""
    assert out.splitlines()[0].split()[:3] == ["NAME", "ROBOT", "DEMOS"]
    assert out.splitlines()[1].split()[:3] == ["reach", "particle", "4/4"]
    code, out, _ = run(capsys, "skills", "list", "--json", "--store", str(store_path))
    assert code == 0
    (skill,) = json.loads(out)
    assert skill["name"] == "reach" and skill["active"] == [1, 2, 3, 4] and skill["head"] == 5
    empty = tmp_path / "empty.db"
    open_store(empty).close()
    code, out, _ = run(capsys, "skills", "list", "--store", str(empty))
    assert code == 0 and out.startswith("no skills in")


def test_list_uses_the_environment_default(capsys, store_path, monkeypatch):
    monkeypatch.setenv(STORE_ENV, str(store_path))
    code, out, _ = run(capsys, "skills", "list")
    assert code == 0 and "reach" in out


def test_show(capsys, store_path):
    code, out, err = run(capsys, "skills", "show", "reach", "--store", str(store_path))
    assert code == 0 and err == ""
    assert "rebuild    consistent (max relative difference 0)" in out
    assert "holds      4 of 4 demonstrations (1,2,3,4); 0 incomplete" in out
    code, out, _ = run(capsys, "skills", "show", "reach", "--json", "--store", str(store_path))
    summary = json.loads(out)
    assert code == 0 and summary["consistent"] and summary["rebuild_difference"] == 0.0
    assert len(summary["demonstration_list"]) == 4
    assert summary["settings"]["model"]["n_basis"] == 20


def test_history(capsys, store_path):
    code, out, _ = run(capsys, "skills", "history", "reach", "--store", str(store_path))
    assert code == 0
    lines = out.splitlines()
    assert lines[0].split()[:6] == ["SNAPSHOT", "KIND", "CHANGE", "PARENT", "HOLDS", "SCORE"]
    assert lines[1].split()[:2] == ["1", "prior"]
    assert lines[2].split()[:4] == ["2", "update", "+demo", "1"]
    assert lines[5].startswith("5 *") and lines[6].startswith("(* = current model")
    code, out, _ = run(capsys, "skills", "history", "reach", "--json", "--store", str(store_path))
    history = json.loads(out)
    rows = history["snapshots"]
    assert [r["kind"] for r in rows] == ["prior"] + ["update"] * 4
    assert rows[-1]["head"] and rows[-1]["active"] == [1, 2, 3, 4]
    assert [d["state"] for d in history["demonstrations"]] == ["held"] * 4


def test_history_shows_every_iterations_eq_21_mse(capsys, store_path):
    """The scores shown are eq. 21 of the stored tracked runs, recomputed here from tau_R."""
    from incremp.tasks.particle import mse, via_point_errors

    code, out, _ = run(capsys, "skills", "history", "reach", "--json", "--store", str(store_path))
    history = json.loads(out)
    with open_store(store_path, read_only=True) as store:
        for demo in history["demonstrations"]:
            stored = store.iterations(demo["id"])
            assert len(demo["iterations"]) == len(stored) >= 1
            for shown, it in zip(demo["iterations"], stored, strict=True):
                expected = mse(it.tau_robot, store.demonstration(demo["id"]).context)
                assert shown["score"]["name"] == "mse" and shown["score"]["units"] == "units^2"
                assert shown["score"]["value"] == pytest.approx(expected, rel=1e-12, abs=1e-15)
                within = np.abs(via_point_errors(it.tau_robot, demo["context"])) <= 0.5
                assert shown["score"]["success"] == bool(within.all())
    for snap in history["snapshots"][1:]:  # an update's score: its demonstration's last run
        demo = next(d for d in history["demonstrations"] if d["id"] == snap["demonstration"])
        assert snap["score"] == demo["iterations"][-1]["score"]
    code, out, _ = run(capsys, "skills", "history", "reach", "--store", str(store_path))
    table = out[out.index("DEMO  STATE"):].splitlines()
    first = history["demonstrations"][0]["iterations"]
    assert table[1].split()[:3] == ["1", "held", str(len(first))]
    assert f"mse {first[0]['score']['value']:.3g} units^2" in table[1] and " -> " in table[1]


@pytest.mark.parametrize("command", ["show", "history", "undo", "export"])
def test_unknown_skill(capsys, store_path, command):
    extra = ["--format", "npz"] if command == "export" else []
    code, _, err = run(capsys, "skills", command, "nope", *extra, "--store", str(store_path))
    assert_one_line_error(code, err, "unknown skill 'nope'; valid choices: reach")


def test_missing_store(capsys, tmp_path):
    for argv in (["list"], ["show", "x"], ["undo", "x"], ["export", "x", "--format", "csv"]):
        code, _, err = run(capsys, "skills", *argv, "--store", str(tmp_path / "none.db"))
        assert_one_line_error(code, err, "no skill store at")
    assert not (tmp_path / "none.db").exists()


# -- undo / restore ------------------------------------------------------------------------


def test_undo_and_restore(capsys, store_path):
    with open_store(store_path, read_only=True) as store:
        before = store.state(store.head("reach").id)
    code, out, err = run(capsys, "skills", "undo", "reach", "--store", str(store_path))
    assert code == 0 and err == ""
    assert out.startswith("skill 'reach': removed demonstration 4 -> snapshot 6 (holds 1,2,3;")
    assert "incremp skills restore reach 5" in out
    code, out, _ = run(
        capsys,
        "skills",
        "undo",
        "reach",
        "--demo",
        "2",
        "--note",
        "pushed wrong",
        "--store",
        str(store_path),
    )
    assert code == 0 and "removed demonstration 2 -> snapshot 7 (holds 1,3;" in out
    code, out, _ = run(capsys, "skills", "restore", "reach", "5", "--store", str(store_path))
    assert code == 0 and out.startswith("skill 'reach': restored snapshot 5 -> snapshot 8")
    with open_store(store_path, read_only=True) as store:
        assert models.state_difference(store.state(store.head("reach").id), before) == 0.0
        assert store.snapshots("reach")[6].note == "pushed wrong"
        assert store.verify("reach") == 0.0


def test_undo_restore_failures(capsys, store_path):
    code, _, err = run(capsys, "skills", "undo", "reach", "--demo", "9", "--store", str(store_path))
    assert_one_line_error(code, err, "demonstration 9 is not in the current model of skill 'reach'")
    code, _, err = run(capsys, "skills", "restore", "reach", "99", "--store", str(store_path))
    assert_one_line_error(code, err, "unknown snapshot of skill 'reach' 99; valid choices:")
    for _ in range(4):
        assert run(capsys, "skills", "undo", "reach", "--store", str(store_path))[0] == 0
    code, _, err = run(capsys, "skills", "undo", "reach", "--store", str(store_path))
    assert_one_line_error(code, err, "nothing to undo")


# -- export / import -----------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["npz", "csv", "lerobot"])
def test_export_formats(capsys, store_path, tmp_path, fmt):
    out_path = tmp_path / f"out-{fmt}"
    code, out, err = run(
        capsys,
        "skills",
        "export",
        "reach",
        "--format",
        fmt,
        "--out",
        str(out_path),
        "--store",
        str(store_path),
    )
    assert code == 0 and err == "" and out.strip() == str(out_path)
    assert out_path.exists()
    if fmt == "lerobot":
        assert (out_path / "meta" / "info.json").exists()


def test_export_default_out(capsys, store_path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, _ = run(
        capsys, "skills", "export", "reach", "--format", "csv", "--store", str(store_path)
    )
    assert code == 0 and out.strip() == "reach.csv" and (tmp_path / "reach.csv").exists()


def test_export_bad_format_is_a_usage_error(capsys, store_path):
    with pytest.raises(SystemExit) as info:
        main(["skills", "export", "reach", "--format", "hdf5", "--store", str(store_path)])
    assert info.value.code == 2
    assert "invalid choice: 'hdf5'" in capsys.readouterr().err


def test_import(capsys, store_path, tmp_path):
    npz = tmp_path / "reach.npz"
    assert (
        run(
            capsys,
            "skills",
            "export",
            "reach",
            "--format",
            "npz",
            "--out",
            str(npz),
            "--store",
            str(store_path),
        )[0]
        == 0
    )
    other = tmp_path / "other.db"
    code, out, err = run(capsys, "skills", "import", str(npz), "--store", str(other))
    assert code == 0 and err == ""
    assert out.startswith("imported skill 'reach' into") and "4 demonstrations" in out
    code, _, err = run(capsys, "skills", "import", str(npz), "--store", str(other))
    assert_one_line_error(code, err, "already exists")
    code, out, _ = run(
        capsys, "skills", "import", str(npz), "--name", "again", "--store", str(other)
    )
    assert code == 0 and "'again'" in out
    with open_store(store_path) as a, open_store(other) as b:
        diff = models.state_difference(b.state(b.head("again").id), a.state(a.head("reach").id))
        assert diff < 1e-9
        assert b.verify("again") == 0.0


def test_import_failures(capsys, tmp_path):
    code, _, err = run(
        capsys, "skills", "import", str(tmp_path / "no.npz"), "--store", str(tmp_path / "s.db")
    )
    assert_one_line_error(code, err, "no file")
    junk = tmp_path / "junk.npz"
    np.savez(junk, x=np.zeros(2))
    code, _, err = run(capsys, "skills", "import", str(junk), "--store", str(tmp_path / "s.db"))
    assert_one_line_error(code, err, "not an incremp skill export")


# -- bad store files, --debug, usage -------------------------------------------------------


def test_bad_store_files_get_one_line_and_stay_untouched(capsys, store_path, tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("not a store\n" * 100)
    newer = tmp_path / "newer.db"
    newer.write_bytes(store_path.read_bytes())
    import sqlite3

    conn = sqlite3.connect(newer)
    conn.execute("PRAGMA user_version = 99")
    conn.commit()
    conn.close()
    damaged = tmp_path / "damaged.db"
    data = bytearray(store_path.read_bytes())
    data[4096 * 2 : 4096 * 2 + 1500] = b"\xa5" * 1500
    damaged.write_bytes(bytes(data))
    for path, match in (
        (text, "not an SQLite database"),
        (newer, "newer incremp"),
        (damaged, "damaged"),
    ):
        before = sha(path)
        for argv in (["list"], ["undo", "reach"], ["show", "reach"]):
            code, _, err = run(capsys, "skills", *argv, "--store", str(path))
            assert_one_line_error(code, err, match)
        assert sha(path) == before


def test_debug_shows_the_traceback(store_path):
    with pytest.raises(StoreError, match="nothing to undo|not in the current model"):
        main(["--debug", "skills", "undo", "reach", "--demo", "9", "--store", str(store_path)])


def test_skills_without_subcommand_and_help(capsys):
    code, _, err = run(capsys, "skills")
    assert code == 2 and "choose a subcommand" in err
    for sub in ("list", "show", "history", "undo", "accept", "discard", "restore", "export",
                "import"):
        with pytest.raises(SystemExit) as info:
            main(["skills", sub, "--help"])
        assert info.value.code == 0
        assert "--store" in capsys.readouterr().out


def _script() -> str:
    script = Path(sys.executable).with_name("incremp")
    if not script.exists():
        pytest.skip("the incremp console script is not installed next to this python")
    return str(script)


def test_the_installed_script(store_path, tmp_path):
    ok = subprocess.run(
        [_script(), "skills", "list", "--store", str(store_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert ok.returncode == 0 and "reach" in ok.stdout and ok.stderr == ""
    bad = tmp_path / "bad.db"
    bad.write_text("garbage" * 50)
    fail = subprocess.run(
        [_script(), "skills", "show", "reach", "--store", str(bad)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert fail.returncode == 2
    assert fail.stderr.count("\n") == 1 and fail.stderr.startswith("incremp: error: ")
    assert "Traceback" not in fail.stderr and fail.stdout == ""


# -- skill names and scenes of the console ---------------------------------------------------


@pytest.mark.parametrize(("argv", "skill"), [
    (["teach", "mujoco", "--model", "/models/my_arm.xml", "--site", "tip"], "my_arm"),
    (["teach", "mujoco", "--model", "other.xml", "--site", "tip", "--skill", "s"], "s"),
    (["teach", "arm"], None),  # the manager then names it after the scene ("arm")
])
def test_teach_mujoco_names_the_skill_after_the_model_file(argv, skill):
    from incremp.cli import build_parser
    from incremp.web.cli import skill_name

    assert skill_name(build_parser().parse_args(argv)) == skill


@pytest.mark.parametrize(("scene_name", "scene"), [("particle", "particle"), ("arm", "ladder")])
def test_a_console_skill_records_its_suite_scene(tmp_path, scene_name, scene):
    """``incremp teach arm`` teaches the ladder scenario: ``skills eval`` finds it by name."""
    pytest.importorskip("mujoco")
    from incremp import suite
    from incremp.store.scene import scene_of
    from incremp.web.manager import TeachingManager
    from incremp.web.scenes import make_scene

    manager = TeachingManager(make_scene(scene_name), tmp_path / "s.db", track_speed=0.0)
    manager.start()
    try:
        with open_store(tmp_path / "s.db", read_only=True) as store:
            info = store.skill(scene_name)
    finally:
        manager.stop()
    assert info.settings["scene"] == scene and scene in suite.names()
    assert scene_of(info.name, info.robot, info.settings) == scene
    assert scene_of(info.name, info.robot, {}) == scene  # a skill from before the setting


def test_a_discarded_demonstration_shows_as_discarded(capsys, store_path):
    with open_store(store_path) as store:
        demo = store.begin_demonstration("reach", [1.0, 1.0], np.zeros((501, 2)), dt=0.01)
        store.discard_demonstration(demo)
    code, out, _ = run(capsys, "skills", "show", "reach", "--store", str(store_path))
    assert code == 0 and "0 incomplete, 1 discarded" in out
    assert any(line.split()[:2] == [str(demo), "discarded"] for line in out.splitlines())
    code, out, _ = run(capsys, "skills", "history", "reach", "--store", str(store_path))
    assert any(line.split()[:3] == [str(demo), "discarded", "0"] for line in out.splitlines())
    code, out, _ = run(capsys, "skills", "list", "--json", "--store", str(store_path))
    (skill,) = json.loads(out)
    assert skill["incomplete"] == 0 and skill["discarded"] == 1
