"""Crash safety and concurrency of the store, with real processes.

- a particle teaching run in a subprocess is killed with SIGKILL in the middle of an iteration:
  every iteration it reported committed is in the store, and the head model is the last
  committed update, equal to its rebuild from the history;
- the same with SIGKILLs at random moments of a fast-writing run (often inside a transaction);
- a reader process reads the store while a writer process appends: no error, no torn row.

Each runs against both backends (an SQLite file; a real PostgreSQL server, ``store_helpers``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from incremp.store import models, open_store
from store_helpers import BACKENDS, store_location

TIMEOUT = 120.0

TEACHER_CHILD = textwrap.dedent(
    """
    import hashlib, sys, time
    import numpy as np
    from incremp.experiments.particle import draw_contexts, make_model
    from incremp.robots.particle import Particle
    from incremp.store import StoreRecorder, models, open_store
    from incremp.teachers.keyboard import KeyboardTeacher, KeyboardTeacherParams
    from incremp.teaching.session import TeachingSession

    path, mode, n_contexts = sys.argv[1], sys.argv[2], int(sys.argv[3])

    def state_digest(state):
        header, arrays = state
        h = hashlib.sha256(models.dumps(header).encode())
        for k in sorted(arrays):
            h.update(k.encode()); h.update(np.ascontiguousarray(arrays[k]).tobytes())
        return h.hexdigest()

    class Recorder(StoreRecorder):
        def on_iteration(self, context, iteration):
            super().on_iteration(context, iteration)
            print(f"ITERATION {self.demonstration_id} {iteration.index}", flush=True)

        def on_update(self, context, weights, model):
            super().on_update(context, weights, model)
            print(f"UPDATE {self.head_id} {state_digest(models.state_of(model))}", flush=True)

    class SlowParticle(Particle):
        # In "hang" mode, stop in the middle of the second iteration of the third context
        # that gets one, and wait to be killed.
        contexts_with_second = 0

        def track(self, tau_desired):
            out = super().track(tau_desired)
            if mode == "hang" and recorder.demonstration_id is not None:
                done = store.conn.execute(
                    "SELECT count(*) FROM iterations WHERE demonstration_id = ?",
                    (recorder.demonstration_id,)).fetchone()[0]
                if done == 1:
                    SlowParticle.contexts_with_second += 1
                    if SlowParticle.contexts_with_second == 3:
                        print(f"HANG {recorder.demonstration_id}", flush=True)
                        time.sleep(600)
            return out

    robot = SlowParticle()
    model = make_model(robot)
    teacher = KeyboardTeacher(np.random.default_rng([0, 1]), KeyboardTeacherParams(tolerance=0.15))
    session = TeachingSession(model, robot, teacher, n_steps=robot.n_steps, max_iterations=4)
    store = open_store(path)
    recorder = Recorder.attach(session, store, "reach")
    print("READY", flush=True)
    for c in draw_contexts(np.random.default_rng(0), n_contexts):
        session.teach(c)
    print("DONE", flush=True)
    if mode == "fast":  # never exit on its own: the test decides when it dies
        sys.stdin.read()
    """
)


@pytest.fixture(params=BACKENDS)
def location(request, tmp_path):
    """A new store location, once per backend (an SQLite file; a PostgreSQL database)."""
    return store_location(request.param, tmp_path)


def _spawn(script: str, *args: str) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    return subprocess.Popen(
        [sys.executable, "-c", script, *args],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def _check_store_after_crash(path: Path, iterations: list[tuple[int, int]], updates: list):
    """Every reported iteration is there; the head is the last reported update (or later)."""
    with open_store(path) as store:  # a writer open: recovers the WAL left by the killed process
        assert store.integrity() == "ok"
        info = store.skill("reach")
        stored = {
            (d.id, it.index) for d in store.demonstrations("reach") for it in store.iterations(d.id)
        }
        assert set(iterations) <= stored, "a committed iteration is missing"
        # no torn demonstration: every one with weights has its snapshot and is in the model
        complete = [d.id for d in store.demonstrations("reach", complete_only=True)]
        assert list(info.active) == complete
        assert info.n_incomplete <= 1
        # the head equals the rebuild from prior + committed weights, bit for bit
        assert store.verify("reach") == 0.0
        if updates:
            head_id, _ = updates[-1]
            assert info.head_id >= head_id
        return store.state(info.head_id), info


def _digest(state) -> str:
    import hashlib

    header, arrays = state
    h = hashlib.sha256(models.dumps(header).encode())
    for k in sorted(arrays):
        h.update(k.encode())
        h.update(np.ascontiguousarray(arrays[k]).tobytes())
    return h.hexdigest()


def _read_reports(proc: subprocess.Popen, until: str, deadline: float):
    iterations, updates, lines = [], [], []
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line.strip())
        kind, *rest = line.split()
        if kind == "ITERATION":
            iterations.append((int(rest[0]), int(rest[1])))
        elif kind == "UPDATE":
            updates.append((int(rest[0]), rest[1]))
        if kind == until:
            return iterations, updates, lines
    raise AssertionError(
        f"the child never printed {until}: {lines[-5:]} {proc.stderr.read()[-2000:]}"
    )


@pytest.mark.timeout(TIMEOUT)
def test_sigkill_in_the_middle_of_an_iteration(location):
    path = location
    proc = _spawn(TEACHER_CHILD, str(path), "hang", "9")
    try:
        iterations, updates, _ = _read_reports(proc, "HANG", time.monotonic() + TIMEOUT / 2)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    if isinstance(path, Path):  # SQLite: the killed writer left its WAL behind
        assert path.with_name("skills.db-wal").exists()
    assert len(updates) >= 2 and len(iterations) >= 4
    hung_demo = iterations[-1][0]
    head_state, info = _check_store_after_crash(path, iterations, updates)
    # the head is exactly the model after the last reported update (no later one happened)
    assert info.head_id == updates[-1][0]
    assert _digest(head_state) == updates[-1][1]
    with open_store(path, read_only=True) as store:
        demo = store.demonstration(hung_demo)
        assert not demo.complete  # killed mid-teaching: kept, marked incomplete, not in the model
        assert demo.n_iterations == 1
        assert hung_demo not in info.active
        assert info.n_incomplete == 1


@pytest.mark.timeout(TIMEOUT)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sigkill_at_random_moments(location, seed):
    """Kill a fast-writing run right after its k-th report (it is usually inside a write).

    The child never exits on its own (it waits on stdin after its last context), so the kill
    always lands in a running writer; k is drawn from the seed.
    """
    n_reports = int(np.random.default_rng(seed).integers(3, 80))
    path = location
    proc = _spawn(TEACHER_CHILD, str(path), "fast", "2000")
    lines: list[str] = []
    try:
        deadline = time.monotonic() + TIMEOUT / 2
        reports = 0
        while reports < n_reports and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            reports += line.startswith(("ITERATION", "UPDATE"))
        assert reports == n_reports, f"the child stopped early: {lines[-3:]} {proc.stderr.read()}"
        proc.send_signal(signal.SIGKILL)
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    iterations, updates = [], []
    for line in [*lines, *out.splitlines()]:
        kind, *rest = line.split()
        if kind == "ITERATION":
            iterations.append((int(rest[0]), int(rest[1])))
        elif kind == "UPDATE":
            updates.append((int(rest[0]), rest[1]))
    assert iterations, "killed before anything was committed; the test proves nothing"
    head_state, info = _check_store_after_crash(path, iterations, updates)
    if updates and info.head_id == updates[-1][0]:
        assert _digest(head_state) == updates[-1][1]


WRITER_CHILD = textwrap.dedent(
    """
    import sys
    import numpy as np
    from incremp.core.contextual import ContextualProMP
    from incremp.store import open_store
    from incremp.teaching.protocols import CommandProfile, Execution, Trajectory
    from incremp.teaching.refinement import Iteration

    path, n_demos, per_demo, go_file = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
    T, D = 200, 2

    def arr(seed, shape):  # every stored array is a function of (demo, iteration, field)
        return np.random.default_rng(seed).normal(size=shape)

    model = ContextualProMP.with_prior(D, 2, n_basis=8)
    store = open_store(path)
    head = store.create_skill("stream", model, robot="synthetic").head_id
    print("READY", flush=True)
    import os, time
    while not os.path.exists(go_file):  # start appending once the reader reads
        time.sleep(0.01)
    for d in range(n_demos):
        c = arr([d, 99], 2)
        demo = store.begin_demonstration("stream", c, arr([d, 98], (T, D)), dt=0.01)
        for k in range(per_demo):
            s = [d, k]
            tracked = Execution(Trajectory(arr(s + [1], (T, D)), 0.01),
                                CommandProfile(arr(s + [2], (T, 1)), 0.01, "force"))
            replayed = Execution(Trajectory(arr(s + [3], (T, D)), 0.01), tracked.commands,
                                 arr(s + [4], (T, 1)))
            it = Iteration(k, Trajectory(arr(s + [0], (T, D)), 0.01), tracked, replayed, True,
                           Trajectory(arr(s + [5], (T, D)), 0.01))
            store.add_iteration(demo, it, alpha=1.0)
        w = arr([d, 97], model.n_weights)
        model.partial_fit_weights(w, c)
        head = store.commit_update(demo, w, model, expected_head=head).id
    print("DONE", flush=True)
    """
)

READER_CHILD = textwrap.dedent(
    """
    import json, sys, time
    import numpy as np
    from incremp.store import open_store
    from incremp.errors import StoreError

    path, stop_file, go_file = sys.argv[1], sys.argv[2], sys.argv[3]
    T, D = 200, 2
    def arr(seed, shape):
        return np.random.default_rng(seed).normal(size=shape)

    while True:  # wait for the writer to create the skill
        try:
            store = open_store(path, read_only=True)
            if store.has_skill("stream"):
                break
            store.close()
        except StoreError:
            pass
        time.sleep(0.01)
    counts, checked, last_id, reads, models_loaded = [], 0, 0, 0, 0
    demo_index = {}
    import os
    open(go_file, "w").close()
    while True:
        stop = os.path.exists(stop_file)
        with store.read_transaction() as conn:  # one consistent view per pass
            demos = store.demonstrations("stream")
            for i, d in enumerate(demos):
                demo_index[d.id] = i
                assert np.array_equal(d.context, arr([i, 99], 2))
                if d.complete:
                    assert np.array_equal(d.weights, arr([i, 97], d.weights.shape))
            rows = store._iterations("i.id > ?", (last_id,))
            for it in rows:
                i = demo_index[it.demonstration_id]
                s = [i, it.index]
                for field, key in ((0, "tau_desired"), (1, "tau_robot"), (3, "tau_human"),
                                   (5, "tau_desired_next")):
                    assert np.array_equal(getattr(it, key), arr(s + [field], (T, D))), (it.id, key)
                assert np.array_equal(it.u_robot, arr(s + [2], (T, 1)))
                assert np.array_equal(it.disturbance, arr(s + [4], (T, 1)))
                checked += 1
                last_id = max(last_id, it.id)
            info = store.skill("stream")
            store.model("stream")  # the head snapshot decodes
            models_loaded += 1
            counts.append(store.count_iterations("stream"))
            assert len(info.active) == sum(d.complete for d in demos)
        reads += 1
        if stop:
            break
    assert counts == sorted(counts), "the iteration count went backwards"
    print(json.dumps({"reads": reads, "checked": checked, "counts": counts[:3] + counts[-3:],
                      "distinct_counts": len(set(counts)), "final": counts[-1],
                      "models": models_loaded}), flush=True)
    """
)


@pytest.mark.timeout(TIMEOUT)
def test_reader_process_while_writer_process_appends(location, tmp_path):
    path = location
    stop = tmp_path / "stop"
    go = tmp_path / "go"
    n_demos, per_demo = 30, 5
    writer = _spawn(WRITER_CHILD, str(path), str(n_demos), str(per_demo), str(go))
    reader = _spawn(READER_CHILD, str(path), str(stop), str(go))
    try:
        out, err = writer.communicate(timeout=TIMEOUT / 2)
        assert writer.returncode == 0, err[-3000:]
        assert out.split() == ["READY", "DONE"]
        stop.write_text("")
        rout, rerr = reader.communicate(timeout=TIMEOUT / 2)
        assert reader.returncode == 0, rerr[-3000:]
    finally:
        for p in (writer, reader):
            if p.poll() is None:
                p.kill()
                p.wait()
    summary = json.loads(rout)
    print(summary)
    assert summary["final"] == summary["checked"] == n_demos * per_demo
    # the reader really overlapped the writer: it saw several intermediate states
    assert summary["distinct_counts"] >= 3, summary
    with open_store(path, read_only=True) as store:
        assert store.verify("stream") == 0.0
        assert len(store.skill("stream").active) == n_demos
