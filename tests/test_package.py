"""Packaging contracts: a light `import incremp`, dependencies pointing inward only."""

import ast
import subprocess
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "incremp"

HEAVY = (
    "mujoco",
    "matplotlib",
    "starlette",
    "uvicorn",
    "websockets",
    "pyarrow",
    "playwright",
    "sqlite3",
    "franky",
    "ray",
)


def test_import_incremp_is_light():
    code = (
        "import sys, incremp, incremp.teaching, incremp.robots.particle, "
        "incremp.teachers.keyboard; "
        f"bad = [m for m in {HEAVY!r} if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_public_names():
    import incremp

    for name in (
        "NormalizedGaussianBasis",
        "ProMP",
        "ContextualProMP",
        "RunningGaussian",
        "Gaussian",
        "TrajectoryDistribution",
    ):
        assert name in incremp.__all__ and hasattr(incremp, name)


THIRD_PARTY_CORE = {"numpy", "scipy", "threadpoolctl"}  # threadpoolctl: core/threads.py


def test_the_core_imports_only_numpy_scipy_and_the_standard_library():
    for path in (SRC / "core").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            for mod in names:
                top = mod.split(".")[0]
                assert top in THIRD_PARTY_CORE | {"incremp"} or top in sys.stdlib_module_names, (
                    f"{path}: the core imports {mod}"
                )
                if top == "incremp":
                    assert mod.split(".")[1] in ("core", "errors"), f"{path}: imports {mod}"


# -- the import graph ----------------------------------------------------------------------
#
# Built from the source with ``ast``: every ``import`` and ``from ... import`` anywhere in a
# module (inside functions, classes and ``if TYPE_CHECKING:`` blocks too), relative ones resolved.
# ``from incremp.a import b`` is an edge to the module ``incremp.a.b`` if that is a module, else to
# ``incremp.a``. No whitelist: the graph must be acyclic and every edge between rooms must point
# inward (to a lower layer).

#: room -> layer; an import from one room into another must go to a strictly lower layer.
#: ``robots < tasks < teachers``: a task may build its robot, a teacher knows its task, a task
#: never knows who teaches it.
LAYERS = {
    "errors": 0,
    "core": 1,
    "progress": 1,
    "incremp": 2,  # the package itself (re-exports core)
    "teaching": 2,
    "robots": 3,
    "tasks": 4,
    "teachers": 5,
    "suite": 6,
    "store": 7,
    "plots": 7,
    "web": 8,
    "experiments": 8,
    "cli_reproduce": 9,
    "cli_suite": 9,
    "cli_skills": 9,
    "cli": 10,
}


def _module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


MODULES = {_module_name(p): p for p in SRC.rglob("*.py")}


def _room(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def _resolve(module: str, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    is_package = MODULES[module].name == "__init__.py"
    base = module.split(".")[: len(module.split(".")) - node.level + (1 if is_package else 0)]
    return ".".join(base + ([node.module] if node.module else []))


def _targets(module: str) -> set[str]:
    """The incremp modules ``module`` imports anywhere in its source."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(MODULES[module].read_text())):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(module, node)
            names = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base
                     for a in node.names]
        for name in names:
            while name and name not in MODULES:  # "incremp.x.y" of a name in incremp.x
                name = name.rpartition(".")[0]
            if name.startswith("incremp") and name != module:
                out.add(name)
    return out


GRAPH = {m: _targets(m) for m in MODULES}


def test_the_import_graph_is_read_from_every_module():
    assert len(MODULES) > 60 and set(GRAPH) == set(MODULES)
    # imports inside functions count: biorob() imports MujocoRobot, _arm_scene() the arm scene
    assert "incremp.robots.mujoco" in GRAPH["incremp.robots.biorob"]
    assert "incremp.web.arm" in GRAPH["incremp.web.scenes"]
    # "from incremp import suite" is an edge to the module incremp.suite, not to the package
    assert "incremp.suite" in GRAPH["incremp.experiments.particle"]


def _cycle() -> list[str] | None:
    """One import cycle of :data:`GRAPH`, or ``None`` (iterative depth-first search)."""
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    for root in sorted(GRAPH):
        if state.get(root):
            continue
        path, stack = [root], [iter(sorted(GRAPH[root]))]
        state[root] = 1
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                stack.pop()
            elif state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            elif not state.get(nxt):
                state[nxt] = 1
                path.append(nxt)
                stack.append(iter(sorted(GRAPH[nxt])))
    return None


def test_no_import_cycle_anywhere():
    cycle = _cycle()
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_cycle_finder_finds_a_cycle():
    saved = dict(GRAPH)
    try:
        GRAPH["incremp.core.basis"] = GRAPH["incremp.core.basis"] | {"incremp.web.arm"}
        assert _cycle() is not None
    finally:
        GRAPH.clear()
        GRAPH.update(saved)


def test_every_room_has_a_layer():
    assert {_room(m) for m in MODULES} <= set(LAYERS), set(map(_room, MODULES)) - set(LAYERS)


def test_imports_between_rooms_point_inward():
    outward = [
        f"{a} -> {b}"
        for a, targets in GRAPH.items()
        for b in targets
        if _room(a) != _room(b) and not LAYERS[_room(b)] < LAYERS[_room(a)]
    ]
    assert not outward, "imports that do not point inward:\n" + "\n".join(sorted(outward))


def test_tasks_never_import_teachers():
    bad = [f"{a} -> {b}" for a, t in GRAPH.items() for b in t
           if _room(a) == "tasks" and _room(b) == "teachers"]
    assert not bad, bad


def _any_typed_models_and_tasks():
    """``module:line name`` of every argument or annotated field named like a model or a task
    typed ``Any`` in teaching, web and store (issue 12: they use ContextualModel and Task)."""
    def named(name: str) -> bool:
        return name in ("model", "task") or name.endswith(("_model", "_task"))

    def is_any(annotation) -> bool:
        return annotation is not None and "Any" in ast.unparse(annotation).split("|")[0].strip()

    for module, path in MODULES.items():
        if _room(module) not in ("teaching", "web", "store"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                args = node.args.posonlyargs + node.args.args + node.args.kwonlyargs
                for a in args:
                    if named(a.arg) and is_any(a.annotation):
                        yield f"{module}:{a.lineno} {a.arg}"
            elif isinstance(node, ast.AnnAssign):
                target = ast.unparse(node.target).rpartition(".")[2]
                if named(target) and is_any(node.annotation):
                    yield f"{module}:{node.lineno} {target}"


def test_models_and_tasks_are_never_typed_any_in_teaching_web_and_store():
    bad = list(_any_typed_models_and_tasks())
    assert not bad, f"typed Any (use ContextualModel / Task): {bad}"


def _model_updates(rooms: tuple[str, ...]):
    updates = ("fit", "partial_fit", "partial_fit_weights", "remove", "remove_weights")
    for module, path in MODULES.items():
        if _room(module) in rooms:
            for node in ast.walk(ast.parse(path.read_text())):
                if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                        and node.func.attr in updates):
                    yield f"{module}:{node.lineno} {ast.unparse(node.func)}"


def test_only_the_teaching_session_updates_a_model_for_teaching():
    """Issue 12: Algorithm 1 lives in TeachingSession; the console and the experiments drive it
    (the store's history replays and merges are not teaching and live in store/)."""
    bad = [u for u in _model_updates(("web", "experiments", "teachers", "tasks", "robots"))
           if not u.endswith("hub.remove")]  # the websocket hub removes a client, not a sample
    assert not bad, bad
    teaching = list(_model_updates(("teaching",)))
    assert [u.split(":")[0] for u in teaching] == ["incremp.teaching.session"], teaching


def test_no_model_math_outside_the_core():
    """Issue 12: p(tau) was computed from ``mean_[:nw]`` in the console and an experiment; the
    joint moments ``mean_`` / ``cov_`` (which a mixture does not have) are read only in the core
    (``trajectory_prior``, ``predict``, ``predict_weights``)."""
    bad = []
    for module, path in MODULES.items():
        if _room(module) == "core":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute) and node.attr in ("mean_", "cov_"):
                bad.append(f"{module}:{node.lineno} {ast.unparse(node)}")
    assert not bad, bad


def _exception_classes():
    """(module, class) of every exception class defined in the source (by its bases' names)."""
    import incremp.errors as errors

    known = {n for n in dir(errors) if isinstance(getattr(errors, n), type)}
    for module, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef):
                bases = {b.id if isinstance(b, ast.Name) else getattr(b, "attr", "") for b in
                         node.bases}
                if bases & (known | {"Exception", "ValueError", "KeyError", "RuntimeError"}):
                    yield module, node.name


def test_every_error_class_lives_in_incremp_errors():
    import incremp.errors as errors

    outside = [
        f"{module}.{name}"
        for module, name in _exception_classes()
        if module != "incremp.errors"
        and not name.startswith("_")  # private control flow inside one module
        and getattr(errors, name, None) is None
    ]
    assert not outside, f"error classes outside incremp.errors: {outside}"
    assert errors.ProtocolError.__module__ == "incremp.errors"
    assert errors.SingularContextError.__module__ == "incremp.errors"
