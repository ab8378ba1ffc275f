"""The messages a browser may send over the teaching websocket, and their validation (msgspec).

Every message is one JSON object with a ``"type"``:

======================  =========================================================================
``{"type": "key", "key": "ArrowUp"|"ArrowDown", "down": bool, "id": int}``
                        a key went down or up (the page ignores auto-repeat); ``id`` numbers the
                        inputs so the page can measure when the server applied one.
``{"type": "drag", "target": [x, y, z] | null, "id": int, "body": str, "grab": [x, y, z]}``
                        where the mouse holds the robot (``null``: let go). ``body`` and ``grab``
                        (optional) name the grabbed body and the grab point on it in that
                        body's frame (MuJoCo's ``mjvPerturb.localpos``; the 3D page sends it).
``{"type": "run", "context": [...]}``
                        start teaching ``context`` (between contexts) or run the next refinement
                        iteration of the current one (``context`` optional then).
``{"type": "accept"}``  stop refining and update the model with the current ``tau_D``.
``{"type": "undo"}``    take the last accepted context out of the model.
``{"type": "discard"}`` end the current context without updating the model and teach it again
                        from the model's guess (nothing is committed).
``{"type": "merge"}``   after an accept refused because the skill changed meanwhile (the server
                        sent ``merge_offer``): add that demonstration to the current model, as
                        ``incremp skills accept NAME --demo ID`` does.
``{"type": "keep"}``    leave it aside instead (incomplete in the store, nothing committed).
``{"type": "preview", "context": [...]}``
                        the model's prediction and novelty for a context (no teaching).
``{"type": "random"}``  a random context drawn by the server, previewed.
``{"type": "ping", "t": float}``
                        answered with ``{"type": "pong", "t": t}`` (round-trip time).
======================  =========================================================================

A robot console (``incremp teach franka`` / ``fr3-sim``) also takes:

======================  =========================================================================
``{"type": "deadman", "down": bool}``
                        the hold-to-teach key (Space) or button went down or up (controller only).
``{"type": "heartbeat"}``
                        sent every 20 ms while the deadman is held; without it the server's
                        watchdog stops the robot.
``{"type": "stop"}``    stop the robot now, in any phase (from any browser, viewers included);
                        latched until ``recover``.
``{"type": "confirm"}`` move: run the plan shown (the robot waits for it before every track).
``{"type": "cancel"}``  do not run the plan shown: the context ends, nothing moved (also: end
                        a context that waits after a stopped motion).
``{"type": "recover"}`` clear the stop and the robot's error state (franky's error recovery).
``{"type": "move_to_start"}``
                        move the arm slowly to the plan's (or the skill's) start.
======================  =========================================================================

Validation is msgspec's (typed structs, one per message, tagged by ``"type"``; unknown fields
refused). A message that is not JSON, too large, nested too deeply, of an unknown type or with a
bad field raises :class:`ProtocolError`, whose text is sent back to the browser as
``{"type": "error", ...}``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import msgspec
import numpy as np
from numpy.typing import NDArray

from incremp.errors import ProtocolError  # ProtocolError re-exported here

#: The largest message accepted, in characters.
MAX_MESSAGE_CHARS = 4096
#: Message types a browser may send.
MESSAGE_TYPES = ("key", "drag", "run", "accept", "undo", "discard", "preview", "random", "ping",
                 "deadman", "heartbeat", "stop", "confirm", "cancel", "recover", "move_to_start",
                 "merge", "keep")
#: Keys the particle page sends.
KEYS = ("ArrowUp", "ArrowDown")
#: Message types that change the teaching state (only the controlling browser may send them).
COMMANDS = ("run", "accept", "undo", "discard", "confirm", "cancel", "recover", "move_to_start",
            "merge", "keep")
#: Commands about the robot itself, carried out whenever the app waits (a robot console's).
ROBOT_COMMANDS = ("recover", "move_to_start")
#: Safety messages handled at once by the server, never queued (a robot console's).
SAFETY_MESSAGES = ("deadman", "heartbeat", "stop")




class _Base(msgspec.Struct, tag_field="type", forbid_unknown_fields=True, frozen=True):
    pass


class _Key(_Base, tag="key"):
    key: Literal["ArrowUp", "ArrowDown"]
    down: bool
    id: int = 0


class _Drag(_Base, tag="drag"):
    target: list[float] | None
    id: int = 0
    body: str | None = None
    grab: list[float] | None = None


class _Run(_Base, tag="run"):
    context: list[float] | None = None


class _Preview(_Base, tag="preview"):
    context: list[float]


class _Ping(_Base, tag="ping"):
    t: float = 0.0


class _Accept(_Base, tag="accept"):
    pass


class _Undo(_Base, tag="undo"):
    pass


class _Random(_Base, tag="random"):
    pass


class _Discard(_Base, tag="discard"):
    pass


class _Merge(_Base, tag="merge"):
    pass


class _Keep(_Base, tag="keep"):
    pass


class _Deadman(_Base, tag="deadman"):
    down: bool


class _Heartbeat(_Base, tag="heartbeat"):
    pass


class _Stop(_Base, tag="stop"):
    pass


class _Confirm(_Base, tag="confirm"):
    pass


class _Cancel(_Base, tag="cancel"):
    pass


class _Recover(_Base, tag="recover"):
    pass


class _MoveToStart(_Base, tag="move_to_start"):
    pass


_DECODER = msgspec.json.Decoder(_Key | _Drag | _Run | _Preview | _Ping | _Accept | _Undo | _Random
                                   | _Discard | _Deadman | _Heartbeat | _Stop | _Confirm
                                   | _Cancel | _Recover | _MoveToStart | _Merge | _Keep)

#: What each message must look like (quoted in error messages).
SHAPES = {
    "key": '{"type": "key", "key": "ArrowUp"|"ArrowDown", "down": true|false, "id": n}',
    "drag": '{"type": "drag", "target": [x, y, z] | null, "id": n}',
    "run": '{"type": "run", "context": [numbers]}',
    "preview": '{"type": "preview", "context": [numbers]}',
    "ping": '{"type": "ping", "t": number}',
    "deadman": '{"type": "deadman", "down": true|false}',
}


@dataclass(frozen=True)
class ClientMessage:
    """One validated message from a browser.

    Attributes:
        type: one of :data:`MESSAGE_TYPES`.
        key: for ``key``: one of :data:`KEYS`.
        down: for ``key``: pressed (True) or released.
        target: for ``drag``: ``(3,)`` world position, or ``None`` (released).
        context: for ``run`` / ``preview``: the context, or ``None``.
        id: the input's sequence number (``key``/``drag``), 0 if not given.
        t: for ``ping``: the browser's timestamp, echoed back.
        body: for ``drag``: the grabbed body's name, if the page names one.
        grab: for ``drag``: ``(3,)`` the grab point in the grabbed body's frame, if given.
    """

    type: str
    key: str | None = None
    down: bool = False
    target: NDArray[np.float64] | None = None
    context: NDArray[np.float64] | None = None
    id: int = 0
    t: float = 0.0
    body: str | None = None
    grab: NDArray[np.float64] | None = None


def _vector(values: list[float] | None, what: str, length: int) -> NDArray[np.float64] | None:
    if values is None:
        return None
    if len(values) != length:
        raise ProtocolError(f"{what} must have {length} numbers, got {len(values)}")
    a = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ProtocolError(f"{what} must hold finite numbers, got {values!r}")
    return a


def _decode(text: str | bytes):
    if len(text) > MAX_MESSAGE_CHARS:
        raise ProtocolError(f"message of {len(text)} characters is longer than {MAX_MESSAGE_CHARS}")
    if isinstance(text, bytes):
        try:
            text.decode("utf-8")
        except UnicodeDecodeError:
            raise ProtocolError("messages must be UTF-8 JSON text") from None
    try:
        return _DECODER.decode(text)
    except msgspec.ValidationError as exc:
        raise ProtocolError(_explain(str(exc), text)) from None
    except msgspec.DecodeError as exc:
        raise ProtocolError(f"message is not JSON ({exc})") from None
    except RecursionError:
        raise ProtocolError("message is nested too deeply (a message is one flat JSON object)") \
            from None


class _TypeOnly(msgspec.Struct):
    type: str = ""


def _shape_of(text: str | bytes) -> str:
    """The expected shape of the message ``text`` claims to be (error path only)."""
    try:
        kind = msgspec.json.decode(text, type=_TypeOnly).type
    except (msgspec.MsgspecError, RecursionError):
        kind = ""
    if kind in SHAPES:
        return SHAPES[kind]
    return f'{{"type": "{kind}"}}' if kind in MESSAGE_TYPES else "a JSON object with a 'type'"


def _explain(error: str, text: str | bytes) -> str:
    """The validation error of msgspec with the valid choices added where it helps."""
    if "`$.type`" in error or "missing required field `type`" in error:
        return f"unknown message type ({error}); valid: {', '.join(MESSAGE_TYPES)}"
    if "`$.key`" in error:
        return f"unknown key ({error}); valid: {', '.join(KEYS)}"
    if "`$.id`" in error:
        return f"'id' must be a non-negative integer ({error})"
    return f"{error}; expected {_shape_of(text)}"


def parse_message(text: str | bytes, *, n_context: int) -> ClientMessage:
    """Validate one websocket message.

    Args:
        text: the raw message.
        n_context: the context dimension of the skill being taught.

    Returns:
        The parsed message.

    Raises:
        ProtocolError: the message is not valid (the text says why and what is expected).
    """
    msg = _decode(text)
    kind = type(msg).__struct_config__.tag
    if isinstance(msg, _Key):
        return ClientMessage("key", key=msg.key, down=msg.down, id=_check_id(msg.id))
    if isinstance(msg, _Drag):
        return ClientMessage("drag", target=_vector(msg.target, "'target'", 3),
                             id=_check_id(msg.id), body=msg.body,
                             grab=_vector(msg.grab, "'grab'", 3))
    if isinstance(msg, _Run | _Preview):
        return ClientMessage(kind, context=_vector(msg.context, "'context'", n_context))
    if isinstance(msg, _Deadman):
        return ClientMessage("deadman", down=msg.down)
    if isinstance(msg, _Ping):
        if not math.isfinite(msg.t):
            raise ProtocolError(f"'t' must be finite, got {msg.t!r}")
        return ClientMessage("ping", t=msg.t)
    return ClientMessage(kind)


def _check_id(value: int) -> int:
    if not 0 <= value <= 2**53:
        raise ProtocolError(f"'id' must be an integer in 0..2**53, got {value}")
    return value
