"""Normalized Gaussian basis functions over the phase of a movement (eqs. 2-3).

A trajectory of ``T`` samples is mapped to the phase ``z = linspace(0, 1, T)`` (the movement is
sampled uniformly from its start ``z = 0`` to its end ``z = 1``), and each degree of freedom is a
weighted sum of ``N`` normalized Gaussians

    phi_n(z) = exp(-(z - c_n)^2 / (2 h^2)),      psi_n(z) = phi_n(z) / sum_m phi_m(z),

so that every row of the basis matrix ``Psi`` (eq. 3) sums to one. The centers ``c_n`` are evenly
spaced and lie exactly on ``[0, 1]`` (``c_1 = 0``, ``c_N = 1``; they do not extend beyond the
movement). ``h`` is the ``width`` (a standard deviation in phase units); by default
``h = 0.7 * spacing`` with ``spacing = 1 / (N - 1)``, inside the 0.56-0.95 range of ``h / spacing``
used by the peer libraries (movement_primitives' fixed "overlap 0.7" is ``h / spacing`` = 0.56 for
``N = 20``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from incremp.errors import ShapeError, check_finite

#: Default width as a fraction of the spacing between two centers.
DEFAULT_WIDTH_PER_SPACING = 0.7


def phase(n_steps: int) -> NDArray[np.float64]:
    """The phase ``z = linspace(0, 1, n_steps)`` of a trajectory sampled uniformly.

    Args:
        n_steps: number of samples, at least 2.

    Returns:
        ``(n_steps,)`` phases from 0 to 1.

    Raises:
        ShapeError: if ``n_steps`` is not an integer >= 2.
    """
    if isinstance(n_steps, bool) or not isinstance(n_steps, int | np.integer) or n_steps < 2:
        raise ShapeError(f"n_steps must be an integer >= 2, got {n_steps!r}")
    return np.linspace(0.0, 1.0, int(n_steps))


class NormalizedGaussianBasis:
    """``N`` normalized Gaussians over the phase ``z`` in ``[0, 1]`` (eq. 3).

    Args:
        n_basis: number of basis functions ``N`` (the paper uses 20).
        width: standard deviation ``h`` of each Gaussian in phase units; ``None`` gives
            ``0.7 / (n_basis - 1)`` (0.7 spacings; 0.5 for a single basis function).

    Attributes:
        n_basis: ``N``.
        centers: ``(N,)`` evenly spaced centers, ``centers[0] = 0`` and ``centers[-1] = 1``.
        width: ``h``.
    """

    def __init__(self, n_basis: int = 20, width: float | None = None):
        if isinstance(n_basis, bool) or not isinstance(n_basis, int | np.integer) or n_basis < 1:
            raise ValueError(f"n_basis must be a positive integer, got {n_basis!r}")
        self.n_basis = int(n_basis)
        if self.n_basis == 1:
            self.centers = np.array([0.5])
            spacing = 1.0
        else:
            self.centers = np.linspace(0.0, 1.0, self.n_basis)
            spacing = 1.0 / (self.n_basis - 1)
        self.centers.setflags(write=False)
        self._center_list = self.centers.tolist()
        self._ones = np.ones(self.n_basis)
        self._ones.setflags(write=False)
        if width is None:
            width = DEFAULT_WIDTH_PER_SPACING * spacing if self.n_basis > 1 else 0.5
        width = float(width)
        if not (np.isfinite(width) and width > 0):
            raise ValueError(f"width must be a positive finite number, got {width!r}")
        self.width = width

    def __repr__(self) -> str:
        return f"NormalizedGaussianBasis(n_basis={self.n_basis}, width={self.width!r})"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, NormalizedGaussianBasis):
            return NotImplemented
        return self.n_basis == other.n_basis and self.width == other.width

    def __hash__(self) -> int:
        return hash((self.n_basis, self.width))

    def _phase(self, z: ArrayLike) -> NDArray[np.float64]:
        z = np.asarray(z, dtype=float)
        if z.ndim != 1:
            raise ShapeError(f"phase z must be a 1-D array, got shape {z.shape}")
        check_finite("phase z", z)
        return z

    def _exponents(self, z: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        diff = z[:, None] - self.centers[None, :]
        a = -0.5 * (diff / self.width) ** 2
        # Subtracting the row maximum leaves psi unchanged and avoids 0/0 far from all centers.
        psi = np.exp(a - a.max(axis=1, keepdims=True))
        psi /= psi.sum(axis=1, keepdims=True)
        return psi, diff

    def matrix(self, z: ArrayLike) -> NDArray[np.float64]:
        """The basis matrix ``Psi`` (eq. 3): ``Psi[t, n] = psi_n(z[t])``.

        Args:
            z: ``(T,)`` phases (values outside ``[0, 1]`` extrapolate smoothly).

        Returns:
            ``(T, N)`` matrix whose rows sum to 1.
        """
        psi, _ = self._exponents(self._phase(z))
        return psi

    def at(self, z: float, derivative: int = 0) -> NDArray[np.float64]:
        """``(N,)`` ``psi(z)`` (``derivative=0``) or ``d psi / dz`` (1) at one checked phase.

        The fast path for via points (whose phase was checked when they were made): the largest
        exponent, which :meth:`matrix` subtracts as a row maximum, is the one of the center
        nearest ``z`` (the centers are evenly spaced), found in Python instead of by a reduction.
        """
        n = self.n_basis
        k = 0 if n == 1 else min(max(round(z * (n - 1)), 0), n - 1)
        near = z - self._center_list[k]
        scale = -0.5 / self.width**2
        diff = z - self.centers
        a = diff * diff
        a *= scale
        a -= scale * near * near
        psi = np.exp(a, out=a)
        psi /= psi @ self._ones
        if derivative == 0:
            return psi
        grad = diff * (-1.0 / self.width**2)
        grad -= psi @ grad
        grad *= psi
        return grad

    def derivative(self, z: ArrayLike) -> NDArray[np.float64]:
        """``d psi_n / dz``, the derivative of the basis with respect to the phase.

        With ``a_n = -(z - c_n) / h^2`` (the derivative of the exponent),
        ``d psi_n / dz = psi_n (a_n - sum_m psi_m a_m)``; rows sum to 0.

        Args:
            z: ``(T,)`` phases.

        Returns:
            ``(T, N)`` derivatives. A velocity in time units is ``(d psi / dz) w / duration``.
        """
        psi, diff = self._exponents(self._phase(z))
        a = -diff / self.width**2
        return psi * (a - np.sum(psi * a, axis=1, keepdims=True))
