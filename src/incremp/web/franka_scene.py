"""A Franka FR3 in the 3D console: ``incremp teach franka --robot-ip HOST`` and ``teach fr3-sim``.

Both scenes draw the FR3 of ``robots/assets/fr3`` (mujoco_menagerie's model as franky-sim ships
it) from the arm's **measured** joint state through the arm page's geometry stream (body poses
from ``mj_kinematics`` of the measured ``q``); the context is a target point ``[x, y, z]`` the
tool centre point (site ``ee``) must reach, drawn as the ball.

* ``franka``: a :class:`~incremp.robots.franka.FrankaRobot` through franky. While a motion runs
  a streaming thread reads :meth:`FrankaRobot.live_state` (written by the 1 kHz control
  callback, never blocking it) and sends it to the page 100 times a second, with the robot's
  estimate of the external force at the hand (``O_F_ext_hat_K``) drawn as an arrow. The person
  pushes the real arm during a replay; the push is recorded where the force estimate exceeds
  ``push_threshold``.
* ``fr3-sim``: the same FR3 simulated in MuJoCo (:class:`~incremp.robots.mujoco.MujocoRobot`),
  pushed with the mouse as the arm scene is, for people without a robot.

Safety (the same for both; see ``docs/robots.md``, *Teaching a Franka from the console*):
:class:`SafetyPanel` holds the stop latch (:class:`~incremp.teaching.safety.StopSignal`), the
hold-to-teach :class:`~incremp.teaching.safety.Deadman` (the page beats every 20 ms while Space
or the hold button is down; its watchdog trips the stop when the beat is older than its timeout,
at a release, or when the page disconnects) and the :class:`~incremp.teaching.safety.SpeedRamp`.
:class:`ConsoleRobot` wraps the robot for the teaching loop: before every tracked plan it shows
the plan and waits until the person confirms it (``confirm``; nothing moves before), refuses a
plan whose start is further than ``max_approach`` from the arm (the page then offers Move to
start), and runs the first plan of a context first as a slow rehearsal at the ramp's fraction.
Every robot error ends up in the page's banner; Recover clears it.
"""

from __future__ import annotations

import gc
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from incremp.errors import MotionStopped, RobotConnectionError, RobotError, SafetyError
from incremp.robots.franka import (
    FR3_JOINTS,
    FR3_MJCF,
    FrankaRobot,
    LiveState,
    RobotStatus,
    approach_path,
    default_start,
    fr3_limits,
    fr3_mujoco_options,
)
from incremp.teaching.protocols import CommandProfile, Execution, Observation, Teacher, Trajectory
from incremp.teaching.safety import Deadman, SpeedRamp, StopSignal, time_scaled
from incremp.web.arm import ARM_STIFFNESS, ArmScene
from incremp.web.drawing import rounded
from incremp.web.perturbation import DEFAULT_MAX_FORCE

#: Half widths (m) of the default target box around the hand's start position (x, y, z).
DEFAULT_REACH = (0.15, 0.2, 0.15)
#: Sample time (s) of the trajectories the console teaches (the FR3 runs at 1 kHz inside).
CONSOLE_DT = 0.01
#: How often (s) the page must beat while the deadman is held (it sends a heartbeat every 20 ms).
HEARTBEAT_PERIOD = 0.02
#: Live states sent to the page per second while the Franka moves.
STREAM_RATE = 100.0
#: How often (s) the arm's state is read between motions (to draw where a person left it).
IDLE_PERIOD = 0.2
#: Page phases of :class:`~incremp.robots.franka.LiveState` phases.
PAGE_PHASES = {"approach": "approach", "settle": "approach", "track": "tracking",
               "replay": "replaying", "move_to_start": "moving", "stopping": "stopping"}


def _no_publish(message: dict, to: int | None = None, droppable: bool = False) -> None:
    return None


class SafetyPanel:
    """The page's safety state: stop latch, deadman, speed ramp and the error banner.

    Args:
        deadman_timeout: the heartbeat timeout of the deadman's watchdog (s).
        first_speed: speed fraction of the first run (a rehearsal) of each context.
    """

    def __init__(self, *, deadman_timeout: float = 0.08, first_speed: float = 0.25):
        self.stop = StopSignal()
        self.deadman = Deadman(self.stop, timeout=deadman_timeout)
        self.ramp = SpeedRamp((float(first_speed), 1.0))
        self.banner: dict | None = None
        self.publish: Callable[..., None] = _no_publish
        self._lock = threading.Lock()
        self._shown: dict | None = None

    # -- the page's events (the server's event loop) -----------------------------------------
    def set_deadman(self, down: bool) -> None:
        """The deadman key/button went down or up."""
        if down:
            self.deadman.hold()
        else:
            self.deadman.release("the deadman (Space / hold button) was released on the page")
        self.changed()

    def heartbeat(self) -> None:
        """The page's 20 ms beat while the deadman is held."""
        self.deadman.heartbeat()

    def press_stop(self, reason: str) -> None:
        """The Stop button: stop whatever moves now; latched until Recover."""
        self.stop.stop(reason)
        self.note("warning", f"{reason}. Press Recover to go on", recover=True)

    def disconnected(self) -> None:
        """The controlling page went away: the deadman trips at once."""
        self.deadman.disconnect()
        self.changed()

    # -- state for the page --------------------------------------------------------------------
    def note(self, level: str, text: str, *, recover: bool = False) -> None:
        """Show ``text`` in the page's banner (``level``: ``"error"`` or ``"warning"``)."""
        with self._lock:
            self.banner = {"level": level, "text": text, "recover": bool(recover)}
        self.changed()

    def clear_banner(self) -> None:
        """Nothing to report any more."""
        with self._lock:
            self.banner = None
        self.changed()

    def state(self) -> dict:
        """What the page's safety panel shows (a ``safety`` message)."""
        with self._lock:
            banner = self.banner
        return {"type": "safety", "deadman": self.deadman.held,
                "stopped": self.stop.reason or None, "banner": banner,
                "first_speed": self.ramp.fractions[0], "deadman_timeout": self.deadman.timeout,
                "heartbeat_period": HEARTBEAT_PERIOD}

    def changed(self) -> None:
        """Publish the safety state if it differs from what was sent last."""
        state = self.state()
        with self._lock:
            if state == self._shown:
                return
            self._shown = state
        self.publish(state)

    def close(self) -> None:
        """Stop the deadman's watchdog."""
        self.deadman.close()


class _StoppableTeacher:
    """A teacher whose every step first checks the stop signal (the simulated FR3's replay)."""

    def __init__(self, teacher: Teacher | None, stop: StopSignal):
        self.teacher, self.stop, self.since = teacher, stop, stop.count
        self.q: NDArray[np.float64] | None = None  # the arm at the latest step

    def disturbance(self, observation: Observation) -> NDArray[np.float64]:
        k = int(observation.step)
        self.q = np.asarray(observation.q, dtype=float)
        if self.stop.is_set or self.stop.count != self.since:
            raise MotionStopped(f"replay stopped at step {k}: {self.stop.reason or 'stop'}",
                                limit="stop signal", step=k)
        if self.teacher is None:
            return np.zeros(3)
        return self.teacher.disturbance(observation)


class _Driver:
    """What the console reads of either robot behind it (:attr:`robot`: the one it drives)."""

    robot: Any

    @property
    def dt(self) -> float:
        """Sample time of trajectories and profiles (s)."""
        return self.robot.dt

    @property
    def position_limits(self) -> NDArray[np.float64] | None:
        """The robot's joint limits (the Franka's with its margin), if it states them."""
        return getattr(self.robot, "position_limits", None)


class SimulatedFR3(_Driver):
    """The simulated FR3 behind the console's robot calls (``teach fr3-sim``).

    The arm stays where its last motion left it (the end of a track or replay, where a stop
    caught it, where the mouse pushed it): the page draws it there and the plan box says how
    far it is from the plan's start. The MuJoCo simulation itself starts every run from its
    rest state at the start pose, so each motion first glides the arm to the start as the
    Franka's approach does (a minimum-jerk path at ``approach_speed`` of the FR3's velocity and
    acceleration limits, in real time, every 10 ms step checking the stop signal and the
    deadman, streamed to the page); Move to start goes there at half that speed. A track is
    then simulated at once (the page plays it back), a replay runs in real time, step by
    step, checking the stop signal (the deadman's too) at every step.

    Args:
        robot: the :class:`~incremp.robots.mujoco.MujocoRobot` of the FR3.
        safety: the console's :class:`SafetyPanel`.
        approach_speed: fraction of the velocity/acceleration limits of the approach.
        start_tolerance: no approach when every joint is this close to the start (rad).
    """

    def __init__(self, robot, safety: SafetyPanel, *, approach_speed: float = 0.2,
                 start_tolerance: float = 1e-3):
        self.robot, self.safety = robot, safety
        self.approach_speed, self.start_tolerance = float(approach_speed), float(start_tolerance)
        self.limits = fr3_limits()
        self._live: LiveState | None = None  # while the arm glides
        self._busy = False  # while MuJoCo runs a track or replay (the page's teacher streams)
        self._rest = self._at(robot.initial_positions)

    @property
    def q(self) -> NDArray[np.float64]:
        """Where the arm is now (rad)."""
        return self._rest.q.copy()

    def _at(self, q, phase: str = "idle") -> LiveState:
        q = np.array(q, dtype=float)
        ee = np.asarray(self.robot.forward_kinematics(q), dtype=float)
        z = np.zeros(3)
        return LiveState(time.monotonic(), phase, -1 if phase != "idle" else 0, q,
                         np.zeros_like(q), ee, z, z)

    def _may_move(self) -> None:
        self.safety.stop.check()
        self.safety.deadman.check()

    def _glide(self, target: ArrayLike, speed: float, phase: str) -> None:
        """Move the arm to ``target`` in real time, checking stop and deadman every step."""
        q, _ = approach_path(self._rest.q, target, self.limits, speed, self.dt,
                             self.start_tolerance)
        stop, since = self.safety.stop, self.safety.stop.count
        start = time.monotonic()
        try:
            for k, qk in enumerate(q):
                if stop.is_set or stop.count != since or not self.safety.deadman.held:
                    raise MotionStopped(
                        f"{phase.replace('_', ' ')} stopped at step {k} of {len(q)}: "
                        f"{stop.reason or 'the deadman is not held'}",
                        limit="stop signal" if stop.reason else "deadman", step=k)
                self._live = self._at(qk, phase)
                self._rest = self._at(qk)
                wait = start + (k + 1) * self.dt - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
        finally:
            self._live = None

    def _ran(self, call, *args):
        """A MuJoCo run (the page's teacher streams it); the arm ends where it ended."""
        self._busy = True
        try:
            execution = call(*args)
        finally:
            self._busy = False
        self._rest = self._at(execution.trajectory.positions[-1])
        return execution

    def track(self, tau: Trajectory) -> Execution:
        """Glide to the plan's start, then track ``tau`` (simulated at once)."""
        self._may_move()
        self._glide(tau.positions[0], self.approach_speed, "approach")
        return self._ran(self.robot.track, tau)

    def replay(self, commands: CommandProfile, teacher: Teacher | None = None) -> Execution:
        """Glide to the start, then replay ``commands`` in real time while the page pushes."""
        self._may_move()
        self._glide(self.robot.initial_positions, self.approach_speed, "approach")
        stoppable = _StoppableTeacher(teacher, self.safety.stop)
        try:
            return self._ran(self.robot.replay, commands, stoppable)
        except MotionStopped:
            if stoppable.q is not None:
                self._rest = self._at(stoppable.q)  # the arm stays where the stop caught it
            raise

    def status(self) -> RobotStatus:
        """Always ready (a simulation has no error states)."""
        return RobotStatus("Idle", "", True, "ready")

    def refusal(self) -> str | None:
        """Never refused for its state (a simulation has no error states)."""
        return None

    def recover(self) -> None:
        """Nothing to recover."""
        return None

    def move_to_start(self, start: ArrayLike) -> None:
        """Glide to ``start`` at half the approach speed (stop and deadman checked)."""
        self._may_move()
        self._glide(start, self.approach_speed / 2, "move_to_start")

    def alignment(self, start: ArrayLike) -> float:
        """How far (rad, largest joint) the arm is from ``start`` now."""
        return float(np.max(np.abs(self._rest.q - np.asarray(start, dtype=float))))

    def live_state(self, max_age: float = 0.05) -> LiveState | None:
        """The gliding arm, the arm at rest, or ``None`` while MuJoCo runs.

        (During a MuJoCo run the page's teacher streams a replay's steps itself.)
        """
        if self._live is not None:
            return self._live
        return None if self._busy else self._rest


class RealFranka(_Driver):
    """A :class:`FrankaRobot` behind the console's robot calls (``teach franka``).

    Args:
        robot: the adapter (its deadman must be the console's).
        push: a simulated person for the replays (tests on franky-sim); ``None`` for the real
            person, whose push the robot measures.
    """

    def __init__(self, robot: FrankaRobot, push: Teacher | None = None):
        self.robot, self.push = robot, push

    def track(self, tau: Trajectory) -> Execution:
        """:meth:`FrankaRobot.track`."""
        return self.robot.track(tau)

    def replay(self, commands: CommandProfile, teacher: Teacher | None = None) -> Execution:
        """:meth:`FrankaRobot.replay` with the scripted push (or none: the person's)."""
        # the page's teacher is not asked inside the 1 kHz loop: the person pushes the arm
        return self.robot.replay(commands, self.push)

    def status(self) -> RobotStatus:
        """:meth:`FrankaRobot.status`."""
        return self.robot.status()

    def refusal(self) -> str | None:
        """:meth:`FrankaRobot.refusal`."""
        return self.robot.refusal()

    def recover(self) -> None:
        """:meth:`FrankaRobot.recover`."""
        self.robot.recover()

    def move_to_start(self, start: ArrayLike) -> None:
        """:meth:`FrankaRobot.move_to_start`."""
        self.robot.move_to_start(start)

    def alignment(self, start: ArrayLike) -> float:
        """:meth:`FrankaRobot.alignment`."""
        return self.robot.alignment(start)

    def live_state(self, max_age: float = 0.05):
        """:meth:`FrankaRobot.live_state`."""
        return self.robot.live_state(max_age)


class ConsoleRobot:
    """The console's robot for the teaching loop: plan preview, alignment, ramp, banner.

    Args:
        driver: :class:`RealFranka` or :class:`SimulatedFR3`.
        safety: the console's :class:`SafetyPanel`.
        start: where the skill's motions start (Move to start goes there between contexts).
        max_approach: the alignment bound (rad, largest joint), ``None`` for none.
    """

    def __init__(self, driver, safety: SafetyPanel, start: ArrayLike, *,
                 max_approach: float | None = 1.0):
        self.driver, self.safety = driver, safety
        self.start = np.array(start, dtype=float)
        self.max_approach = None if max_approach is None else float(max_approach)
        self.manager: Any = None
        self.plan: Trajectory | None = None  # the plan waiting for the person's confirm
        #: the latest refusal, stop or fault (with MotionStopped's braking figures)
        self.last_error: Exception | None = None
        #: the start of the plan tracked last (its replay starts there)
        self.confirmed_start: NDArray[np.float64] | None = None

    @property
    def dt(self) -> float:
        """Sample time of trajectories and profiles."""
        return self.driver.dt

    @property
    def position_limits(self) -> NDArray[np.float64] | None:
        """``(7, 2)`` joint limits the teaching loop keeps ``tau_D`` inside (the robot's)."""
        return self.driver.position_limits

    @property
    def joints(self) -> tuple[str, ...]:
        """The FR3's joint names (for messages about the limits)."""
        return FR3_JOINTS

    def track(self, tau_desired: Trajectory) -> Execution:
        """Show the plan, wait for the confirm, rehearse a context's first run slowly, track."""
        context = self._confirm(tau_desired)
        fraction = 1.0 if context is None else self.safety.ramp.fraction(context)
        start = tau_desired.positions[0]
        if fraction < 1.0:
            self._rehearse(tau_desired, fraction)
            self._return_to(start)
        execution = self._move(self.driver.track, tau_desired)
        self.confirmed_start = start.copy()
        if context is not None:
            self.safety.ramp.completed(context)
        return execution

    def replay(self, commands: CommandProfile, teacher: Teacher | None = None) -> Execution:
        """Replay ``u_R`` while the person pushes (the robot checks stop and deadman)."""
        if self.confirmed_start is not None:
            self._return_to(self.confirmed_start)
        return self._move(self.driver.replay, commands, teacher)

    def _return_to(self, start: NDArray[np.float64]) -> None:
        """Back to a confirmed plan's start, slowly, if the arm is beyond the alignment bound.

        A plan that moves further than the bound ends there; its replay (and, after a rehearsal,
        its full-speed track) starts from the start again. The robot would refuse that approach
        as misaligned; the person confirmed the plan, so the arm goes back at Move to start's
        speed, under every per-cycle check and the deadman.
        """
        if self.max_approach is None:
            return
        if float(self._guard(self.driver.alignment, start)) <= self.max_approach:
            return
        manager = self.manager
        phase = None if manager is None else manager.status()["phase"]
        if manager is not None:
            manager.announce("moving")
        self._move(self.driver.move_to_start, start)
        if manager is not None:
            manager.announce(phase)  # back to what the way back interrupted

    # -- the plan --------------------------------------------------------------------------------
    def plan_message(self, tau: Trajectory, context=None) -> dict:
        """What the page shows while it waits for the confirm (a ``plan`` message)."""
        start = tau.positions[0]
        distance = float(self.driver.alignment(start))
        fraction = 1.0 if context is None else self.safety.ramp.fraction(context)
        aligned = self.max_approach is None or distance <= self.max_approach
        return {"type": "plan", "start_distance": distance, "max_approach": self.max_approach,
                "aligned": aligned, "speed": fraction, "rehearsal": fraction < 1.0,
                "duration": (tau.n_steps - 1) * tau.dt,
                "rehearsal_duration": (tau.n_steps - 1) * tau.dt / fraction}

    def _confirm(self, tau: Trajectory):
        manager = self.manager
        if manager is None:
            return None
        self.plan = tau
        try:
            while True:
                context = manager.active_context()
                manager.publish(self._guard(self.plan_message, tau, context))
                context = manager.await_confirm()
                info = self._guard(self.plan_message, tau, context)
                if info["aligned"]:
                    return context
                manager.publish({"type": "error", "message": (
                    f"the arm is {info['start_distance']:.2f} rad from the plan's start, more "
                    f"than {self.max_approach:.2f} rad: press Move to start (hold the deadman), "
                    "then confirm again")})
        finally:
            self.plan = None

    def _rehearse(self, tau: Trajectory, fraction: float) -> None:
        manager = self.manager
        manager.announce("rehearsing")
        slow = time_scaled(tau, fraction)
        execution = self._move(self.driver.track, slow)
        if isinstance(self.driver, SimulatedFR3):  # a simulated track is shown afterwards
            manager.play_back(execution)
        manager.announce("tracking")

    def _move(self, call, *args):
        """A motion through :meth:`_guard`; once one ran to its end, the banner has done its job."""
        out = self._guard(call, *args)
        self.safety.clear_banner()
        return out

    def _guard(self, call, *args):
        """``call(*args)``; a refusal, stop or fault also goes to the page's banner."""
        try:
            out = call(*args)
        except (RobotError, SafetyError) as exc:
            self.last_error = exc
            self._note(exc)
            raise
        return out

    def _note(self, exc: Exception) -> None:
        """Show a refusal, stop or fault in the page's banner."""
        # Recover lowers a latched stop (STOP); a deadman trip is lowered by the next press
        stop = self.safety.stop
        latched = stop.is_set and not stop.reason.startswith("deadman:")
        if isinstance(exc, RobotConnectionError):
            self.safety.note("error", f"connection: {exc}")
        elif isinstance(exc, RobotError):
            self.safety.note("error", str(exc), recover=True)
        elif isinstance(exc, MotionStopped):
            self.safety.note("warning", f"stopped: {exc}", recover=latched)
        else:
            self.safety.note("warning", f"refused: {exc}", recover=latched)

    # -- the robot commands (teaching thread, while the app waits) -----------------------------
    def command(self, kind: str) -> str | None:
        """Carry out ``recover`` or ``move_to_start``; returns an error text for the page."""
        try:
            if kind == "recover":
                self._recover()
            elif kind == "move_to_start":
                self._move_to_start()
            else:
                return f"unknown robot command {kind!r}; valid: recover, move_to_start"
        except (RobotError, SafetyError) as exc:
            return f"{kind.replace('_', ' ')}: {exc}"
        return None

    def _recover(self) -> None:
        status = self._guard(self.driver.status)
        if not status.ready:
            self._guard(self.driver.recover)
            status = self._guard(self.driver.status)
        self.safety.stop.clear()
        if status.ready:
            self.safety.clear_banner()
        else:
            self.safety.note("error", status.message, recover=True)

    def _move_to_start(self) -> None:
        plan = self.plan
        target = self.start if plan is None else plan.positions[0]
        self._move(self.driver.move_to_start, target)
        if plan is not None and self.manager is not None:
            self.manager.publish(self._guard(self.plan_message, plan,
                                             self.manager.active_context()))

    def refusal(self) -> str | None:
        """Why the robot's state would refuse a motion now (shown in the banner), or ``None``."""
        refusal = self.driver.refusal()
        if refusal is not None:
            self.safety.note("error", refusal, recover=True)
        return refusal

    def check_robot(self) -> None:
        """Connect and read the robot's state: an error state or no answer goes to the banner."""
        try:
            status = self._guard(self.driver.status)
        except (RobotError, ImportError) as exc:
            if isinstance(exc, ImportError):
                self.safety.note("error", str(exc))
            return
        if not status.ready:
            self.safety.note("error", status.message, recover=True)


class _Streamer(threading.Thread):
    """Sends the Franka's live state to the page while it moves; the safety state on change."""

    def __init__(self, scene: FrankaScene):
        super().__init__(name="incremp-franka-stream", daemon=True)
        self.scene = scene
        self.closed = threading.Event()
        self._idle_at = self._sent_at = 0.0
        self._idle_q: NDArray[np.float64] | None = None
        #: the latest state read between motions (``None`` before the first read)
        self.last = None

    def run(self) -> None:
        period = 1.0 / STREAM_RATE
        manager = self.scene.robot.manager
        while not manager.running and not self.closed.wait(period):
            pass  # the console starts the teaching thread once it serves
        if isinstance(self.scene.robot.driver, RealFranka):
            self.scene.robot.check_robot()  # a robot in an error state shows in the banner
        while not self.closed.wait(period):
            try:
                self.scene.safety.changed()
                self._stream()
            except Exception:  # the page must not take the robot down: try again next time
                time.sleep(0.1)

    def _stream(self) -> None:
        scene = self.scene
        manager = scene.robot.manager
        if manager is None:
            return
        live = scene.robot.driver.live_state(max_age=0.05)
        if live is None or live.phase == "idle":
            self._idle(manager, live)
            return
        manager.publish(scene.live_message(live), droppable=True)

    def _idle(self, manager, live) -> None:
        """Between motions: the measured pose (a few times a second, only when it changed)."""
        now = time.monotonic()
        if live is None or now - self._idle_at < IDLE_PERIOD:
            return
        self._idle_at = now
        self.last = live  # a newly connected page draws the arm where it is
        same = self._idle_q is not None and np.max(np.abs(live.q - self._idle_q)) < 1e-4
        if same and now - self._sent_at < 1.0:  # unchanged: once a second (for new pages)
            return
        self._idle_q, self._sent_at = live.q, now
        manager.publish({"type": "robot", **self.scene.pose_message(live.q, live.ee),
                         "force": rounded(live.external_force)}, droppable=True)


class FrankaScene(ArmScene):
    """Teach an FR3 (real, or simulated in MuJoCo) to reach target points with its hand.

    Args:
        host: the robot's FCI address (``franka``), or ``None`` for the simulated FR3.
        duration: length of a movement (s).
        bounds: ``(3, 2)`` target box (m, base frame); default: the hand's start
            ± :data:`DEFAULT_REACH`.
        radius: the target counts as reached within this distance (m).
        first_speed: speed fraction of the rehearsal of each context's first run.
        deadman_timeout: the deadman's heartbeat timeout (s).
        max_approach: the alignment bound (rad).
        push_threshold: a real push counts where the force estimate exceeds this (N).
        limits: the Franka's :class:`~incremp.teaching.safety.SafetyLimits` (default
            :func:`~incremp.robots.franka.fr3_limits`).
        push: a simulated person pushing the Franka during replays (tests on franky-sim).
        robot_options: more keyword arguments of :class:`FrankaRobot`.
        stiffness: the mouse spring of the simulated FR3 (as for the arm scene).
        max_force: the largest mouse force on the simulated FR3 (N).
    """

    name = "franka"
    page = "arm"
    context_names = ("x", "y", "z")
    #: corrections projected on the basis: an abrupt push would otherwise put kinks into tau_D
    #: that exceed the FR3's acceleration limit (10 rad/s^2)
    smooth_updates = True

    def __init__(self, host: str | None = None, *, duration: float = 3.0,
                 bounds: ArrayLike | None = None, radius: float = 0.03,
                 first_speed: float = 0.25, deadman_timeout: float = 0.08,
                 max_approach: float | None = 1.0, push_threshold: float | None = 3.0,
                 limits=None, push: Teacher | None = None,
                 robot_options: dict | None = None, stiffness: float | None = ARM_STIFFNESS,
                 max_force: float = DEFAULT_MAX_FORCE):
        from incremp import suite

        if host is None:
            self.name = "fr3-sim"
        options = fr3_mujoco_options(control_period=CONSOLE_DT)
        start = default_start()
        if bounds is None:
            bounds = self._default_bounds(options, start)
        scenario = suite.load_mujoco(FR3_MJCF, context_bounds=bounds, duration=duration,
                                     radius=radius, **options)
        self._setup(scenario, stiffness, max_force, "hold")
        self.sim = self.robot
        self.safety = SafetyPanel(deadman_timeout=deadman_timeout, first_speed=first_speed)
        if host is None:
            driver = SimulatedFR3(self.sim, self.safety)
        else:
            franka = FrankaRobot(host, dt=CONSOLE_DT, limits=limits or fr3_limits(),
                                 deadman=self.safety.deadman, max_approach=max_approach,
                                 push_threshold=push_threshold, **(robot_options or {}))
            driver = RealFranka(franka, push)
        self.robot = ConsoleRobot(driver, self.safety, start, max_approach=max_approach)
        self._streamer: _Streamer | None = None

    @staticmethod
    def _default_bounds(options: dict, start: NDArray[np.float64]) -> NDArray[np.float64]:
        import mujoco

        model = mujoco.MjModel.from_xml_path(str(FR3_MJCF))
        data = mujoco.MjData(model)
        data.qpos[:7] = start
        mujoco.mj_kinematics(model, data)
        p = data.site_xpos[model.site(options["site"]).id]
        reach = np.asarray(DEFAULT_REACH)
        return np.stack([p - reach, p + reach], axis=1)

    # -- the console's hooks -----------------------------------------------------------------
    def attach(self, manager) -> None:
        """Called by the :class:`~incremp.web.manager.TeachingManager` that serves this scene."""
        self.robot.manager = manager
        self.safety.publish = lambda *a, **k: manager.publish(*a, **k)
        # everything made so far (modules, the models, the scene) lives as long as the console:
        # out of the cyclic collector, whose full passes over it stalled every thread for
        # 30-80 ms (100-1000 ms under load), longer than the deadman's 80 ms heartbeat timeout
        gc.collect()
        gc.freeze()
        if self._streamer is None:
            self._streamer = _Streamer(self)
            self._streamer.start()

    def robot_command(self, kind: str) -> str | None:
        """``recover`` / ``move_to_start`` from the page (the teaching thread runs it)."""
        return self.robot.command(kind)

    def resume_refusal(self) -> str | None:
        """Why a stopped context may not be resumed now, or ``None``.

        Whatever would refuse its next motion is said here, before its plan is shown: a
        latched Stop (a deadman trip is lowered by the next press; a Stop stays latched until
        Recover), and the robot's own state (a reflex, an error, a user stop, no connection;
        :meth:`ConsoleRobot.refusal`), which also goes to the banner with its Recover button.
        """
        stop = self.safety.stop
        if stop.is_set and not stop.reason.startswith("deadman:"):
            return f"the stop is latched ({stop.reason}): press Recover first, then Resume"
        refusal = self.robot.refusal()
        if refusal is not None:
            return f"the robot would refuse to move: {refusal}; then Resume"
        return None

    def close(self) -> None:
        """Stop the streaming thread and the deadman's watchdog; drop the robot's connection.

        (A Franka, like franky-sim, serves one client at a time: franky closes the connection
        when its robot object is collected.)
        """
        if self._streamer is not None:
            self._streamer.closed.set()
            self._streamer.join(timeout=2.0)
        self.safety.close()
        if isinstance(self.robot.driver, RealFranka):
            self.robot.driver.robot.close()
        gc.unfreeze()  # collectable again (a process may serve another console next)

    # -- drawing ---------------------------------------------------------------------------------
    def info(self) -> dict:
        """The FR3's geometry, the target box, the hand's start, the safety settings."""
        from incremp.web.geometry import scene_geometry

        q0 = self.sim.initial_positions
        real = isinstance(self.robot.driver, RealFranka)
        last = None if self._streamer is None else self._streamer.last
        here = self.pose_message(last.q, last.ee) if last is not None else {
            "points": self._points(q0, self.sim.initial_point), "poses": self._poses(q0)}
        return {
            "robot": self.name, "input": "push" if real else "drag",
            "context_names": list(self.context_names),
            "context_range": self.task.context_bounds.tolist(),
            "ball_radius": min(0.02, self.task.radius), "success_distance": self.task.radius,
            "spots": [], "boxes": [],
            "rest": here["points"], "rest_poses": here["poses"],
            "geometry": scene_geometry(self._model, self._kinematics(q0)),
            "grab_body": "" if real else self._model.body(self.law.body).name,
            "drag": self.law.describe(), "replay": self.replay_mode, "pose_stride": 2,
            "dt": self.sim.dt, "n_steps": self.n_steps,
            "safety": {**self.safety.state(), "max_approach": self.robot.max_approach,
                       "real": real},
        }

    def score(self, execution: Execution, context) -> dict:
        """``{"distance": closest approach to the target (m), "success": bool}``."""
        s = self.task.score(context, execution)
        return {"distance": s.value, "success": bool(s.success)}

    def ball(self, context) -> NDArray[np.float64]:
        """The target point itself."""
        return self.task.target(context)

    def pose_message(self, q, ee) -> dict:
        """The arm's points, hand and body poses at measured joint positions ``q``."""
        return {"points": self._points(q, ee), "ee": rounded(ee), "poses": self._poses(q)}

    def live_message(self, live) -> dict:
        """A ``step`` message from a :class:`~incremp.robots.franka.LiveState`."""
        decimation = int(round(self.sim.dt / 0.001))
        force = np.asarray(live.external_force) + np.asarray(live.push)
        return {"type": "step", "phase": PAGE_PHASES.get(live.phase, live.phase),
                "k": max(0, int(live.step)) // decimation, "t": max(0, int(live.step)) * 0.001,
                **self.pose_message(live.q, live.ee), "q": rounded(live.q),
                "force": rounded(force), "input": rounded(force)}
