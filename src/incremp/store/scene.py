"""Which scene a stored skill was taught in, and the names and units of its columns.

An export names every column from the scene (``height``, ``left_right``; ``yaw``, ``shoulder``,
``elbow``; ...) instead of ``c_0``, ``tau_desired_0``. The scene of a skill is, in this order:

1. ``settings["scene"]`` of the skill (what :mod:`incremp.suite` records);
2. the first scene name its name starts with (``ladder-seed0`` -> ``ladder``; the experiments'
   skills ``multimodal-*`` -> ``obstacle``);
3. its ``robot`` if that is a scene name (``particle``, ...), or the console robot that teaches
   one (``incremp teach arm`` teaches ``ladder``; skills taught before the console recorded
   ``settings["scene"]``).

The context's names and units are ``task.context_names`` / ``task.context_units`` of the
suite's task (``incremp.suite.task(scene)``; an index without a unit, the ladder's step, is
described); the taught joints and the commands are the robot's ``joints`` and ``actuators``
(``incremp.robots.biorob``, ``incremp.tasks.golf``).
A skill of an unknown scene gets generic names (``c_0``, ``q_0``, ``u_0``) and unit ``"?"``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

#: skill-name prefixes of the experiments' skills that are not a scene name.
_PREFIXES = (
    ("golf-distance", "golf-distance"),
    ("golf", "golf"),
    ("ladder", "ladder"),
    ("particle", "particle"),
    ("multimodal-one-mode", "particle"),
    ("multimodal", "obstacle"),
    ("obstacle", "obstacle"),
)


#: robots of ``incremp teach`` whose name is not the suite scene they teach.
_ROBOT_SCENES = {"arm": "ladder"}


@dataclass(frozen=True)
class SceneColumns:
    """Names and units of a scene's context, taught joints and commands.

    Attributes:
        scene: the scene's name (``"particle"``, ``"ladder"``, ...) or ``""`` if unknown.
        context: ``(name, unit)`` per context variable (the paper's ``c``).
        joints: ``(name, unit)`` per taught degree of freedom (columns of ``tau_D``, ``tau_R``).
        commands: ``(name, unit)`` per command (columns of ``u_R``), one per actuator.
        convention: the torque convention of ``u_R`` (see ``incremp.teaching.protocols``).
        commands_note: why there are as many commands as there are (e.g. a held joint).
    """

    scene: str
    context: tuple[tuple[str, str], ...]
    joints: tuple[tuple[str, str], ...]
    commands: tuple[tuple[str, str], ...]
    convention: str
    commands_note: str


_PARTICLE_CONTEXT = (("y1", "units"), ("y2", "units"))
_PARTICLE = dict(
    context=_PARTICLE_CONTEXT,
    joints=(("x", "units"), ("y", "units")),
    commands=(("force_y", "units (mass x units / s^2)"),),
    convention="force",
    commands_note="the particle's x moves at a set speed; the controller commands only the "
    "y-force, so u_R has one column for the two taught coordinates",
)


def _arm(context: tuple[tuple[str, str], ...], joints: tuple[str, ...], held: str) -> dict:
    from incremp.robots import biorob

    return dict(
        context=context,
        joints=tuple((j, "rad") for j in joints),
        commands=tuple((a, "Nm") for a in biorob.ACTUATORS),
        convention="total",
        commands_note=f"one command per actuator of the arm ({len(biorob.ACTUATORS)}); the "
        f"{held} joint is not taught and its motor only holds it at its start angle, so u_R "
        f"has one column more than tau_D",
    )


def _table() -> dict[str, dict[str, Any]]:
    from incremp.robots import biorob
    from incremp.tasks import golf

    ladder_context = (
        ("height", "step: 1 top, 2 down"),
        ("left_right", "ball: 1 left, 3 right"),
    )
    golf_context = (("distance", "m"),)
    return {
        "particle": _PARTICLE,
        "obstacle": _PARTICLE,
        "ladder": _arm(ladder_context, biorob.JOINTS, "wrist"),
        "golf": _arm(golf_context, golf.JOINTS, "yaw"),
        "golf-distance": _arm(golf_context, golf.JOINTS, "yaw"),
    }


def scene_names() -> tuple[str, ...]:
    """The scenes whose columns are known."""
    return tuple(_table())


def joints(scene: str) -> tuple[tuple[str, str], ...]:
    """``(name, unit)`` of each taught joint of ``scene`` (``()`` for an unknown scene)."""
    return tuple(_table().get(scene, {}).get("joints", ()))


def scene_of(name: str, robot: str, settings: dict[str, Any]) -> str:
    """The scene of a skill (see the module docstring), or ``""`` if it cannot be told."""
    known = scene_names()
    scene = settings.get("scene") if isinstance(settings, dict) else None
    if isinstance(scene, str) and scene:
        return scene
    for prefix, scene in _PREFIXES:
        if name == prefix or name.startswith(prefix + "-"):
            return scene
    return robot if robot in known else _ROBOT_SCENES.get(robot, "")


def _context_from_task(
    scene: str, fallback: tuple[tuple[str, str], ...]
) -> tuple[tuple[str, str], ...]:
    """``task.context_names`` / ``context_units`` of the suite's task.

    An empty unit (an index, e.g. the ladder's step) is completed from ``fallback``.
    """
    from incremp import suite

    try:
        task = suite.task(scene)
    except KeyError:  # UnknownNameError: a scene the suite does not have
        return fallback
    units = list(task.context_units) + [""] * len(task.context_names)
    out = []
    for i, name in enumerate(task.context_names):
        unit = units[i] or (fallback[i][1] if i < len(fallback) else "")
        out.append((name, unit))
    return tuple(out)


def columns(scene: str, n_context: int, n_dims: int, n_commands: int) -> SceneColumns:
    """The columns of a skill of ``scene`` whose arrays have these widths.

    If the scene is unknown or its widths differ from the arrays', generic names are used for
    the part that differs (``c_0..``, ``q_0..``, ``u_0..``, unit ``"?"``).
    """
    spec = dict(_table().get(scene, {}))
    if n_commands < 0:  # the scene's own command count
        n_commands = len(spec.get("commands", ()))
    if spec:
        spec["context"] = _context_from_task(scene, spec["context"])

    def pick(key: str, n: int, generic: str) -> tuple[tuple[str, str], ...]:
        known = spec.get(key)
        if known is not None and len(known) == n:
            return tuple(known)
        return tuple((f"{generic}_{i}", "?") for i in range(n))

    return SceneColumns(
        scene=scene if spec else "",
        context=pick("context", n_context, "c"),
        joints=pick("joints", n_dims, "q"),
        commands=pick("commands", n_commands, "u"),
        convention=str(spec.get("convention", "")),
        commands_note=str(spec.get("commands_note", "")),
    )
