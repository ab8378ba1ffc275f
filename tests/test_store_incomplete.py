"""Incomplete demonstrations: taught, never added to the model, never lost.

A ``skills undo`` in another terminal while the console teaches makes the person's accept be
refused (the skill changed under it). The demonstration and its iterations stay in the store;
the console says so and names the command that adds it; ``skills history`` lists why each
incomplete demonstration is incomplete; ``skills accept`` adds it as ``--merge`` would have, and
``skills discard`` marks it discarded instead.
"""

from __future__ import annotations

import numpy as np
import pytest

from incremp.cli import main
from incremp.errors import StoreError
from incremp.store import StoreRecorder, models, open_store
from incremp.web.app import create_app
from incremp.web.server import ServerThread
from store_helpers import BACKENDS, store_location, teach_into
from test_web import Client, make_manager, teach_one_push

pytestmark = pytest.mark.timeout(120)


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_an_accept_refused_after_a_concurrent_undo_is_kept_listed_and_can_be_added(
    capsys, tmp_path
):
    store = tmp_path / "skills.db"
    manager = make_manager(store)
    with ServerThread(create_app(manager)) as srv:
        client = Client(srv)
        teach_one_push(client)
        client.send({"type": "accept"})
        client.until(lambda m: m["type"] == "update")
        client.until_status(waiting_for="context")
        context = [-1.0, 1.5]
        teach_one_push(client, context)  # the person teaches a second context ...
        assert main(["skills", "undo", "particle", "--store", str(store)]) == 0  # ... meanwhile
        capsys.readouterr()
        client.send({"type": "accept"})
        message = client.error()["message"]
        client.until_status(waiting_for="context")
        pending = manager.recorder.pending  # the refused update, as the session computed it
        client.close()
    with open_store(store, read_only=True) as s:
        demo = s.demonstrations("particle")[-1]
        n_iterations = demo.n_iterations
        assert demo.state == "incomplete" and n_iterations == 2  # a replay, then the accepted run
        undo_head = s.skill("particle").head_id
        head_state = s.state(undo_head)
        cls = s.skill("particle").model_class
    assert "changed while it was being taught" in message
    assert f"demonstration {demo.id} and its 2 iterations are kept in the store" in message
    assert f"'incremp skills accept particle --demo {demo.id}'" in message

    code, out, _ = run(capsys, "skills", "history", "particle", "--store", str(store))
    assert code == 0
    assert (f"demo {demo.id}: 2 iterations, accepted at the console but not recorded: the skill "
            f"changed since (snapshot 2 -> {undo_head})") in out
    assert f"incremp skills accept particle --demo {demo.id}" in out
    code, out, _ = run(capsys, "skills", "list", "--store", str(store))
    assert "(INCOMPLETE: taught but not in the model, kept with every iteration: particle 1;" in out

    code, out, err = run(capsys, "skills", "accept", "particle", "--demo", str(demo.id),
                         "--store", str(store))
    assert code == 0, err
    assert f"merged onto snapshot {undo_head} (taught on snapshot 2)" in out
    with open_store(store, read_only=True) as s:
        # bit for bit what the console's --merge would have committed (w_M recomputed from the
        # stored tau_D is the session's own)
        demo_id, w, _ = pending
        assert demo_id == demo.id
        expected = models.state_of(models.merged(cls, *head_state, w, np.array(context)))
        assert models.state_difference(s.state(s.skill("particle").head_id), expected) == 0.0
        assert s.head("particle").kind == "merge" and s.verify("particle") == 0.0
        assert s.skill("particle").active == (demo.id,) and s.incomplete("particle") == []
        assert len(s.iterations(demo.id)) == n_iterations  # nothing of it was lost
    code, out, _ = run(capsys, "skills", "history", "particle", "--store", str(store))
    assert "incomplete:" not in out
    code, _, err = run(capsys, "skills", "accept", "particle", "--demo", str(demo.id),
                       "--store", str(store))
    assert code == 2 and "was committed already; incomplete ones: none" in err


def _refused_accept(client, store, capsys, context) -> dict:
    """Teach ``context``, undo in 'another terminal' meanwhile, accept: the refusal's offer."""
    teach_one_push(client, context)
    assert main(["skills", "undo", "particle", "--store", str(store)]) == 0
    capsys.readouterr()
    client.send({"type": "accept"})
    assert "changed while it was being taught" in client.error()["message"]
    offer = client.until(lambda m: m["type"] == "merge_offer")
    client.until_status(waiting_for="context")
    return offer


def test_the_console_offers_to_merge_a_refused_accept_or_keep_it_aside(capsys, tmp_path):
    """Merge does what 'skills accept NAME --demo ID' does; Keep aside leaves it incomplete."""
    store = tmp_path / "skills.db"
    manager = make_manager(store)
    with ServerThread(create_app(manager)) as srv:
        client = Client(srv)
        teach_one_push(client)
        client.send({"type": "accept"})
        client.until(lambda m: m["type"] == "update")
        client.until_status(waiting_for="context")
        context = [-1.0, 1.5]
        offer = _refused_accept(client, store, capsys, context)
        demo_id, w, _ = manager.recorder.pending
        with open_store(store, read_only=True) as s:
            head = s.head("particle")
            expected = models.state_of(models.merged(
                s.skill("particle").model_class, *s.state(head.id), w, np.array(context)))
        assert offer["demonstration"] == demo_id and offer["head"] == head.id
        assert offer["command"] == f"incremp skills accept particle --demo {demo_id}"
        assert offer["taught_on"] == 2 and offer["iterations"] == 2
        client.send({"type": "merge"})
        merged = client.until(lambda m: m["type"] == "merged")
        status = client.until_status(waiting_for="context")
        assert (merged["demonstration"], merged["kind"], merged["parent"]) == (
            demo_id, "merge", head.id)
        assert merged["n_samples"] == 1.0 == status["n_samples"]
        assert status["head"] == merged["snapshot"] == merged["head"]
        with open_store(store, read_only=True) as s:
            snap = s.head("particle")
            assert (snap.id, snap.kind, snap.base_id) == (merged["snapshot"], "merge", 2)
            # bit for bit what the console's --merge (and skills accept) would have committed
            assert models.state_difference(s.state(snap.id), expected) == 0.0
            assert s.verify("particle") == 0.0 and s.incomplete("particle") == []
            assert s.skill("particle").active == (demo_id,)
        assert manager.recorder.pending is None and manager.recorder.head_id == snap.id
        assert manager.model.n_samples_ == 1
        client.send({"type": "merge"})
        assert "nothing to merge: no refused accept waits" in client.error()["message"]
        _keep_aside(srv, client, manager, store, capsys)  # once more: keep it aside
        client.close()


def _keep_aside(srv, client, manager, store, capsys) -> None:
    offer = _refused_accept(client, store, capsys, [2.0, -2.5])
    with open_store(store, read_only=True) as s:
        head = s.head("particle")
    viewer = Client(srv)  # a browser that connects now sees the offer too
    assert viewer.welcome["state"]["latest"]["merge_offer"] == offer
    viewer.close()
    client.send({"type": "keep"})
    kept = client.until(lambda m: m["type"] == "kept")
    assert (kept["demonstration"], kept["command"]) == (offer["demonstration"], offer["command"])
    client.until_status(waiting_for="context")
    assert "merge_offer" not in manager.state()["latest"]
    client.send({"type": "keep"})
    assert "nothing to keep" in client.error()["message"]
    with open_store(store, read_only=True) as s:
        assert s.head("particle") == head  # nothing committed
        assert [i.id for i in s.incomplete("particle")] == [offer["demonstration"]]


def test_merge_pending_after_a_reload_merges_instead_of_overwriting_the_undo(tmp_path):
    """A console reloads the model (``head_id`` = the new head) before the person merges."""
    from store_helpers import particle_session

    store = tmp_path / "skills.db"
    teach_into(store, n_contexts=2)
    with open_store(store) as s:
        session = particle_session(1)
        session.model = s.model("reach")
        recorder = StoreRecorder.attach(session, s, "reach")
        undo = recorder.on_context_start

        def on_context_start(c, tau):
            undo(c, tau)
            s.undo("reach")  # another terminal, while the context is taught

        recorder.on_context_start = on_context_start
        with pytest.raises(StoreError, match="changed while it was being taught"):
            session.teach(np.array([2.0, -1.0]))
        head = s.head("reach")
        recorder.head_id = head.id  # what the console's reload does
        demo, w, _ = recorder.pending
        expected = models.state_of(models.merged(
            s.skill("reach").model_class, *s.state(head.id), w, np.array([2.0, -1.0])))
        snap, model = recorder.merge_pending()
        assert (snap.kind, snap.parent_id) == ("merge", head.id)
        assert models.state_difference(s.state(snap.id), expected) == 0.0
        assert s.skill("reach").active == (1, demo) and s.verify("reach") <= 1e-12


class _Interrupt(Exception):
    pass


def _interrupted(store, name: str, context) -> int:
    """Teach ``context`` into ``name`` and stop right after its first iteration was stored."""
    from store_helpers import particle_session

    with open_store(store) as s:
        session = particle_session(3, tolerance=1e-3)  # not satisfied: a replay follows
        session.model = s.model(name)
        recorder = StoreRecorder.attach(session, s, name)
        write = recorder.on_iteration

        def on_iteration(c, it):
            write(c, it)
            raise _Interrupt

        recorder.on_iteration = on_iteration
        with pytest.raises(_Interrupt):
            session.teach(np.asarray(context, dtype=float))
        return s.demonstrations(name)[-1].id


def test_interrupted_demonstrations_say_whether_the_console_resumes_them(capsys, tmp_path):
    store = tmp_path / "skills.db"
    teach_into(store, n_contexts=2)
    demo = _interrupted(store, "reach", [2.0, -3.0])
    with open_store(store, read_only=True) as s:
        (left,) = s.incomplete("reach")
    assert left.id == demo and left.resumable and not left.accepted
    assert left.reason == "interrupted; the console resumes it at its next start"
    assert main(["skills", "undo", "reach", "--store", str(store)]) == 0
    code, out, _ = run(capsys, "skills", "history", "reach", "--store", str(store))
    assert (f"demo {demo}: 1 iterations, interrupted; the skill changed since (snapshot 3 -> 4): "
            "the console will not resume it") in out
    assert f"incremp skills discard reach --demo {demo}" in out
    code, out, _ = run(capsys, "skills", "discard", "reach", "--demo", str(demo), "--store",
                       str(store))
    assert code == 0 and "its 1 iterations are kept" in out
    with open_store(store) as s:
        assert s.demonstration(demo).state == "discarded" and s.incomplete("reach") == []
        assert len(s.iterations(demo)) == 1
        with pytest.raises(StoreError, match="was discarded"):
            s.accept("reach", demo)
    code, out, _ = run(capsys, "skills", "history", "reach", "--store", str(store))
    assert "incomplete:" not in out and "discarded" in out


def test_accepting_an_interrupted_demonstration_warns_and_needs_the_flag(capsys, tmp_path):
    """Its last tau_D is a refinement (eq. 1) the robot never tracked: said, and opted into."""
    store = tmp_path / "skills.db"
    teach_into(store, n_contexts=2)
    demo = _interrupted(store, "reach", [2.0, -3.0])
    assert main(["skills", "undo", "reach", "--store", str(store)]) == 0
    code, out, _ = run(capsys, "skills", "history", "reach", "--store", str(store))
    assert (f"incremp skills accept reach --demo {demo} --interrupted (its last tau_D was never "
            "tracked)") in out
    with open_store(store, read_only=True) as s:
        head = s.head("reach")
        last = s.iterations(demo)[-1]
    assert last.tau_human is not None  # the last iteration replayed: its tau_D_next never ran
    code, _, err = run(capsys, "skills", "accept", "reach", "--demo", str(demo), "--store",
                       str(store))
    assert code == 2
    assert f"demonstration {demo} of skill 'reach' was interrupted" in err
    assert "the refinement of iteration 0 (eq. 1), which the robot never tracked" in err
    assert f"'incremp skills accept reach --demo {demo} --interrupted'" in err
    assert f"'incremp skills discard reach --demo {demo}'" in err
    with open_store(store, read_only=True) as s:
        assert s.head("reach") == head and [i.id for i in s.incomplete("reach")] == [demo]
    code, out, err = run(capsys, "skills", "accept", "reach", "--demo", str(demo), "--store",
                         str(store), "--interrupted")
    assert code == 0, err
    assert f"added demonstration {demo}" in out
    assert (f"warning: demonstration {demo} was interrupted: the tau_D added is the refinement "
            "of iteration 0, which the robot never tracked") in err
    with open_store(store, read_only=True) as s:
        assert s.head("reach").kind == "merge" and demo in s.skill("reach").active
        np.testing.assert_array_equal(s.demonstration(demo).tau_final,
                                      last.tau_desired_next)
        assert s.verify("reach") <= 1e-12


@pytest.mark.parametrize("backend", BACKENDS)
def test_accept_incomplete_and_start_over_on_both_backends(backend, tmp_path):
    """The same store calls on SQLite and PostgreSQL (PostgreSQL: a real server)."""
    from incremp.core.contextual import ContextualProMP

    location = store_location(backend, tmp_path)
    teach_into(location, n_contexts=2)
    demo = _interrupted(location, "reach", [2.0, -3.0])
    with open_store(location) as s:
        s.undo("reach")
        (left,) = s.incomplete("reach")
        assert (left.id, left.accepted, left.resumable) == (demo, False, False)
        model, head = s.model_and_head("reach")
        with pytest.raises(StoreError, match="never tracked"):
            s.accept("reach", demo)
        assert s.head("reach") == head  # nothing was committed
        snap = s.accept("reach", demo, interrupted=True)
        assert (snap.kind, snap.parent_id, snap.base_id) == ("merge", head.id, left.taught_on)
        assert s.skill("reach").active == (1, demo) and s.verify("reach") <= 1e-12
        assert s.incomplete("reach") == []
        new = ContextualProMP.with_prior(2, 2, n_basis=20)
        root = s.start_over("reach", new, note="a model from a script")
        assert (root.kind, root.parent_id) == ("prior", snap.id)
        assert s.skill("reach").active == () and s.verify("reach") == 0.0
        s.restore("reach", snap.id)
        assert s.skill("reach").active == (1, demo) and s.verify("reach") <= 1e-12
