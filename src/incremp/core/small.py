"""Cholesky factor and inverses of a small symmetric positive definite matrix, as Python floats.

Conditioning on a context factorizes ``Sigma_cc + J``, a ``C x C`` matrix with ``C`` the context
length (1-3 in every experiment). From Python a LAPACK call costs about 1 us and each numpy
operation on a 2 x 2 array about as much, more than the arithmetic; for ``C <= 2`` the factor
``L``, its inverse and the matrix inverse ``L^-T L^-1`` are closed forms in plain floats
(:func:`factor`), for larger ``C`` LAPACK's ``dpotrf`` / ``dtrtri``. Both apply the same pivot
test, so they accept and refuse the same matrices.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

Rows = list[list[float]]


def _pivot_ok(s: float, diag: float, rtol: float) -> bool:
    """Whether the squared pivot ``s`` is above ``rtol`` times its diagonal entry (not NaN)."""
    return s > rtol * max(diag, 1e-300)


def factor(a: Rows, rtol: float) -> tuple[Rows, Rows, Rows] | None:
    """``(L, L^-1, A^-1)`` of a symmetric positive definite ``A`` given as rows of floats.

    Only the lower triangle of ``a`` is read (as LAPACK's ``dpotrf(lower=1)``).

    Args:
        a: ``C x C`` rows.
        rtol: a squared pivot ``L_jj^2`` at or below ``rtol * A_jj`` counts as singular.

    Returns:
        The lower factor, its inverse and the inverse of ``A``, each as ``C`` rows of ``C``
        floats (upper entries of the triangular ones 0.0); None if ``A`` is numerically singular
        or not positive definite (or holds NaN).
    """
    c = len(a)
    if c == 1:
        return _factor1(a[0][0], rtol)
    if c == 2:
        return _factor2(a, rtol)
    return _factor_lapack(a, rtol)


def _factor1(a11: float, rtol: float) -> tuple[Rows, Rows, Rows] | None:
    if not _pivot_ok(a11, a11, rtol):
        return None
    l11 = math.sqrt(a11)
    i11 = 1.0 / l11
    return [[l11]], [[i11]], [[i11 * i11]]


def _factor2(a: Rows, rtol: float) -> tuple[Rows, Rows, Rows] | None:
    a11, a21, a22 = a[0][0], a[1][0], a[1][1]
    if not _pivot_ok(a11, a11, rtol):
        return None
    l11 = math.sqrt(a11)
    l21 = a21 / l11
    s = a22 - l21 * l21
    if not _pivot_ok(s, a22, rtol):
        return None
    l22 = math.sqrt(s)
    i11, i22 = 1.0 / l11, 1.0 / l22
    i21 = -l21 * i11 * i22
    off = i21 * i22
    return (
        [[l11, 0.0], [l21, l22]],
        [[i11, 0.0], [i21, i22]],
        [[i11 * i11 + i21 * i21, off], [off, i22 * i22]],
    )


def _factor_lapack(a: Rows, rtol: float) -> tuple[Rows, Rows, Rows] | None:
    arr = np.array(a, dtype=float)
    chol, info = scipy.linalg.lapack.dpotrf(arr, lower=1, clean=1)
    if info != 0:
        return None
    piv = np.diagonal(chol).tolist()
    if not all(_pivot_ok(v * v, arr[i, i], rtol) for i, v in enumerate(piv)):
        return None
    inv, info = scipy.linalg.lapack.dtrtri(chol, lower=1)
    if info != 0:  # pragma: no cover - the pivots were checked positive
        return None
    return chol.tolist(), inv.tolist(), (inv.T @ inv).tolist()


def matvec(a: Rows, v: list[float]) -> list[float]:
    """``a @ v`` for a small matrix given as rows of floats, in floats."""
    if len(v) == 2:
        (a11, a12), (a21, a22) = a
        v1, v2 = v
        return [a11 * v1 + a12 * v2, a21 * v1 + a22 * v2]
    return [sum(x * y for x, y in zip(r, v, strict=True)) for r in a]


def dot(u: list[float], v: list[float]) -> float:
    """``u . v`` of two short lists of floats."""
    if len(u) == 2:
        return u[0] * v[0] + u[1] * v[1]
    return sum(x * y for x, y in zip(u, v, strict=True))
