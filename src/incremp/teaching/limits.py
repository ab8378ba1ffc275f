"""Keep a desired trajectory ``tau_D`` inside the robot's joint position limits.

Eq. 1 (``tau_D += alpha (tau_HR - tau_R)``) follows the person's push wherever it went: a push
that folds a joint to its mechanical stop gives a ``tau_D`` past the joint's limit, which the
robot then refuses to track (:class:`~incremp.errors.SafetyError`). The teaching loop therefore
projects ``tau_D`` into the robot's position limits (already shrunk by the robot's safety margin,
see :func:`robot_position_limits`) after eq. 1 and before the next track.

**The projection is smooth.** A hard clip ``min(tau_D, upper)`` puts a kink where it starts
biting, and the arm's tracking controller follows the kink (an acceleration spike). Instead, per
joint, the excess ``e(t) = max(tau_D(t) - upper, 0)`` is covered by a smooth correction ``c(t)``:
``e`` is dilated by a running maximum over ``+-h`` steps and then averaged with a normalized Hann
window of the same half-width ``h``. Every average at ``t`` is over values that each include
``e(t)``, so ``c(t) >= e(t)`` and ``tau_D - c`` lies inside the limit; ``c`` is zero further than
``2 h`` steps from any excess, and as smooth as the Hann window (continuous first derivative).
The same for the lower limit. A last clip guards against rounding (and joints whose range is
narrower than the correction); samples where no correction applies are returned bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import convolve1d, maximum_filter1d
from scipy.signal.windows import hann

from incremp.errors import ShapeError

#: Default half-width (s) of the smooth correction (0.1 s: 10 samples at 100 Hz).
SMOOTHING_TIME = 0.1


@dataclass(frozen=True)
class LimitProjection:
    """How much a projection into the joint position limits changed ``tau_D``.

    Attributes:
        max_excess: the largest distance (rad, or the joint's unit) by which ``tau_D`` lay
            outside the limits before the projection.
        max_change: the largest change the (smooth) projection made; at least ``max_excess``.
        joints: indices of the joints that lay outside their limits.
        excess: ``(n_dims,)`` per joint, the largest excess (0 for joints inside).
        steps: the time steps at which some joint lay outside its limits.
        limits: ``(n_dims, 2)`` the limits projected into (margins included).
        names: the joints' names (the robot's ``joints``), or ``None``.
    """

    max_excess: float
    max_change: float
    joints: tuple[int, ...]
    excess: tuple[float, ...]
    steps: tuple[int, ...]
    limits: tuple[tuple[float, float], ...]
    names: tuple[str, ...] | None = None

    def describe(self, names: tuple[str, ...] | list[str] | None = None) -> str:
        """A sentence for a person, e.g. "the plan was kept 0.012 rad inside the elbow limit".

        Args:
            names: the joints' names (default: :attr:`names`, else "joint 2", ...).
        """
        names = self.names if names is None else names
        which = [names[j] if names is not None and j < len(names) else f"joint {j}"
                 for j in self.joints]
        what = " and ".join(which) if len(which) <= 2 else ", ".join(which)
        limit = "limit" if len(which) == 1 else "limits"
        first, last = self.steps[0], self.steps[-1]
        span = f"step {first}" if first == last else f"steps {first}-{last}"
        return (f"the plan was kept {self.max_excess:.3g} rad inside the {what} {limit} "
                f"({span}): the push went past it")

    def to_dict(self, names: tuple[str, ...] | list[str] | None = None) -> dict:
        """A JSON-ready summary (for the console and the store)."""
        names = self.names if names is None else names
        return {
            "max_excess": self.max_excess,
            "max_change": self.max_change,
            "joints": list(self.joints),
            "joint_names": None if names is None else [names[j] for j in self.joints],
            "first_step": self.steps[0],
            "last_step": self.steps[-1],
            "n_steps": len(self.steps),
            "text": self.describe(names),
        }


def check_limits(limits: ArrayLike, n_dims: int) -> NDArray[np.float64]:
    """``limits`` as an ``(n_dims, 2)`` float array with ``low < high`` (``inf`` allowed)."""
    lim = np.array(limits, dtype=float)
    if lim.shape != (n_dims, 2):
        raise ShapeError(f"position limits must have shape ({n_dims}, 2), got {lim.shape}")
    if np.isnan(lim).any() or np.any(lim[:, 0] >= lim[:, 1]):
        raise ValueError(f"position limits need low < high per joint, got {lim.tolist()}")
    return lim


def robot_position_limits(robot: object, n_dims: int) -> NDArray[np.float64] | None:
    """The robot's optional ``position_limits`` (``(n_dims, 2)``, margins included), or ``None``.

    A robot that has none (the particle) or returns ``None`` is never projected.
    """
    lim = getattr(robot, "position_limits", None)
    if lim is None:
        return None
    return check_limits(lim, n_dims)


def _kernel(half: int) -> NDArray[np.float64]:
    w = hann(2 * half + 3)[1:-1]  # 2 half + 1 positive weights, zero just outside
    return w / w.sum()


def _cover(excess: NDArray[np.float64], half: int) -> NDArray[np.float64]:
    """A smooth ``c >= excess`` (per column): running max over ``+-half``, then a Hann average."""
    dilated = maximum_filter1d(excess, size=2 * half + 1, axis=0, mode="nearest")
    return convolve1d(dilated, _kernel(half), axis=0, mode="nearest")


def project_into_limits(
    positions: ArrayLike,
    limits: ArrayLike,
    *,
    dt: float,
    smoothing_time: float = SMOOTHING_TIME,
    names: tuple[str, ...] | None = None,
) -> tuple[NDArray[np.float64], LimitProjection | None]:
    """``positions`` moved smoothly inside ``limits`` (see the module doc).

    Args:
        positions: ``(n_steps, n_dims)`` a desired trajectory.
        limits: ``(n_dims, 2)`` ``[low, high]`` per joint (``inf`` for none).
        dt: time step of ``positions`` (s).
        smoothing_time: half-width of the correction (s); 0 gives a hard clip.
        names: the joints' names, kept on the report.

    Returns:
        The projected positions (``positions`` itself, unchanged, when it lies inside) and a
        :class:`LimitProjection`, or ``None`` if nothing lay outside.
    """
    q = np.asarray(positions, dtype=float)
    if q.ndim != 2:
        raise ShapeError(f"positions must be (n_steps, n_dims), got shape {q.shape}")
    lim = check_limits(limits, q.shape[1])
    lo, hi = lim[:, 0], lim[:, 1]
    over = np.maximum(q - hi, 0.0)
    under = np.maximum(lo - q, 0.0)
    excess = np.maximum(over, under)
    if not np.any(excess > 0):
        return q, None
    half = max(0, int(round(float(smoothing_time) / float(dt))))
    c_over, c_under = (_cover(e, half) if half else e for e in (over, under))
    # (a point outside is always moved: the cover of a denormal excess can round to 0)
    moved = (c_over > 0) | (c_under > 0) | (excess > 0)
    out = np.where(moved, np.clip(q - c_over + c_under, lo, hi), q)
    per_joint = excess.max(axis=0)
    report = LimitProjection(
        max_excess=float(per_joint.max()),
        max_change=float(np.abs(out - q).max()),
        joints=tuple(int(j) for j in np.flatnonzero(per_joint > 0)),
        excess=tuple(float(e) for e in per_joint),
        steps=tuple(int(k) for k in np.flatnonzero((excess > 0).any(axis=1))),
        limits=tuple((float(a), float(b)) for a, b in lim),
        names=None if names is None else tuple(str(n) for n in names),
    )
    return out, report
