"""The session manager: one teaching thread that owns the robot, the model and the skill store.

The web server's event loop never touches the model or the store. It hands the person's commands
(``run``, ``accept``, ``undo``) to :meth:`TeachingManager.submit`, their input (keys, drags) to
the :class:`~incremp.web.teacher.BrowserTeacher`, and receives everything to draw through the
``publish`` callback. The teaching thread runs Fig. 2's loop
(:class:`~incremp.teaching.refinement.RefinementLoop`) with the browser teacher:

1. ``run`` with a context: ``tau_D`` = mean of ``p(tau | c)`` (eqs. 12-17), the robot tracks it
   (phase ``tracking``, played back in real time), the page shows ``tau_R``;
2. the loop asks the teacher whether the person is satisfied: the thread waits for the person;
3. ``run``: the robot replays ``u_R`` in real time while the person pushes (phase
   ``replaying``), eq. 1 updates ``tau_D``, the robot tracks the new one; back to 2;
4. ``accept``: ``w_M`` = weights of the final ``tau_D`` (eq. 4), a copy of the model is updated
   with ``[w_M; c]`` (eqs. 18-20), and the store commits the update and its snapshot; only then
   does the app switch to the new model.

Every step is written to the store as it happens (a :class:`~incremp.store.StoreRecorder`: one
transaction per context start, per iteration, per update). A browser that disconnects loses
nothing: the thread keeps waiting for the next browser. A server that is stopped mid-context
leaves the demonstration *incomplete* in the store; the next start resumes it from its last
recorded ``tau_D`` (see :meth:`TeachingManager.resume_point`).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from incremp.core.model import ContextualModel
from incremp.errors import IncrempError, MotionStopped, RobotError, SafetyError, StoreError
from incremp.teaching.protocols import CommandProfile, Execution, Observation, Teacher, Trajectory
from incremp.teaching.refinement import Iteration
from incremp.teaching.session import ContextRecord, ResumePoint, TeachingSession
from incremp.web.protocol import ROBOT_COMMANDS, ClientMessage
from incremp.web.scenes import Scene, rounded
from incremp.web.teacher import BrowserTeacher, Stopped

if TYPE_CHECKING:
    from incremp.store.skills import Snapshot

log = logging.getLogger(__name__)

#: The phases reported by :meth:`TeachingManager.status` (the last three: a robot console's
#: slow rehearsal of a plan, Move to start, Recover).
PHASES = ("idle", "tracking", "replaying", "rehearsing", "moving", "recovering")

Publish = Callable[..., None]


@dataclass(frozen=True)
class Command:
    """A person's command and who sent it (for the error reply)."""

    message: ClientMessage
    client: int | None = None


@dataclass
class _Active:
    context: NDArray[np.float64]
    novelty: float
    n_iterations: int = 0
    n_refinements: int = 0
    score: dict | None = None


def _no_publish(message: dict, to: int | None = None, droppable: bool = False) -> None:
    return None


class _Restart:
    """Teach the context again from the model's guess (a stopped context was discarded)."""


_RESTART = _Restart()


class _LiveRobot:
    """The scene's robot with the phases announced and the tracked run played back in real time."""

    def __init__(self, manager: TeachingManager):
        self._m = manager
        self._robot = manager.scene.robot

    @property
    def dt(self) -> float:
        return self._robot.dt

    @property
    def position_limits(self) -> NDArray[np.float64] | None:
        return getattr(self._robot, "position_limits", None)  # tau_D is kept inside them

    @property
    def joints(self) -> tuple[str, ...] | None:
        return getattr(self._robot, "joints", None)  # named in what was kept inside

    def track(self, tau_desired: Trajectory) -> Execution:
        m = self._m
        m._set_phase("tracking")
        execution = self._robot.track(tau_desired)
        m._play_back(execution)
        return execution

    def replay(self, commands: CommandProfile, teacher: Teacher | None = None) -> Execution:
        m = self._m
        m._set_phase("replaying")
        try:
            return self._robot.replay(commands, teacher)
        finally:
            m.teacher.finish_run()
            m._set_phase("idle")


class _Discarded(Exception):
    """The person discarded the context being taught (raised from the decision wait)."""


class _PlanCancelled(MotionStopped):
    """The person cancelled the plan shown (Cancel): the context ends, nothing moved."""


class _NotRecorded(Exception):
    """The store did not commit an update (raised from the listener, the cause chained)."""


class _Listener:
    """The session's listener: every step goes to the store first, then to the page."""

    def __init__(self, manager: TeachingManager):
        self._m = manager

    def on_context_start(self, context: NDArray[np.float64], tau_inferred: Trajectory) -> None:
        m = self._m
        m.recorder.on_context_start(context, tau_inferred)
        m._context_started(context, tau_inferred, None)

    def on_context_resume(self, context: NDArray[np.float64], resume: ResumePoint) -> None:
        m = self._m
        m.recorder.on_context_resume(context, resume)
        mean = m.model.predict(context, n_steps=m.scene.n_steps).mean  # eqs. 12-17
        m._context_started(context, Trajectory(mean, m.scene.robot.dt), resume)

    def on_iteration(self, context: NDArray[np.float64], iteration: Iteration) -> None:
        self._m._on_iteration(context, iteration)

    def on_update(
        self, context: NDArray[np.float64], weights: NDArray[np.float64], model: ContextualModel
    ) -> None:
        try:
            self._m.recorder.on_update(context, weights, model)
        except StoreError as exc:
            raise _NotRecorded() from exc


class TeachingManager:
    """Serves one teaching session of one skill at a time.

    Args:
        scene: the robot and its drawing (:mod:`incremp.web.scenes`).
        store_path: the skill store: a file (created if missing) or a ``postgresql://`` URL.
            Only its redacted form (:attr:`store_location`, no password) is shown or sent.
        skill: the skill's name (default: the scene's name); continued if it exists.
        seed: seed of the generator that draws random contexts.
        alpha: step size of eq. 1.
        max_iterations: the most replays per context before the loop stops by itself.
        track_speed: how fast the tracked run is played back to the page (1 = real time, 0 = not
            at all); replays always run in real time.
        publish: ``publish(message, to=None, droppable=False)`` sends a JSON-able dict to every
            browser (or to client ``to``); ``droppable`` marks state streams a slow browser may
            skip.
        merge: when another writer (a second console or process) moved the skill's head while
            a context was taught, add the demonstration to the new head as a ``merge`` snapshot
            (:class:`~incremp.store.StoreRecorder`'s ``merge``) instead of refusing the accept.
    """

    def __init__(
        self,
        scene: Scene,
        store_path: str | Path,
        *,
        skill: str | None = None,
        seed: int = 0,
        alpha: float = 1.0,
        max_iterations: int = 20,
        track_speed: float = 1.0,
        publish: Publish | None = None,
        merge: bool = False,
    ):
        self.scene = scene
        self.store_path = store_path  # a path or a URL: never printed (a URL may hold a password)
        self.store_location = _shown(store_path)
        self.merge = bool(merge)
        self.skill = skill or scene.name
        self.alpha = float(alpha)
        self.max_iterations = int(max_iterations)
        if not (track_speed >= 0 and np.isfinite(track_speed)):
            raise ValueError(f"track_speed must be a finite number >= 0, got {track_speed!r}")
        self.track_speed = float(track_speed)
        self.publish: Publish = publish or _no_publish
        self._rng = np.random.default_rng(seed)
        self._lock = threading.RLock()
        self._commands: queue.Queue[Command | None] = queue.Queue()
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._accepting = False
        self._phase = "idle"
        self._waiting_for: str | None = None
        self._active: _Active | None = None
        self._latest: dict[str, dict] = {}
        self._info: dict[str, int | bool | None] = {}
        self.error: str | None = None
        self.store = None
        self.recorder = None
        self.session: TeachingSession | None = None
        self.teacher = BrowserTeacher(
            scene.law, scene.robot.dt, decide=self._await_decision, on_watch=self._on_watch,
            on_step=self._on_step, stop=self._stop,
        )
        self._thread = threading.Thread(target=self._main, name="incremp-teaching", daemon=True)
        attach = getattr(scene, "attach", None)  # a robot console (the Franka) hooks in
        if attach is not None:
            attach(self)

    @property
    def model(self) -> ContextualModel | None:
        """The model in use (``None`` until the store is open); replaced, never changed in place."""
        session = self.session
        return None if session is None else session.model

    # -- life cycle (any thread) ----------------------------------------------------------------

    def start(self, timeout: float = 30.0) -> TeachingManager:
        """Start the teaching thread and wait until the store is open.

        Raises:
            StoreError: the store could not be opened or the skill does not fit the scene.
        """
        if not self._thread.is_alive() and not self._ready.is_set():
            self._thread.start()
        if not self._ready.wait(timeout):
            raise TimeoutError(f"the teaching thread did not start within {timeout} s")
        if self.error is not None and self.model is None:
            raise StoreError(self.error)
        return self

    def stop(self, timeout: float = 10.0) -> None:
        """Stop the teaching thread (a context being taught stays incomplete in the store)."""
        self._stop.set()
        self._commands.put(None)
        if self._thread.is_alive():
            self._thread.join(timeout)

    @property
    def running(self) -> bool:
        """Whether the teaching thread is alive."""
        return self._thread.is_alive()

    # -- from the server (event loop thread) ----------------------------------------------------

    def submit(self, message: ClientMessage, client: int | None = None) -> str | None:
        """Hand a command to the teaching thread; returns an error text if it cannot take it now."""
        with self._lock:
            if not self._thread.is_alive():
                return f"the teaching thread is not running ({self.error or 'stopped'})"
            if not self._accepting:
                doing = (f"the robot is {self._phase}" if self._phase != "idle"
                         else "the last command is being carried out")
                return f"busy: {doing}; wait until it finishes, then send {message.type!r} again"

            self._accepting = False
        self._commands.put(Command(message, client))
        return None

    def on_input(self, message: ClientMessage) -> None:
        """Apply a key or drag message (takes effect at the next control step)."""
        if message.type == "key":
            self.teacher.set_key(message.key or "", message.down, message.id)
        elif message.type == "drag":
            self.teacher.set_target(message.target, message.id)

    def release_input(self) -> None:
        """Let go of every key and drag (the controlling browser left)."""
        self.teacher.release()

    def preview(self, context) -> dict:
        """The model's prediction and novelty for ``context`` (a ``preview`` message)."""
        model = self.model  # replaced, never changed in place: safe to read from any thread
        c = self.scene.check_context(context)
        dist = model.predict(c, n_steps=self.scene.n_steps)
        return {
            "type": "preview",
            "context": rounded(c),
            "novelty": float(model.novelty(c)),
            "tau_inferred": self.scene.trajectory(Trajectory(dist.mean, self.scene.robot.dt)),
            "posterior": self.scene.bands(model, c),
        }

    def random_preview(self) -> dict:
        """A random context (from the seeded generator) and its preview."""
        with self._lock:
            c = self.scene.random_context(self._rng)
        return {**self.preview(c), "random": True}

    def status(self) -> dict:
        """``GET /api/status``: skill, n_samples, iteration, phase and what the app waits for."""
        with self._lock:
            active = self._active
            model = self.model
            return {
                "skill": self.recorder.name if self.recorder is not None else self.skill,
                "robot": self.scene.name,
                "ready": self._ready.is_set() and self.model is not None,
                "n_samples": None if model is None else float(model.n_samples_),
                "iteration": 0 if active is None else active.n_iterations,
                "refinements": 0 if active is None else active.n_refinements,
                "iterations_left": self._iterations_left(active),
                "phase": self._phase,
                "waiting_for": self._waiting_for,
                "context": None if active is None else rounded(active.context),
                "novelty": None if active is None else active.novelty,
                "mse": None if active is None or not active.score else active.score.get("mse"),
                "score": None if active is None else active.score,
                "error": self.error,
                "store": self.store_location,
                **self._info,
            }

    def _iterations_left(self, active: _Active | None) -> int | None:
        """Replays the context being taught has left (its budget counts resumed iterations)."""
        session = self.session
        if session is None:
            return None
        return session.replays_left(0 if active is None else active.n_iterations)

    def state(self) -> dict:
        """Everything a newly connected browser needs to draw the current situation."""
        with self._lock:
            latest = dict(self._latest)
        out = {"status": self.status(), "latest": latest}
        if self.model is not None:
            out["prior"] = self.scene.bands(self.model, None)
        return out

    def timing(self) -> dict:
        """Real-time statistics of the latest replay (see :class:`RunTiming`)."""
        t = self.teacher.last_timing
        return {} if t is None else t.summary()

    # -- the teaching thread ----------------------------------------------------------------

    def _main(self) -> None:
        try:
            self._open()
        except Exception as exc:  # the store cannot be opened: report and end
            self.error = str(exc)
            self._ready.set()
            self._close()
            return
        try:
            resume = self.resume_point()
            if resume is not None:
                self._ready.set()
                self._teach(resume.context, resume=resume)
            while True:
                cmd = self._take("context")
                msg = cmd.message
                if msg.type == "run":
                    if msg.context is None:
                        self._reply(cmd, "choose a context first: 'run' needs 'context' "
                                         f"({len(self.scene.context_names)} numbers)")
                        continue
                    try:
                        context = self.scene.check_context(msg.context)
                    except ValueError as exc:
                        self._reply(cmd, f"cannot teach this context: {exc}")
                        continue
                    self._teach(context)
                elif msg.type == "undo":
                    self._undo(cmd)
                elif msg.type in ("merge", "keep"):
                    self._answer_offer(cmd)
                elif msg.type == "discard":
                    self._reply(cmd, "nothing to discard: no context is being taught")
                else:
                    self._reply(cmd, "nothing to accept: start a context with 'run' first")
        except Stopped:
            pass
        except Exception as exc:  # a bug: keep the message, let the browsers know
            log.exception("the teaching thread failed")
            self.error = f"{type(exc).__name__}: {exc}"
            self.publish({"type": "error", "message": f"the teaching thread failed: {self.error}",
                          "fatal": True})
        finally:
            with self._lock:
                self._accepting = False
                self._phase = "idle"
                self._waiting_for = None
            self._ready.set()
            self._close()

    def _open(self) -> None:
        from incremp.store import StoreRecorder, open_store

        self.store = store = open_store(self.store_path)
        self.store_location = str(store.path)  # the backend's redacted location
        scene = self.scene
        if store.has_skill(self.skill):
            info = store.skill(self.skill)
            if info.robot != scene.name:
                raise StoreError(
                    f"skill {self.skill!r} in {self.store_location} was taught on robot "
                    f"{info.robot!r}, not {scene.name!r}; choose another --skill"
                )
            model, head = store.model_and_head(self.skill)  # one read transaction
        else:
            model, head = scene.make_model(), None
        self.recorder = StoreRecorder(
            store, self.skill, model, robot=scene.name, teacher=self.teacher, alpha=self.alpha,
            settings=_skill_settings(scene), if_exists="continue", merge=self.merge,
            task=getattr(scene, "task", None),  # every iteration's score is stored
        )
        if head is not None:  # commit against the snapshot the model was read from
            self.recorder.head_id = head.id
        self.session = TeachingSession(
            model, _LiveRobot(self), self.teacher, n_steps=scene.n_steps, alpha=self.alpha,
            max_iterations=self.max_iterations, listener=_Listener(self),
            smooth_updates=bool(getattr(scene, "smooth_updates", False)),
        )
        self._refresh_info()

    def _close(self) -> None:
        if self.store is not None:
            try:
                self.store.close()
            except Exception:  # pragma: no cover - closing must not hide the real error
                log.exception("closing the store failed")

    def _refresh_info(self) -> None:
        info = self.store.skill(self.recorder.name)
        with self._lock:
            self._info = {
                "head": info.head_id,
                "n_snapshots": info.n_snapshots,
                "n_demonstrations": len(info.active),
                "n_incomplete": info.n_incomplete,
                "can_undo": bool(info.active),
            }

    def resume_point(self) -> ResumePoint | None:
        """The newest demonstration if it is incomplete and started after the current snapshot."""
        store, name = self.store, self.recorder.name
        demos = store.demonstrations(name)
        if not demos or demos[-1].state != "incomplete":  # committed or discarded
            return None
        demo = demos[-1]
        if demo.started < store.head(name).created:
            return None  # the model changed after it (an undo or restore): do not resume
        if demo.context.shape != (len(self.scene.context_names),):
            return None
        records = store.iterations(demo.id)
        last = records[-1].to_iteration() if records else None
        tau = None if last is None else last.tau_desired_next
        if tau is not None and tau.n_steps != self.scene.n_steps:
            return None
        nxt = 0 if not records else records[-1].index + 1
        return ResumePoint(demo.id, demo.context, tau, nxt, last)

    def _take(self, waiting_for: str) -> Command:
        """Announce what the app waits for (context, decision or confirm), then wait for it.

        Robot commands (:data:`~incremp.web.protocol.ROBOT_COMMANDS`) are carried out meanwhile.
        """
        while True:
            with self._lock:  # ready before anyone hears of it: a prompt reply is not "busy"
                self._accepting = True
                self._waiting_for = waiting_for
                self._phase = "idle"
            self._ready.set()  # start() returns once the app takes commands
            self._publish_status()
            cmd = self._commands.get()
            if cmd is None or self._stop.is_set():
                raise Stopped("the server is shutting down")
            if cmd.message.type == "stop" and waiting_for != "confirm":
                continue  # Stop meant a plan that has gone meanwhile; its latch stops the rest
            if cmd.message.type not in ROBOT_COMMANDS:
                return cmd
            self._robot_command(cmd)

    def _reply(self, cmd: Command, text: str) -> None:
        self.publish({"type": "error", "message": text}, to=cmd.client)

    def _set_phase(self, phase: str) -> None:
        with self._lock:
            self._phase = phase
            if phase != "idle":
                self._waiting_for = None
        self._publish_status()

    def _publish_status(self) -> None:
        self.publish({"type": "status", **self.status()})

    def _remember(self, message: dict) -> None:
        with self._lock:
            self._latest[message["type"]] = message
        self.publish(message)

    def _teach(self, context, resume: ResumePoint | None = None) -> None:
        """One context: infer, refine with the person, update on ``accept`` (Algorithm 1).

        Anything raised while teaching (an overflowing prediction, a robot fault, a store
        failure) ends this context with an error message to the page; the thread lives on. On
        a robot console a stopped motion (Stop, a released deadman, a limit, a robot fault)
        does not: the context waits (``waiting_for: "resume"``) until the person resumes it
        from its last recorded ``tau_D`` and iteration, or ends it (:meth:`_await_resume`).
        """
        session = self.session
        while True:
            try:
                record = self._teach_until_kept(context, resume)
                break
            except Stopped:
                raise
            except _NotRecorded as exc:
                self._end_context(f"the update was not recorded: {exc.__cause__}")
                self._reload()
                self._offer_merge()
                return
            except Exception as exc:
                resume = self._after_failure(context, exc)
                if resume is None:
                    return
        with self._lock:
            self._active = None
        try:
            self._announce_update(session.model, record)
        except Exception as exc:  # the update is committed; only telling the page failed
            log.exception("announcing the update of context %s failed", context)
            self.publish({"type": "error", "message": "the context was taught and stored, but "
                          f"showing it failed: {type(exc).__name__}: {exc}"})

    def _after_failure(self, context, exc: Exception) -> ResumePoint | _Restart | None:
        """Why teaching ``context`` stopped, told; where it goes on (``None``: it ended)."""
        what = f"{type(exc).__name__.lstrip('_')}: {exc}"  # (a private class by its name)
        expected = isinstance(exc, (SafetyError, RobotError))
        pausable = expected and not isinstance(exc, _PlanCancelled) and self._robot_console
        if expected:  # a stop, a deadman release, a limit or a robot fault: not a bug
            log.warning("teaching context %s %s: %s", context,
                        "interrupted" if pausable else "ended", what)
        else:
            log.exception("teaching context %s failed", context)
        if not pausable:
            self._end_context(f"teaching this context stopped: {what} (its iterations so far "
                              "are in the store; choose a context to go on)")
            return None
        return self._await_resume(context, what)

    @property
    def _robot_console(self) -> bool:
        return getattr(self.scene, "robot_command", None) is not None

    def _await_resume(self, context, what: str) -> ResumePoint | _Restart | None:
        """A motion stopped mid-context: wait until the person resumes or ends the context.

        ``run`` (no context, or this one) resumes it from the store's record, as a restarted
        console would (:meth:`resume_point`: the last ``tau_D``, the next iteration index);
        its next plan is shown and waits for a confirm with the deadman held, as every plan
        does. ``cancel`` ends it (its iterations stay in the store, incomplete), ``discard``
        marks it discarded and teaches it again from the model's guess. Robot commands
        (Recover, Move to start) are carried out meanwhile.
        """
        with self._lock:
            active = self._active
            n = 0 if active is None else active.n_iterations
            left = self._iterations_left(active)
        budget = "" if left is None or left > 0 else (
            f" Its {self.session.max_iterations} refinement iterations are used up: Resume "
            "tracks its last plan once more, then Accept keeps it (Run ends it at the limit).")
        self.publish({"type": "error", "message": (
            f"the motion stopped: {what}. The context waits at iteration {n}: press Recover if "
            "the banner asks, then Resume (Run): its plan is shown again and moves only when "
            "you hold the deadman and press Move; or Cancel to end it (its iterations stay in "
            f"the store).{budget}")})
        while True:
            cmd = self._take("resume")
            msg = cmd.message
            if msg.type == "cancel":
                self._end_context("the stopped context was ended on the page (its iterations "
                                  "so far are in the store); choose a context to go on")
                return None
            if msg.type == "discard":
                self._discard(context)
                return _RESTART
            refusal = self._resume_refusal(context, msg)
            if refusal is not None:
                self._reply(cmd, refusal)
                continue
            resume = self.resume_point()
            if resume is None or not np.allclose(resume.context, context, atol=1e-9):
                self._end_context("the stopped context cannot be resumed (the skill changed "
                                  "in the store meanwhile); choose a context to go on")
                return None
            return resume

    def _resume_refusal(self, context, msg: ClientMessage) -> str | None:
        """Why ``msg`` does not resume the stopped context now (``None``: it does)."""
        if msg.type != "run":
            return ("a motion stopped mid-context: 'run' resumes it (Resume), 'cancel' ends "
                    "it, 'discard' teaches it again from the model's guess")
        if msg.context is not None and not np.allclose(msg.context, context, atol=1e-9):
            return ("a stopped context waits: resume it ('run' without a context) or end it "
                    "('cancel') before choosing another")
        refusal = getattr(self.scene, "resume_refusal", None)
        return None if refusal is None else refusal()

    def _discard(self, context) -> None:
        demo = self.recorder.discard()  # marked in the store: never resumed or exported
        self.publish({"type": "discarded", "context": rounded(context), "demonstration": demo})

    def _announce_update(self, new: ContextualModel, record: ContextRecord) -> None:
        c = record.context
        self._refresh_info()
        scene = self.scene
        self._remember({
            "type": "update",
            "context": rounded(c),
            "n_samples": float(new.n_samples_),
            "tau_final": scene.trajectory(record.refinement.tau_desired),
            "prior": scene.bands(new, None),
            "posterior": scene.bands(new, c),
            "head": self._info.get("head"),
            "stopped_by": record.refinement.stopped_by,
            "max_iterations": self.max_iterations,
        })

    def _teach_until_kept(self, context, resume: ResumePoint | _Restart | None):
        """``session.teach``, started again from the model's guess after each discard."""
        while True:
            try:
                return self.session.teach(
                    context, resume=resume if isinstance(resume, ResumePoint) else None)
            except _Discarded:  # the model is untouched (copy-on-accept): nothing to undo
                resume = None
                self._discard(context)

    def _context_started(
        self, c: NDArray[np.float64], tau_inferred: Trajectory, resume: ResumePoint | None
    ) -> None:
        """The session began (or resumed) context ``c``: tell the page."""
        scene, session = self.scene, self.session
        novelty = session.novelty(c)
        offset = 0 if resume is None else resume.next_index
        with self._lock:
            self._active = _Active(c, novelty, n_iterations=offset)
            for key in ("tracked", "iteration", "merge_offer"):  # a new context: kept aside
                self._latest.pop(key, None)
        self._remember({
            "type": "context",
            "context": rounded(c),
            "novelty": novelty,
            "resumed": resume is not None,
            "tau_inferred": scene.trajectory(tau_inferred),
            "posterior": scene.bands(session.model, c),
        })
        if resume is not None and resume.last is not None:
            self._remember(self._iteration_message(c, resume.last))

    def _end_context(self, text: str) -> None:
        with self._lock:
            self._active = None
        self.publish({"type": "error", "message": text})

    def _reload(self) -> None:
        """Take the model and its head from the store again (the skill changed under the app)."""
        name = self.recorder.name
        try:
            model, head = self.store.model_and_head(name)
        except Exception as exc:  # keep the model in use; the page hears why
            log.exception("reloading skill %s failed", name)
            self.publish({"type": "error", "message": f"could not reload the skill: {exc}"})
            return
        with self._lock:
            self.session.model = model
            self.recorder.head_id = head.id
        self._refresh_info()

    def _undo(self, cmd: Command) -> None:
        name = self.recorder.name
        try:
            snap = self.store.undo(name, note="undo from the web app")
        except (StoreError, IncrempError) as exc:
            self._reply(cmd, str(exc))
            return
        try:
            self._after_undo(name, snap)
        except Exception as exc:  # the undo is committed; reload the model, tell the page
            log.exception("taking the undo of skill %s in failed", name)
            self._reload()
            self.publish({"type": "error", "message": "the undo is stored, but showing it "
                          f"failed: {type(exc).__name__}: {exc}"})

    def _after_undo(self, name: str, snap: Snapshot) -> None:
        model, head = self.store.model_and_head(name)
        with self._lock:
            self.session.model = model
            self.recorder.head_id = head.id
            self._latest.pop("update", None)
        self._refresh_info()
        self.publish({
            "type": "undo",
            "demonstration": snap.demonstration_id,
            "n_samples": float(model.n_samples_),
            "prior": self.scene.bands(model, None),
            "head": head.id,
        })

    # -- a refused accept: merge it now or keep it aside (teaching thread) ----------------------

    def _offer_merge(self) -> None:
        """After a refused accept, offer the page what ``skills accept NAME --demo ID`` does."""
        pending, name = self.recorder.pending, self.recorder.name
        if pending is None:
            return
        try:
            left = {i.id: i for i in self.store.incomplete(name)}.get(pending[0])
        except Exception:  # the refusal stands as told; only the offer is left out
            log.exception("reading the incomplete demonstrations of skill %s failed", name)
            return
        if left is None or not left.accepted:
            return
        self._remember({
            "type": "merge_offer",
            "demonstration": left.id,
            "iterations": left.n_iterations,
            "taught_on": left.taught_on,
            "head": left.head,
            "command": f"incremp skills accept {name} --demo {left.id}",
        })

    def _answer_offer(self, cmd: Command) -> None:
        """``merge``: add the refused demonstration to the current model; ``keep``: leave it."""
        with self._lock:
            offer = self._latest.get("merge_offer")
        kind = cmd.message.type
        if offer is None:
            self._reply(cmd, f"nothing to {kind}: no refused accept waits (an incomplete "
                             "demonstration can be added with 'incremp skills accept')")
            return
        demo = offer["demonstration"]
        if kind == "merge":
            try:  # exactly the command line's accept (a merge snapshot onto the current head)
                snap = self.store.accept(self.recorder.name, demo, note=(
                    "merged at the console after its accept was refused (taught on snapshot "
                    f"{offer['taught_on']})"))
            except (StoreError, IncrempError) as exc:
                self._reply(cmd, f"the merge was refused: {exc}")
                return
        with self._lock:
            self._latest.pop("merge_offer", None)
        self.recorder.pending = None
        if kind == "keep":
            self.publish({"type": "kept", "demonstration": demo, "command": offer["command"]})
            return
        self._reload()
        model = self.model
        self.publish({
            "type": "merged", "demonstration": demo, "snapshot": snap.id, "kind": snap.kind,
            "parent": snap.parent_id, "n_samples": float(model.n_samples_),
            "prior": self.scene.bands(model, None), "head": self._info.get("head"),
        })

    # -- a robot console's hooks (the Franka; teaching thread) ----------------------------------

    def _robot_command(self, cmd: Command) -> None:
        """Recover / move to start, asked for while the app waits (the scene carries it out)."""
        run = getattr(self.scene, "robot_command", None)
        if run is None:
            self._reply(cmd, f"{cmd.message.type!r}: this robot has no such command")
            return
        self._set_phase("moving" if cmd.message.type == "move_to_start" else "recovering")
        error = run(cmd.message.type)
        if error is not None:
            self._reply(cmd, error)

    def await_confirm(self) -> NDArray[np.float64] | None:
        """Wait until the person confirms the plan shown (``confirm``); returns the context.

        ``cancel`` ends the context (nothing moved), ``discard`` teaches it again from the
        model's guess; robot commands are carried out meanwhile.
        """
        phase = self._phase
        while True:
            cmd = self._take("confirm")
            kind = cmd.message.type
            if kind == "confirm":
                self._set_phase(phase)
                return self.active_context()
            if kind == "discard":
                raise _Discarded
            if kind == "cancel":
                raise _PlanCancelled("the plan was cancelled on the page; nothing moved",
                                 limit="stop signal", step=0)
            if kind == "stop":  # Stop pressed while the plan waited (the app hands it on)
                raise MotionStopped("Stop was pressed while the plan waited; nothing moved",
                                    limit="stop signal", step=0)
            self._reply(cmd, "the robot waits for you to confirm the plan shown (Move), or "
                             "to cancel it")

    def active_context(self) -> NDArray[np.float64] | None:
        """The context being taught (a copy), or ``None``."""
        with self._lock:
            active = self._active
            return None if active is None else active.context.copy()

    def announce(self, phase: str) -> None:
        """Tell the pages the robot's phase (e.g. ``"rehearsing"``)."""
        self._set_phase(phase)

    def play_back(self, execution: Execution) -> None:
        """Stream a recorded run to the pages at ``track_speed`` (a simulated rehearsal)."""
        self._play_back(execution)

    # -- BrowserTeacher callbacks (teaching thread) -----------------------------------------

    def _await_decision(self) -> bool:
        while True:
            cmd = self._take("decision")
            msg = cmd.message
            if msg.type == "run":
                active = self._active
                if msg.context is not None and active is not None and not np.allclose(
                    msg.context, active.context, atol=1e-9
                ):
                    self._reply(cmd, "a context is being taught: 'accept' it before choosing "
                                     "another (or 'run' it again)")
                    continue
                return False
            if msg.type == "accept":
                return True
            if msg.type == "discard":
                raise _Discarded
            self._reply(cmd, "a context is being taught: 'accept' it before undoing")

    def _on_watch(self, context, tau_desired: Trajectory, tracked: Execution) -> None:
        score = self.scene.score(tracked, context)
        with self._lock:
            active = self._active
            if active is not None:
                active.score = score
            index = 0 if active is None else active.n_iterations
        self._remember({
            "type": "tracked",
            "index": index,
            "tau_desired": self.scene.trajectory(tau_desired),
            "tracked": self.scene.execution(tracked),
            "score": score,
        })

    def _on_step(self, observation: Observation, disturbance: NDArray[np.float64]) -> None:
        self.publish(
            {
                "type": "step",
                "phase": "replaying",
                "k": int(observation.step),
                "t": float(observation.t),
                **self.scene.live_frame(observation),
                "input": rounded(disturbance),
                "ack": self.teacher.applied_id,
            },
            droppable=True,
        )

    def _play_back(self, execution: Execution) -> None:
        """Stream the tracked run to the page at ``track_speed`` times real time."""
        speed = self.track_speed
        if speed <= 0:
            return
        n = execution.trajectory.n_steps
        dt = execution.trajectory.dt / speed
        stride = max(1, int(round(0.01 / dt)))  # at most ~100 frames per second
        start = time.monotonic()
        for k in range(0, n, stride):
            if self._stop.is_set():
                raise Stopped("the server is shutting down")
            wait = start + k * dt - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            self.publish(
                {"type": "step", "phase": "tracking", "k": k, "t": k * execution.trajectory.dt,
                 **self.scene.frame(execution, k)},
                droppable=True,
            )

    def _on_iteration(self, context, it: Iteration) -> None:
        self.recorder.on_iteration(context, it)  # committed before anything is shown
        with self._lock:
            active = self._active
            if active is not None:
                active.n_iterations = it.index + 1
                active.n_refinements += int(it.updated)
        self._remember(self._iteration_message(context, it))

    def _iteration_message(self, context, it: Iteration) -> dict:
        scene = self.scene
        msg = {
            "type": "iteration",
            "index": it.index,
            "updated": bool(it.updated),
            "tau_desired": scene.trajectory(it.tau_desired),
            "tau_desired_next": scene.trajectory(it.tau_desired_next),
            "tracked": scene.execution(it.tracked),
            "replayed": None if it.replayed is None else scene.execution(it.replayed),
            "score": {
                "tracked": scene.score(it.tracked, context),
                "replayed": None if it.replayed is None else scene.score(it.replayed, context),
            },
        }
        if it.replayed is not None:
            msg["timing"] = self.timing()
        msg["limits"] = it.kept_inside()  # tau_D kept inside the joint limits ("text": why)
        return msg


def _skill_settings(scene: Scene) -> dict:
    """A new skill's settings: timing, and the :mod:`incremp.suite` scene ``skills eval`` uses."""
    from incremp import suite

    settings = {"n_steps": scene.n_steps, "dt": scene.robot.dt, "app": "incremp teach"}
    task = getattr(scene, "task", None)
    if getattr(task, "name", None) in suite.names():  # the arm console teaches "ladder"
        settings["scene"] = task.name
    return settings


def _shown(location: str | Path) -> str:
    """``location`` as it may be shown: a URL's password replaced by ``***``, a path expanded."""
    from incremp.store.location import is_url, redact

    return redact(str(location)) if is_url(location) else str(Path(location).expanduser())
