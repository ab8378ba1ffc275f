"""``incremp skills ...``: look at, take back and move taught skills.

Subcommands (each takes ``--store PATH``; default ``$INCREMP_STORE`` or the user data folder)::

    incremp skills list
    incremp skills show NAME
    incremp skills history NAME
    incremp skills undo NAME [--demo ID]
    incremp skills accept NAME --demo ID [--interrupted]   (an incomplete one, into the model)
    incremp skills discard NAME --demo ID
    incremp skills restore NAME SNAPSHOT
    incremp skills export NAME --format npz|csv|lerobot [--out PATH] [--force]
    incremp skills import FILE [--name NAME] [--scenario SCENARIO] [--robot ROBOT]
    incremp skills eval NAME --context C... [--render FILE.png] [--json]   (incremp.cli_skills)
    incremp skills plot NAME [--context C...] --out FILE.png              (incremp.cli_skills)

Reading commands open the store read-only, so they are safe next to a running teaching session.
Errors are raised as :class:`~incremp.errors.StoreError` / ``UnknownNameError`` and printed by
:func:`incremp.cli.main` as one line with exit code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from incremp import progress
from incremp.errors import StoreError, printable
from incremp.store import default_store_path, open_store
from incremp.store.export import FORMATS, check_import_file, export, import_npz
from incremp.store.location import redact
from incremp.store.modelimport import check_fits, import_model, read_model
from incremp.store.scene import scene_names
from incremp.store.skills import REBUILD_TOLERANCE, SkillInfo, SkillStore
from incremp.teaching.protocols import Score


def add_parser(sub) -> None:
    """Register ``skills`` and its subcommands."""
    p = sub.add_parser(
        "skills",
        help="list, inspect, undo, restore, export and import taught skills",
        description="The skill store: every taught demonstration, every refinement iteration and "
        "a model snapshot after every change. History is append-only: undo and restore add a "
        f"snapshot and keep the old ones. Default store: {redact(str(default_store_path()))} "
        "(or $INCREMP_STORE).",
    )
    p.set_defaults(func=lambda args: _usage(p))
    skills = p.add_subparsers(dest="skills_command", metavar="SUBCOMMAND")

    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--store",
        default=None,
        metavar="PATH|URL",
        help="the store: an SQLite file or a postgresql://USER@HOST/DB URL (default: "
        "$INCREMP_STORE or the user data folder)",
    )
    as_json = argparse.ArgumentParser(add_help=False)
    as_json.add_argument("--json", action="store_true", help="print JSON instead of a table")

    s = skills.add_parser(
        "list",
        parents=[common, as_json],
        help="the skills in the store",
        description="One line per skill: name, robot, demonstrations held by "
        "the current model / committed, samples imported with the model (fitted outside the "
        "store, in no demonstration), incomplete ones, snapshots, head.",
    )
    s.set_defaults(func=_list)

    s = skills.add_parser(
        "show",
        parents=[common, as_json],
        help="one skill in detail",
        description="A skill's settings, current model, the demonstrations it "
        "holds, and a check that the model equals its rebuild from the history.",
    )
    s.add_argument("name", help="the skill")
    s.set_defaults(func=_show)

    s = skills.add_parser(
        "history",
        parents=[common, as_json],
        help="every snapshot and demonstration of a skill, with scores",
        description="Every snapshot, oldest first: prior, update (+demo), undo "
        "(-demo), restore (=snapshot). The last one is the current model. Then every "
        "demonstration (held, removed, incomplete or discarded) with the task's score of each "
        "iteration's tracked run (eq. 21's MSE for the particle, the distance and success for "
        "the arm's tasks). --json: {skill, snapshots, demonstrations}.",
    )
    s.add_argument("name", help="the skill")
    s.set_defaults(func=_history)

    s = skills.add_parser(
        "undo",
        parents=[common],
        help="take a demonstration out of the model",
        description="Remove a demonstration from the current model with the "
        "model's exact downdate; written as a new snapshot (nothing is deleted; "
        "'restore' brings the previous model back).",
    )
    s.add_argument("name", help="the skill")
    s.add_argument(
        "--demo",
        type=int,
        default=None,
        metavar="ID",
        help="the demonstration to remove (default: the last one added)",
    )
    s.add_argument("--note", default="", help="a note kept with the new snapshot")
    s.set_defaults(func=_undo)

    s = skills.add_parser(
        "accept",
        parents=[common],
        help="add an incomplete demonstration (taught, never committed) to the model",
        description="Add demonstration ID, taught but never added to the model (its accept was "
        "refused because the skill changed meanwhile, or it was interrupted; 'history' lists "
        "them), to the current model: its last tau_D gives w_M (eq. 4), committed as the "
        "console's --merge would have (a merge snapshot if the head moved since it was taught).",
    )
    s.add_argument("name", help="the skill")
    s.add_argument("--demo", type=int, required=True, metavar="ID", help="the demonstration")
    s.add_argument("--note", default="", help="a note kept with the new snapshot")
    s.add_argument(
        "--interrupted",
        action="store_true",
        help="also add an interrupted demonstration (refused without it): its last tau_D is a "
        "refinement the robot never tracked",
    )
    s.set_defaults(func=_accept)

    s = skills.add_parser(
        "discard",
        parents=[common],
        help="mark an incomplete demonstration as discarded (kept, never added or resumed)",
        description="Mark demonstration ID, taught but never added to the model, as discarded, "
        "as the console's Discard does: its iterations stay in the store, it is no longer "
        "counted as incomplete, resumed, accepted or exported.",
    )
    s.add_argument("name", help="the skill")
    s.add_argument("--demo", type=int, required=True, metavar="ID", help="the demonstration")
    s.set_defaults(func=_discard)

    s = skills.add_parser(
        "restore",
        parents=[common],
        help="make an earlier snapshot current",
        description="Make SNAPSHOT (an id from 'history') the current model, as "
        "a new snapshot with exactly its state.",
    )
    s.add_argument("name", help="the skill")
    s.add_argument("snapshot", type=int, help="the snapshot id (see 'history')")
    s.add_argument("--note", default="", help="a note kept with the new snapshot")
    s.set_defaults(func=_restore)

    s = skills.add_parser(
        "export",
        parents=[common],
        help="write a skill to npz, csv or LeRobot",
        description="Export the demonstrations the current model holds: npz "
        "(everything; 'import' reads it back), csv (one row per time step), "
        "lerobot (a LeRobotDataset v3.0 folder: parquet + meta JSON).",
    )
    s.add_argument("name", help="the skill")
    s.add_argument("--format", required=True, choices=FORMATS, help="output format")
    s.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output file (npz, csv) or folder (lerobot); default NAME.npz, NAME.csv, "
        "NAME_lerobot/. Its folder must exist.",
    )
    s.add_argument("--force", action="store_true", help="replace an existing export at --out")
    progress.add_argument(s)
    s.set_defaults(func=_export)

    s = skills.add_parser(
        "import",
        parents=[common],
        help="add a skill from an npz export or a model.npz saved in a script",
        description="FILE is either a file written by 'export --format npz' (a new skill: "
        "its demonstrations replayed onto its prior; refused unless the result equals the "
        "exported model), or a model file written by ContextualProMP.save / "
        "ContextualMixture.save: then --name is needed, and the model becomes a new skill "
        "taught in --scenario (its sizes are checked against it) or, if the skill exists, its "
        "new version (a new snapshot; 'restore' brings the old one back).",
    )
    s.add_argument("file", type=Path, help="the .npz export or model file")
    s.add_argument(
        "--name",
        default=None,
        help="name of the skill (default for an export: the exported one; needed for a "
        "model file: a new skill, or an existing one to give a new version)",
    )
    s.add_argument(
        "--scenario",
        default=None,
        choices=scene_names(),
        help="model file only: the scenario the new skill is taught in (its n_dims and "
        "n_context must fit)",
    )
    s.add_argument(
        "--robot",
        default=None,
        help="model file only: the robot of a new skill (default: the scenario's console "
        "robot: arm for ladder, else the scenario's name)",
    )
    progress.add_argument(s)
    s.set_defaults(func=_import)


def _usage(parser: argparse.ArgumentParser) -> int:
    parser.print_usage(sys.stderr)
    print(
        "incremp skills: error: choose a subcommand: list, show, history, undo, accept, "
        "discard, restore, export, import, eval, plot",
        file=sys.stderr,
    )
    return 2


def _open(args: argparse.Namespace, *, write: bool) -> SkillStore:
    path = args.store if args.store is not None else default_store_path()
    return open_store(path, read_only=not write, create=False)


def _show_progress(args: argparse.Namespace) -> bool | None:
    """``--progress`` / ``--no-progress``; ``None``: bars only when stderr is a terminal."""
    return getattr(args, "progress", None)


def _fmt_active(active: tuple[int, ...]) -> str:
    return ",".join(map(str, active)) if active else "-"


def _skill_json(info: SkillInfo) -> dict:
    return {
        "name": info.name,
        "robot": info.robot,
        "model_class": info.model_class,
        "created": info.created,
        "head": info.head_id,
        "snapshots": info.n_snapshots,
        "demonstrations": info.n_demonstrations,
        "incomplete": info.n_incomplete,
        "discarded": info.n_discarded,
        "imported_samples": info.n_imported,
        "active": list(info.active),
    }


def _list(args: argparse.Namespace) -> int:
    with _open(args, write=False) as store:
        infos = store.skills()
    if args.json:
        print(json.dumps([_skill_json(i) for i in infos], indent=1))
        return 0
    if not infos:
        print(f"no skills in {store.path}")
        return 0
    rows = [("NAME", "ROBOT", "DEMOS", "IMPORTED", "INCOMPLETE", "SNAPSHOTS", "HEAD", "CREATED")]
    for i in infos:
        rows.append(
            (
                printable(i.name),
                printable(i.robot or "-"),
                f"{len(i.active)}/{i.n_demonstrations}",
                f"{i.n_imported:g}" if i.n_imported else "-",
                str(i.n_incomplete),
                str(i.n_snapshots),
                str(i.head_id),
                printable(i.created[:19]),
            )
        )
    _table(rows)
    carried = [i for i in infos if i.n_imported]
    if carried:
        print(
            "(IMPORTED: samples the model was fitted on outside the store, in no demonstration "
            "(skills import MODEL.npz), not undoable one by one: "
            + ", ".join(f"{printable(i.name)} {i.n_imported:g}" for i in carried)
            + "; DEMOS: held by the model / committed in the store)"
        )
    left = [i for i in infos if i.n_incomplete]
    if left:
        print(
            "(INCOMPLETE: taught but not in the model, kept with every iteration: "
            + ", ".join(f"{printable(i.name)} {i.n_incomplete}" for i in left)
            + "; see incremp skills history NAME)"
        )
    return 0


def _table(rows: list[tuple[str, ...]]) -> None:
    widths = [max(len(r[k]) for r in rows) for k in range(len(rows[0]))]
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip())


def _show(args: argparse.Namespace) -> int:
    with _open(args, write=False) as store:
        info = store.skill(args.name)
        demos = {d.id: d for d in store.demonstrations(args.name)}
        model = store.model(args.name)
        diff = store.verify(args.name)
    consistent = diff <= REBUILD_TOLERANCE
    summary = {
        **_skill_json(info),
        "settings": info.settings,
        "n_samples": float(getattr(model, "n_samples_", float("nan"))),
        "rebuild_difference": diff,
        "consistent": consistent,
        "demonstration_list": [
            {
                "id": d.id,
                "context": d.context.tolist(),
                "teacher": d.teacher,
                "iterations": d.n_iterations,
                "complete": d.complete,
                "state": _demo_state(d, info.active),
                "active": d.id in info.active,
                "started": d.started,
                "finished": d.finished,
            }
            for d in demos.values()
        ],
    }
    if args.json:
        print(json.dumps(summary, indent=1))
        return 0 if consistent else 1
    print(f"skill      {printable(info.name)}")
    print(f"robot      {printable(info.robot or '-')}")
    print(f"model      {printable(info.model_class)}, {summary['n_samples']:g} samples")
    print(f"created    {printable(info.created)}")
    print(f"head       snapshot {info.head_id} ({info.n_snapshots} snapshots)")
    print(
        f"holds      {len(info.active)} of {info.n_demonstrations} demonstrations "
        f"({_fmt_active(info.active)}); {info.n_incomplete} incomplete"
        + (f", {info.n_discarded} discarded" if info.n_discarded else "")
        + (" (why, and what to do: skills history)" if info.n_incomplete else "")
    )
    if info.n_imported:
        source = info.settings.get("imported")
        print(
            f"imported   {info.n_imported:g} samples fitted outside the store"
            + (f" ({printable(str(source))})" if source else "")
            + ", in no demonstration: not undoable one by one"
        )
    print(
        f"rebuild    {'consistent' if consistent else 'INCONSISTENT'} "
        f"(max relative difference {diff:.3g})"
    )
    settings = {k: v for k, v in info.settings.items() if k != "model"}
    if settings:
        print(f"settings   {json.dumps(settings, sort_keys=True)}")
    if demos:
        rows = [("DEMO", "STATE", "ITERATIONS", "CONTEXT", "STARTED")]
        for d in demos.values():
            state = _demo_state(d, info.active)
            ctx = np.array2string(d.context, precision=3, separator=",", max_line_width=60)
            rows.append((str(d.id), state, str(d.n_iterations), ctx, printable(d.started[:19])))
        print()
        _table(rows)
    if not consistent:
        print(
            f"incremp: the stored model of {info.name!r} differs from its rebuild "
            f"({diff:.3g} > {REBUILD_TOLERANCE:g})",
            file=sys.stderr,
        )
        return 1
    return 0


def _score_json(score: Score | None) -> dict | None:
    if score is None:
        return None
    value = score.value if np.isfinite(score.value) else None
    return {"value": value, "success": score.success, "name": score.name, "units": score.units}


def _score_text(score: Score | None) -> str:
    """``"mse 0.031 ok"``, ``"min_distance 0.0163 m no"``; ``"-"`` without a score."""
    if score is None:
        return "-"
    units = f" {score.units}" if score.units else ""
    return f"{score.name} {score.value:.3g}{units} {'ok' if score.success else 'no'}"


def _demo_state(demo, active: tuple[int, ...]) -> str:
    if demo.state == "complete":
        return "held" if demo.id in active else "removed"
    return demo.state  # incomplete, discarded


def _history_json(name, snaps, actives, demos, scores, info) -> dict:
    def final(demo_id):
        its = scores.get(demo_id) or []
        return _score_json(its[-1].score) if its else None

    return {
        "skill": name,
        "snapshots": [
            {
                "id": s.id,
                "kind": s.kind,
                "parent": s.parent_id,
                "demonstration": s.demonstration_id,
                "target": s.target_id,
                "base": s.base_id,
                "n_samples": s.n_samples,
                "note": s.note,
                "created": s.created,
                "active": actives[s.id],
                "head": s is snaps[-1],
                "score": None if s.demonstration_id is None else final(s.demonstration_id),
            }
            for s in snaps
        ],
        "demonstrations": [
            {
                "id": d.id,
                "state": _demo_state(d, info.active),
                "context": d.context.tolist(),
                "started": d.started,
                "finished": d.finished,
                "discarded": d.discarded,
                "iterations": [
                    {"index": it.index, "updated": it.updated, "score": _score_json(it.score),
                     "projection": it.projection}
                    for it in scores.get(d.id, [])
                ],
            }
            for d in demos
        ],
    }


def _history(args: argparse.Namespace) -> int:
    with _open(args, write=False) as store:
        info = store.skill(args.name)
        snaps = store.snapshots(args.name)
        actives = {s.id: store.active(args.name, s.id) for s in snaps}
        demos = store.demonstrations(args.name)
        scores = store.scores(args.name)
        left = store.incomplete(args.name)
    if args.json:
        out = _history_json(args.name, snaps, actives, demos, scores, info)
        why = {i.id: i for i in left}
        for d in out["demonstrations"]:
            if d["id"] in why:
                i = why[d["id"]]
                d["incomplete"] = {"reason": i.reason, "taught_on": i.taught_on,
                                   "accepted": i.accepted, "resumable": i.resumable}
        print(json.dumps(out, indent=1))
        return 0
    _snapshot_table(snaps, actives, scores)
    if demos:
        print()
        _demonstration_table(demos, scores, info.active)
    if left:
        _incomplete_lines(info.name, left)
    return 0


def _incomplete_lines(name: str, left) -> None:
    """What happened to each incomplete demonstration, and what the person can do."""
    print()
    print("incomplete: taught but not in the model; nothing is lost, every iteration is kept:")
    for i in left:
        print(f"  demo {i.id}: {i.n_iterations} iterations, {i.reason}")
    ids = [i for i in left if i.n_iterations and not i.resumable]
    if ids:
        n, last = printable(name), ids[-1]
        flag = "" if last.accepted else " --interrupted (its last tau_D was never tracked)"
        print(
            f"add one to the current model: incremp skills accept {n} --demo {last.id}{flag}; "
            f"or mark it discarded (kept, never added): incremp skills discard {n} --demo "
            f"{last.id}"
        )


def _snapshot_table(snaps, actives, scores) -> None:
    rows = [("SNAPSHOT", "KIND", "CHANGE", "PARENT", "HOLDS", "SCORE", "CREATED", "NOTE")]
    for s in snaps:
        change = {
            "prior": "" if s.parent_id is None else f"new model (replaces {s.parent_id})",
            "update": f"+demo {s.demonstration_id}",
            "undo": f"-demo {s.demonstration_id}",
            "restore": f"=snapshot {s.target_id}",
            "merge": f"+demo {s.demonstration_id} (taught on {s.base_id})",
        }[s.kind]
        its = scores.get(s.demonstration_id) if s.kind in ("update", "merge") else None
        mark = " *" if s is snaps[-1] else ""
        rows.append(
            (
                f"{s.id}{mark}",
                s.kind,
                change,
                "-" if s.parent_id is None else str(s.parent_id),
                _fmt_active(tuple(actives[s.id])),
                _score_text(its[-1].score) if its else "-",
                printable(s.created[:19]),
                printable(s.note),
            )
        )
    _table(rows)
    print("(* = current model; SCORE: the task's score of the demonstration's last run)")


def _demonstration_table(demos, scores, active: tuple[int, ...]) -> None:
    rows = [("DEMO", "STATE", "ITERATIONS", "SCORE PER ITERATION (tracked runs)")]
    for d in demos:
        its = scores.get(d.id, [])
        per = " -> ".join(_score_text(it.score) for it in its) or "-"
        kept = sum(it.projection is not None for it in its)
        if kept:
            per += f" [{kept} kept inside the joint limits]"
        rows.append((str(d.id), _demo_state(d, active), str(len(its)), printable(per)))
    _table(rows)


def _undo(args: argparse.Namespace) -> int:
    with _open(args, write=True) as store:
        snap = store.undo(args.name, args.demo, note=args.note)
        active = store.active(args.name)
    print(
        f"skill {args.name!r}: removed demonstration {snap.demonstration_id} -> snapshot {snap.id} "
        f"(holds {_fmt_active(tuple(active))}; undo it with: incremp skills restore "
        f"{args.name} {snap.parent_id})"
    )
    return 0


def _accept(args: argparse.Namespace) -> int:
    with _open(args, write=True) as store:
        why = {i.id: i for i in store.incomplete(args.name)}.get(args.demo)
        snap = store.accept(args.name, args.demo, note=args.note, interrupted=args.interrupted)
        active = store.active(args.name)
    how = (
        f"merged onto snapshot {snap.parent_id} (taught on snapshot {snap.base_id})"
        if snap.kind == "merge" else f"on snapshot {snap.parent_id}"
    )
    state = "" if why is None else f"; it was {why.reason}"
    print(
        f"skill {printable(args.name)!r}: added demonstration {args.demo} -> snapshot {snap.id}, "
        f"{how} (holds {_fmt_active(tuple(active))}{state}; undo it with: incremp skills undo "
        f"{printable(args.name)} --demo {args.demo})"
    )
    if why is not None and not why.accepted:
        print(
            f"warning: demonstration {args.demo} was interrupted: the tau_D added is the "
            f"refinement of iteration {why.n_iterations - 1}, which the robot never tracked "
            f"(run it once: incremp skills eval {printable(args.name)} --context ...)",
            file=sys.stderr,
        )
    return 0


def _discard(args: argparse.Namespace) -> int:
    with _open(args, write=True) as store:
        demo = store.demonstration(args.demo)
        if demo.skill != args.name:
            raise StoreError(
                f"demonstration {args.demo} belongs to skill {demo.skill!r}, not {args.name!r}"
            )
        store.discard_demonstration(args.demo)
    print(
        f"skill {printable(args.name)!r}: demonstration {args.demo} marked discarded (its "
        f"{demo.n_iterations} iterations are kept; it is never added, resumed or exported)"
    )
    return 0


def _restore(args: argparse.Namespace) -> int:
    with _open(args, write=True) as store:
        snap = store.restore(args.name, args.snapshot, note=args.note)
        active = store.active(args.name)
    print(
        f"skill {args.name!r}: restored snapshot {snap.target_id} -> snapshot {snap.id} "
        f"(holds {_fmt_active(tuple(active))})"
    )
    return 0


def _export(args: argparse.Namespace) -> int:
    with _open(args, write=False) as store:
        path = export(
            store,
            args.name,
            args.format,
            args.out,
            force=args.force,
            show_progress=_show_progress(args),
        )
    print(path)
    return 0


def _import(args: argparse.Namespace) -> int:
    path = args.store if args.store is not None else default_store_path()
    # a non-npz, damaged or oversized file: before opening the store
    if check_import_file(args.file) == "model":
        return _import_model(args, path)
    if args.scenario is not None or args.robot is not None:
        raise StoreError(
            f"{args.file} is a skill export: it carries its own scenario and robot; leave "
            "--scenario and --robot out (they are for a model file from model.save)"
        )
    with open_store(path, create=True) as store:
        name = import_npz(store, args.file, name=args.name, show_progress=_show_progress(args))
        info = store.skill(name)
    print(
        f"imported skill {name!r} into {store.path}: {info.n_demonstrations} demonstrations, "
        f"head snapshot {info.head_id}"
    )
    return 0


#: The ``incremp teach`` robot that teaches a scenario in the console.
_CONSOLES = {"particle": "particle", "ladder": "arm"}


def _import_model(args: argparse.Namespace, path) -> int:
    if args.name is None:
        raise StoreError(
            f"{args.file} is a model file (model.save): it has no skill name; pass --name NAME "
            "(a new skill, with --scenario; or an existing one to give a new version)"
        )
    model = read_model(args.file)  # damaged, bombs, inconsistent: before the store is opened
    if args.scenario is not None:
        check_fits(model, args.scenario, args.file)
    with open_store(path, create=True) as store:
        done = import_model(
            store, args.file, name=args.name, scenario=args.scenario, robot=args.robot
        )
        info = store.skill(done.name)
        where = store.path
    what = f"{args.file.name} ({done.model_class}, {done.n_samples:g} samples)"
    if done.new_skill:
        print(
            f"imported {what} as skill {printable(done.name)!r} (scenario "
            f"{done.scene or '-'}, robot {printable(info.robot)}) into {where}: snapshot "
            f"{done.snapshot.id}"
        )
    else:
        print(
            f"imported {what} as a new version of skill {printable(done.name)!r}: snapshot "
            f"{done.snapshot.id} replaces snapshot {done.replaced} (bring it back with: "
            f"incremp skills restore {printable(done.name)} {done.replaced})"
        )
    console = _CONSOLES.get(done.scene)
    if console is not None and info.robot == console:
        store_arg = "" if args.store is None else f" --store {printable(str(where))}"
        print(f"teach on with: incremp teach {console} --skill {printable(done.name)}{store_arg}")
    return 0
