"""Errors raised by incremp.

Every error names the bad value and what was expected. Errors about array contents or shapes
subclass :class:`ValueError` so that generic callers can still catch them.
"""

from __future__ import annotations

from collections.abc import Iterable


def printable(text: object) -> str:
    r"""``text`` with every non-printable character escaped (``\x1b``, ``\u202e``, ...).

    Names come from files, scenes and stores that someone else wrote; in an error printed raw, a
    terminal escape sequence would drive the user's terminal.
    """
    return "".join(
        ch if ch.isprintable() else ch.encode("unicode_escape").decode("ascii") for ch in str(text)
    )


class IncrempError(Exception):
    """Base class of every error raised by incremp."""


class ExtrapolationWarning(UserWarning):
    """A prediction was asked for far beyond the taught contexts (see ``NOVELTY_WARN``)."""


class ShapeError(IncrempError, ValueError):
    """An array has the wrong shape (the message gives the shape expected and the one received)."""


class NonFiniteError(IncrempError, ValueError):
    """An array holds NaN or inf where finite numbers are required."""


class NotFittedError(IncrempError, ValueError):
    """A model was asked to predict before it has a prior or any data."""


class UnknownNameError(IncrempError, KeyError):
    """A name (joint, site, task, skill, ...) is not one of the valid choices."""

    def __init__(self, kind: str, name: object, choices: Iterable[str]):
        self.kind = kind
        self.name = name
        self.choices = sorted(str(c) for c in choices)
        shown = ", ".join(printable(c) for c in self.choices) or "(none)"
        super().__init__(
            f"unknown {printable(kind)} {printable(repr(name))}; valid choices: {shown}"
        )

    def __str__(self) -> str:  # KeyError would otherwise quote the whole message
        return self.args[0]


class SingularContextError(NotFittedError):
    """``Sigma_cc + J`` is singular, or a context coordinate barely varied (without a prior).

    A :class:`NotFittedError`: the model cannot condition on a context yet.
    """


class ModelFileError(IncrempError, ValueError):
    """A model file is truncated, foreign, or from an unsupported schema version."""


class StoreError(IncrempError):
    """The skill store cannot be opened or is inconsistent."""


class SafetyError(IncrempError):
    """A motion was refused before (or stopped while) it was sent to a robot.

    Attributes:
        limit: which limit was violated (e.g. ``"joint position"``).
        step: the time step at which it was violated.
        excess: by how much.
    """

    def __init__(self, message: str, *, limit: str = "", step: int = -1, excess: float = 0.0):
        super().__init__(message)
        self.limit = limit
        self.step = step
        self.excess = excess


class ContextOutOfBoundsError(IncrempError, ValueError):
    """A context lies outside the bounds of its task (the message names the bounds).

    Attributes:
        context: the refused context.
        bounds: ``(n_context, 2)`` the task's ``[low, high]`` per context entry.
    """

    def __init__(self, message: str, *, context=None, bounds=None):
        super().__init__(message)
        self.context = context
        self.bounds = bounds


class SimulationError(IncrempError):
    """A simulation diverged or produced non-finite values."""


class ProtocolError(IncrempError, ValueError):
    """A browser sent a message that is not valid; the text says what was expected."""


class TeachingStopped(IncrempError):
    """Raised inside the console's teaching thread when the server shuts down (not a failure)."""


def check_finite(name: str, array) -> None:
    """Raise :class:`NonFiniteError` naming ``name`` if ``array`` holds NaN or inf."""
    import numpy as np

    a = np.asarray(array)
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))
        where = tuple(int(i) for i in bad[0]) if a.ndim else ()
        raise NonFiniteError(
            f"{name} must be finite; found {a[where] if a.ndim else a} at index {where} "
            f"({len(bad)} non-finite value(s))"
        )


class ConventionError(IncrempError, ValueError):
    """A command profile was recorded under another torque convention than the robot replays."""


class MotionStopped(SafetyError):
    """A running motion was stopped by a monitor, the stop signal or the deadman.

    Attributes:
        partial: the ``incremp.teaching.protocols.Execution`` recorded before the stop
            (``None`` if fewer than two steps were recorded).
    """

    def __init__(
        self,
        message: str,
        *,
        limit: str = "",
        step: int = -1,
        excess: float = 0.0,
        partial: object | None = None,
    ):
        super().__init__(message, limit=limit, step=step, excess=excess)
        self.partial = partial


class RobotError(IncrempError):
    """A robot could not run a motion, or a motion ended abnormally.

    Attributes:
        partial: the ``incremp.teaching.protocols.Execution`` recorded before the failure
            (``None`` if the motion never started or fewer than two steps were recorded).
    """

    def __init__(self, message: str, *, partial: object | None = None):
        super().__init__(message)
        self.partial = partial


class RobotConnectionError(RobotError, ConnectionError):
    """The connection to the robot was refused, or lost while a motion ran."""


class RobotFaultError(RobotError):
    """The robot is in (or went into) a reflex, user-stop or error state.

    Attributes:
        mode: the robot's mode when the error was raised (e.g. ``"Reflex"``).
        errors: the robot's active error flags, as text.
    """

    def __init__(
        self, message: str, *, mode: str = "", errors: str = "", partial: object | None = None
    ):
        super().__init__(message, partial=partial)
        self.mode = mode
        self.errors = errors
