"""The context-dependent ProMP: a joint Gaussian over weights and context (eqs. 10-20).

It is learned online (eqs. 18-20) and conditioned on a context (eqs. 11-17).

``x = [w; c]`` has ``n_weights = n_dims * n_basis`` DoF-major weight entries followed by the
``n_context`` context entries. :class:`~incremp.core.running.RunningGaussian` holds the online
mean and scatter (O(d^2) per demonstration, no demonstration stored) and the optional
Normal-Inverse-Wishart prior (see ``docs/core.md``).

Conditioning (eqs. 12-13) factorizes ``Sigma_cc + J`` by Cholesky, with the *context jitter*
``J = context_jitter * diag(Sigma_cc)`` **per coordinate** (default ``1e-4``): scale-free, so the
prediction does not depend on the units of any one context coordinate (a coordinate that never
varied gets ``context_jitter`` in absolute units; it has no effect on the regression). The
regression matrix ``K = Sigma_wc (Sigma_cc + J)^-1`` is computed once per model state from the
context rows of the covariance only (O(n_context d), no ``(d, d)`` copy), and for every
``n_steps`` asked for, ``Psi mu_w``, ``Psi K`` and the marginal variances are computed by one
matrix product each and cached until the next update (:data:`STEPS_CACHE` step counts), so a warm
``predict`` is one small matrix-vector product.

Without a prior, a context coordinate whose taught values differ by less than
:data:`SPREAD_RTOL` of their magnitude (e.g. contexts 1.0 and 1.0 + 1e-9) makes the regression
numerically meaningless (the gain is a quotient of rounding errors): conditioning then raises
:class:`SingularContextError` naming the coordinate and the fix (a prior with a ``context_std`` in
the context's units, or more varied contexts) instead of returning predictions of 1e6.
"""

from __future__ import annotations

import functools
import math
import os
import warnings
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import blas

from incremp.core import modelfile, small
from incremp.core.gaussian import Gaussian, readonly, symmetrize
from incremp.core.promp import (
    DEFAULT_NOISE_VAR,
    DEFAULT_RIDGE,
    ProMP,
    TrajectoryDistribution,
    ViaPoint,
    basis_pair_indices,
    observe_blocks,
    positions,
    via_point_blocks,
)
from incremp.core.running import (
    MAX_MAGNITUDE,
    Moments,
    RunningGaussian,
    check_magnitude,
    check_values,
    serial_matmul,
)
from incremp.errors import (  # SingularContextError re-exported here for compatibility
    ExtrapolationWarning,
    ModelFileError,
    NotFittedError,
    ShapeError,
    SingularContextError,
    check_finite,
)

__all__ = [
    "DEFAULT_CONTEXT_JITTER",
    "FILE_FORMAT",
    "SCHEMA_VERSION",
    "Conditioning",
    "ContextualProMP",
    "SingularContextError",
    "StepTerms",
    "positions",
]

#: Default relative, per-coordinate context jitter (see the module docstring).
DEFAULT_CONTEXT_JITTER = 1e-4
#: ``format`` entry of a saved model's header.
FILE_FORMAT = "incremp.ContextualProMP"
#: Current schema version of saved models; files with a larger version are refused.
SCHEMA_VERSION = 1
#: How many ``n_steps`` a model state caches prediction terms for (about 23 kB each at
#: (7, 20, 2) and 100 steps).
STEPS_CACHE = 4
#: Smallest Cholesky pivot of ``Sigma_cc + J``, relative to its diagonal entry, accepted.
_SINGULAR_RTOL = 1e-12
#: Without a prior, a context coordinate whose spread (std) is below this fraction of its mean's
#: magnitude (but not exactly zero) is refused as numerically singular.
SPREAD_RTOL = 1e-8

#: :meth:`ContextualProMP.predict` warns (:class:`~incremp.errors.ExtrapolationWarning`) for a
#: context whose novelty (Mahalanobis distance under ``p(c)``) exceeds this. The predicted weight
#: mean moves from ``mu_w`` by at most ``novelty`` weight standard deviations, so only such a
#: context can give predictions like 1e6 from demonstrations of size 1 (contexts taught 1e-9
#: apart around 0 and queried 0.1 away: novelty 8e7). Scale-free, like the jitter. (Two
#: demonstrations 1e-3 apart queried 1.4 away have novelty 1e5: far, but a plausible early query.)
NOVELTY_WARN = 1e6


def _warn_if_far(novelty: float) -> None:
    """Warn if a context's ``novelty`` (its whitened distance) exceeds ``NOVELTY_WARN``."""
    if novelty > NOVELTY_WARN:
        warnings.warn(
            f"the context lies {novelty:.3g} standard deviations (its novelty) from the "
            f"taught contexts, more than {NOVELTY_WARN:g}: the prediction extrapolates eq. 12's "
            "regression far beyond its data. Teach a context nearer to it, or give a prior in "
            "the context's units (set_prior(context_std=...))",
            ExtrapolationWarning,
            stacklevel=4,
        )


class StepTerms:
    """The prediction terms of one model state at one ``n_steps`` (computed once, read-only).

    Attributes:
        psi: ``(T, N)`` basis matrix.
        rows: ``(C + 1, T * D)`` ``(Psi [Psi_n,wc | mu_w])^T``, column ``t * D + d``
            (time-major), ``Psi_n = Sigma / scale`` the posterior scatter: since ``K = Sigma_wc
            A^-1 = Psi_n,wc A_s^-1`` (``A = Sigma_cc + J = scale A_s``), the mean for ``c`` is
            ``[A_s^-1 (c - mu_c); 1] @ rows`` (eqs. 12 and 16), and the variance the context
            explains at column ``td`` (eq. 13) is ``scale r^T A_s^-1 r`` with ``r`` the first
            ``C`` entries of the column. Rows are contiguous.
    """

    __slots__ = ("psi", "rows", "_std")

    def __init__(self, psi, rows):
        self.psi, self.rows = psi, rows
        self._std: NDArray | None = None

    @property
    def base(self) -> NDArray[np.float64]:
        """``(T * D,)`` ``Psi mu_w``, time-major (the mean trajectory at ``c = mu_c``; a view)."""
        return self.rows[-1]


class Conditioning:
    """Everything conditioning on a context needs, for one model state (immutable).

    Built from the ``C x C`` context block of the posterior scatter only, factorized in plain
    floats (:func:`incremp.core.small.factor`; the scale ``1 / dof`` cancels in ``K`` and is a
    square root in ``B``); the context rows (:attr:`rows`, a view of the scatter without a
    prior) and the weight blocks are read from the state's
    :class:`~incremp.core.running.Moments` snapshot when first needed.

    Attributes:
        mu_w: ``(n_weights,)`` ``mu_w``.
        mu_c: ``(n_context,)`` ``mu_c``.
        gain: ``(n_weights, C)`` ``K = Sigma_wc (Sigma_cc + J)^-1`` (eq. 12).
        explained: ``(C, n_weights)`` ``B = L^-1 Sigma_cw``, so ``Sigma_w|c = Sigma_ww - B^T B``
            (eq. 13).
    """

    __slots__ = (
        "_mu_w",
        "_mu_c",
        "_factors",
        "_moments",
        "_dims",
        "_cov",
        "_tri",
        "_steps",
        "_scale",
        "_rows",
        "_ainv",
        "_both",
        "_mu_c_f",
        "version",
    )

    def __init__(self, moments: Moments, n_dims: int, n_basis: int, jitter: float):
        nw = n_dims * n_basis
        self._mu_w = self._mu_c = None  # (arrays on first use)
        # mu_c and Sigma_cc / scale as floats (fastest for a few numbers)
        mu_c, a, scale = moments.context_moments(nw)
        self._mu_c_f = mu_c
        if moments._k0 == 0.0:
            _check_spread(a, scale, mu_c)
        for i, r in enumerate(a):  # the per-coordinate jitter J (as gaussian.jitter_diagonal)
            v = r[i]
            r[i] = v + (jitter * v if v > 0.0 else jitter / scale)
        factors = small.factor(a, _SINGULAR_RTOL)
        if factors is None:  # (rounding can let a singular matrix through with a tiny pivot)
            raise np.linalg.LinAlgError("Sigma_cc + J is numerically singular")
        self._factors = (factors[0], factors[1], math.sqrt(scale))
        self._ainv = factors[2]
        self._scale = scale
        self.version = -1  # the accumulator's version it was built from (set by the model)
        self._moments = moments
        self._dims = (n_dims, n_basis)
        self._rows = self._both = self._cov = self._tri = None
        self._steps: OrderedDict[int, StepTerms] = OrderedDict()

    @property
    def mu_w(self) -> NDArray[np.float64]:
        """``(n_weights,)`` ``mu_w`` (read-only)."""
        mu = self._mu_w
        if mu is None:
            self._mu_w = mu = self._moments.mean[: self._dims[0] * self._dims[1]]
        return mu

    @property
    def mu_c(self) -> NDArray[np.float64]:
        """``(n_context,)`` ``mu_c`` (read-only)."""
        mu = self._mu_c
        if mu is None:
            self._mu_c = mu = self._moments.mean[self._dims[0] * self._dims[1] :]
        return mu

    @property
    def rows(self) -> NDArray[np.float64]:
        """``(C, n_weights)`` ``Sigma_cw / scale``: the posterior scatter's rows (read only).

        Made on first use (without a prior a view of the data scatter).
        """
        rows = self._rows
        if rows is None:
            nw = self._dims[0] * self._dims[1]
            rows = self._moments.scaled_rows(nw)[0][:, :nw]
            rows.setflags(write=False)
            self._rows = rows
        return rows

    def solve(self, dc: list[float]) -> list[float]:
        """``A_s^-1 dc`` for ``dc = c - mu_c`` as floats (``A_s = (Sigma_cc + J) / scale``)."""
        return small.matvec(self._ainv, dc)

    def solve_rows(self, dc: NDArray[np.float64]) -> NDArray[np.float64]:
        """``A_s^-1 dc`` for every row of ``dc`` (``(..., C)``; ``A_s^-1`` is symmetric)."""
        return dc @ np.array(self._ainv)

    def novelty_sq(self, dc: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        """Squared novelties ``dc^T (Sigma_cc + J)^-1 dc`` from ``dc`` and ``y = A_s^-1 dc``."""
        return np.maximum(np.einsum("...c,...c->...", dc, y) / self._scale, 0.0)

    def quad_weights(self) -> list[float]:
        """``scale [1, -A_s^-1_ii, -2 A_s^-1_ij (i < j), ...]``: weights of the quadratic rows.

        The model's kept quadratic rows are ``[V; r_i r_j for i <= j]`` (row-major over ``i``),
        so that the conditional variance ``scale (V - r^T A_s^-1 r)`` (eq. 13 in basis space) is
        one product with these weights.
        """
        a, scale = self._ainv, self._scale
        if len(a) == 2:  # (the common case, unrolled)
            (a11, a12), (_, a22) = a
            return [scale, -scale * a11, -2.0 * scale * a12, -scale * a22]
        w = [scale]
        for i, r in enumerate(a):
            w.append(-scale * r[i])
            w += [-2.0 * scale * r[j] for j in range(i + 1, len(r))]
        return w

    def _products(self) -> NDArray[np.float64]:
        """``(2 C + 1, n_weights)`` ``[K^T; B; mu_w]`` in one product (made on first use)."""
        both = self._both
        if both is None:
            rows = self.rows
            c, nw = rows.shape
            _, inv, root = self._factors
            # [(Sigma_cc + J)^-1; L^-1] in scatter units: the scale cancels in K and is a
            # square root in B
            coef = np.array([x for r in self._ainv for x in r] + [x * root for r in inv for x in r])
            both = np.empty((2 * c + 1, nw))
            np.matmul(coef.reshape(2 * c, c), rows, out=both[: 2 * c])
            both[2 * c] = self.mu_w
            self._both = both = readonly(both)
        return both

    @property
    def gain(self) -> NDArray[np.float64]:
        """``(n_weights, C)`` ``K = Sigma_wc (Sigma_cc + J)^-1`` (eq. 12)."""
        return self._products()[: len(self._mu_c_f)].T

    @property
    def explained(self) -> NDArray[np.float64]:
        """``(C, n_weights)`` ``B = L^-1 Sigma_cw``: ``Sigma_w|c = Sigma_ww - B^T B`` (eq. 13)."""
        c = len(self._mu_c_f)
        return self._products()[c : 2 * c]

    @property
    def chol(self) -> NDArray[np.float64]:
        """``(C, C)`` lower Cholesky factor ``L`` of ``Sigma_cc + J``."""
        low, _, root = self._factors
        return readonly(np.array(low) * root)

    @property
    def chol_inv(self) -> NDArray[np.float64]:
        """``(C, C)`` ``L^-1`` (well conditioned after the jitter)."""
        _, inv, root = self._factors
        return readonly(np.array(inv) / root)

    def cond_cov(self) -> NDArray[np.float64]:
        """``(n_weights, n_weights)`` ``Sigma_w|c = Sigma_ww - B^T B`` (eq. 13), on first use.

        Exactly symmetric, PSD up to rounding (no projection: see :func:`~incremp.core.gaussian.
        psd_factor` where a factor is needed).
        """
        if self._cov is None:
            self._cov = self._full_cov()
        return self._cov

    def _full_cov(self) -> NDArray[np.float64]:
        nw = self.mu_w.shape[0]
        cov = self._moments.cov_rows(0, nw)[:, :nw]
        cov -= serial_matmul(self.explained.T, self.explained)
        return readonly(symmetrize(cov))

    def weight_mean(self, c: NDArray[np.float64]) -> NDArray[np.float64]:
        """``mu_w|c = mu_w + K (c - mu_c)`` (eq. 12) for ``(C,)`` or ``(B, C)`` contexts."""
        return self.mu_w + (c - self.mu_c) @ self.gain.T

    def for_steps(
        self, promp: ProMP, n_steps: int, kept: NDArray[np.float64] | None = None
    ) -> StepTerms:
        """The :class:`StepTerms` at ``n_steps`` (one matrix product; cached).

        ``kept``: the model's current ``(Psi [Psi_n,wc | mu_w])^T`` at ``n_steps`` (kept
        current by its updates); then no product is needed.
        """
        terms = self._steps.get(n_steps)
        if terms is None:
            psi = promp.basis_matrix(n_steps)
            rows = self.basis_rows(psi) if kept is None else kept
            terms = StepTerms(psi, rows)
            self._steps[n_steps] = terms
            if len(self._steps) > STEPS_CACHE:
                self._steps.popitem(last=False)
        return terms

    def basis_rows(self, psi: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(C + 1, T D)`` ``(Psi [Psi_n,wc | mu_w])^T`` (:attr:`StepTerms.rows`), read-only."""
        rows = basis_rows(psi, np.vstack([self.rows, self.mu_w]), self._dims[0])
        rows.setflags(write=False)
        return rows

    def std(
        self, promp: ProMP, terms: StepTerms, quad: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64]:
        """``(T, D)`` marginal stds ``sqrt(sigma^2 + diag(Psi_d Sigma_w|c,dd Psi_d^T))`` (eq. 17).

        ``Sigma_w|c,dd = Sigma_dd - K_d A K_d^T`` (eq. 13 with ``A = Sigma_cc + J = L L^T``), so
        the variance of step ``t``, DoF ``d`` is ``psi_t^T Sigma_dd psi_t - ||g_td L||^2`` with
        ``g_td = (Psi K)_td``; ``g_td L`` are the columns of ``sqrt(scale) L_s^-1`` times the
        first ``C`` of :attr:`StepTerms.rows`. The first term for every step and DoF is one
        product ``Q @ triangles``: ``psi_t^T S psi_t = q_t . triangle(S)`` with ``Q`` the basis
        pair products (:func:`~incremp.core.promp.basis_pairs`, cached per step count) and the
        upper triangles of the diagonal DoF blocks gathered once per model state
        (:meth:`triangles`). For a step count too large to cache ``Q``: the batched product
        ``Psi @ Sigma_dd`` summed against ``Psi``. No ``(d, d)`` matrix is formed. Cached in
        ``terms``.

        ``quad``: the model's kept quadratic rows ``[V; r_i r_j]`` (:meth:`quad_weights`), with
        ``V[t, d] = psi_t^T Psi_n,dd psi_t``, kept current by its updates; then the variances
        are one product ``weights @ quad``.
        """
        if terms._std is None:
            psi = terms.psi
            if quad is not None:
                var = np.array(self.quad_weights()) @ quad
            else:
                var = self._first_terms(promp, psi)
                _, inv, root = self._factors
                g = np.array(inv) * root @ terms.rows[:-1]  # (C, T D): g_td L
                g *= g
                for row in g:
                    var -= row
            noise = promp.noise_var
            var += noise
            np.maximum(var, noise, out=var)  # = max(var, 0) + noise
            std = np.sqrt(var, out=var).reshape(psi.shape[0], -1)
            std.setflags(write=False)
            terms._std = std
        return terms._std

    def _first_terms(self, promp: ProMP, psi: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(T D,)`` ``psi_t^T Sigma_dd psi_t`` (time-major), a new array: ``Q @ triangles``."""
        q = promp.basis_pairs(psi.shape[0])
        if q is None:
            return self._block_variances(psi).reshape(-1)
        tri, scale = self.triangles()
        var = (q @ tri).reshape(-1)
        if scale != 1.0:
            var *= scale
        return var

    def triangles(self) -> tuple[NDArray[np.float64], float]:
        """``(tri, scale)``: ``tri * scale`` are the upper triangles of the diagonal DoF blocks.

        ``(P, D)``, entry ``[p, d]`` is ``Sigma_ww[d N + i_p, d N + j_p]`` for the basis pairs
        ``i_p <= j_p`` of :func:`~incremp.core.promp.basis_pair_indices` (without a prior the
        scatter's entries and ``scale = 1 / dof``); gathered once per model state.
        """
        if self._tri is None:
            d, n = self._dims
            tri, scale = self._moments.scaled_entries(_pair_indices(d, n, self.dim))
            tri.setflags(write=False)
            self._tri = (tri, scale)
        return self._tri

    @property
    def dim(self) -> int:
        """Dimension of the joint."""
        return self._moments.dim

    def _block_variances(self, psi: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(T, D)`` ``psi_t^T Sigma_dd psi_t`` of the diagonal DoF blocks.

        Without a prior from a strided view of the scatter's diagonal blocks (no copy; the
        products are linear, so ``1 / dof`` is applied to the ``(T, D)`` result), else from the
        entries.
        """
        d, n = self._dims
        view = self._moments.scatter_blocks(d, n)
        if view is None:
            flat = _block_indices(d, n, self._moments.dim)
            blocks = self._moments.cov_entries(flat).reshape(d, n, n)
            return np.einsum("dtn,tn->td", np.matmul(psi, blocks), psi)
        var = np.einsum("dtn,tn->td", np.matmul(psi, view[0]), psi)
        var *= view[1]
        return var


def _quad_rows(v: NDArray[np.float64], rt: NDArray[np.float64]) -> NDArray[np.float64]:
    """``[v; r_i r_j for i <= j]`` (read-only) with ``r_i = rt[i]``, the rows but the last."""
    c = rt.shape[0] - 1
    quad = np.empty((1 + c * (c + 1) // 2, v.shape[0]))
    quad[0] = v
    k = 1
    for i in range(c):
        for j in range(i, c):
            np.multiply(rt[i], rt[j], out=quad[k])
            k += 1
    quad.setflags(write=False)
    return quad


def basis_rows(
    psi: NDArray[np.float64], rows: NDArray[np.float64], n_dims: int
) -> NDArray[np.float64]:
    """``(k, T D)``: each of ``k`` weight rows ``(k, D N)`` mapped through ``Psi`` per DoF.

    Entry ``[j, t D + d]`` is ``psi_t^T rows[j, d N : (d + 1) N]`` (time-major, as a step
    table's columns); one ``(T, N) x (N, D k)`` product.
    """
    k, nw = rows.shape
    n = nw // n_dims
    right = rows.reshape(k, n_dims, n).transpose(2, 1, 0).reshape(n, n_dims * k)
    prod = serial_matmul(psi, right)  # (T, D k), (t, d, j)
    return np.ascontiguousarray(prod.reshape(-1, k).T)


@functools.lru_cache(maxsize=8)
def _pair_indices(n_dims: int, n_basis: int, dim: int) -> NDArray[np.intp]:
    """``(P, D)`` flat indices (into a ``(dim, dim)`` matrix) of the basis pairs of each block."""
    i, j, _ = basis_pair_indices(n_basis)
    start = np.arange(n_dims)[None, :] * n_basis
    flat = (start + i[:, None]) * dim + start + j[:, None]
    flat.setflags(write=False)
    return flat


@functools.lru_cache(maxsize=8)
def _block_indices(n_dims: int, n_basis: int, dim: int) -> NDArray[np.intp]:
    """``(D, N^2)`` flat indices (into a ``(dim, dim)`` matrix) of the diagonal DoF blocks."""
    i, j = np.divmod(np.arange(n_basis * n_basis), n_basis)
    start = np.arange(n_dims)[:, None] * n_basis
    flat = (start + i[None, :]) * dim + start + j[None, :]
    flat.setflags(write=False)
    return flat


def _check_spread(a: list[list[float]], scale: float, mu_c: list[float]) -> None:
    """Refuse context coordinates that barely varied (see :data:`SPREAD_RTOL`).

    ``a`` holds ``Sigma_cc / scale`` as rows of floats, ``mu_c`` the context mean as floats.
    """
    for i, mu in enumerate(mu_c):
        v = a[i][i] * scale
        if 0.0 < v and v < (SPREAD_RTOL * mu) ** 2:
            raise SingularContextError(
                f"context coordinate {i} was taught values spread by only {math.sqrt(v):.3g} "
                f"around {mu:.6g} (less than {SPREAD_RTOL:g} of its magnitude): the regression "
                "on it is rounding noise. Add a prior (set_prior(context_std=...) in the "
                "context's units) or teach more varied contexts"
            )


def _broadcast(name: str, value: ArrayLike, n: int, per: int = 1) -> NDArray[np.float64]:
    """A scalar, ``(n,)`` or (``per`` > 1) ``(n // per,)`` value as an ``(n,)`` array."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        out = np.full(n, float(a))
    elif a.shape == (n,):
        out = a.copy()
    elif per > 1 and a.shape == (n // per,):
        out = np.repeat(a, per)
    else:
        choices = f"a scalar or shape ({n},)" + (f" or ({n // per},)" if per > 1 else "")
        raise ShapeError(f"{name} must be {choices}, got shape {a.shape}")
    check_finite(name, out)
    return out


class ContextualProMP:
    """Joint Gaussian ``p(w, c)`` (eq. 10) learned online from (trajectory, context) pairs.

    Args:
        n_dims: degrees of freedom of the trajectories.
        n_context: length of a context vector.
        n_basis: basis functions per DoF (20 in the paper).
        width: basis width (None: see :class:`~incremp.core.basis.NormalizedGaussianBasis`).
        noise_var: ``sigma^2`` of eqs. 2 and 17.
        ridge: relative ridge of eq. 4.
        context_jitter: relative jitter added to ``Sigma_cc`` (module docstring).
        forgetting: ``lambda`` in ``(0, 1]``; < 1 down-weights old demonstrations (a drifting
            task). The prior is not forgotten.

    Attributes:
        promp: the :class:`~incremp.core.promp.ProMP` that maps trajectories to weights.
    """

    def __init__(
        self,
        n_dims: int,
        n_context: int,
        n_basis: int = 20,
        width: float | None = None,
        noise_var: float = DEFAULT_NOISE_VAR,
        ridge: float = DEFAULT_RIDGE,
        context_jitter: float = DEFAULT_CONTEXT_JITTER,
        forgetting: float = 1.0,
    ):
        self.promp = ProMP(n_dims, n_basis, width, ridge, noise_var)
        if (
            isinstance(n_context, bool)
            or not isinstance(n_context, int | np.integer)
            or n_context < 1
        ):
            raise ValueError(f"n_context must be a positive integer, got {n_context!r}")
        self.n_context = int(n_context)
        context_jitter = float(context_jitter)
        if not (np.isfinite(context_jitter) and context_jitter >= 0):
            raise ValueError(f"context_jitter must be finite and >= 0, got {context_jitter!r}")
        self.context_jitter = context_jitter
        self._rg = RunningGaussian(self.n_weights + self.n_context, forgetting=forgetting)
        self._cond: Conditioning | None = None

    def __repr__(self) -> str:
        return (
            f"ContextualProMP(n_dims={self.n_dims}, n_context={self.n_context}, "
            f"n_basis={self.n_basis}, n_samples_={self.n_samples_}, "
            f"prior_strength={self._rg.prior_strength})"
        )

    # ------------------------------------------------------------------ sizes and parameters
    @property
    def n_dims(self) -> int:
        """Degrees of freedom."""
        return self.promp.n_dims

    @property
    def n_basis(self) -> int:
        """Basis functions per DoF."""
        return self.promp.n_basis

    @property
    def n_weights(self) -> int:
        """``n_dims * n_basis``."""
        return self.promp.n_weights

    @property
    def dim(self) -> int:
        """Dimension of the joint, ``n_weights + n_context``."""
        return self.promp.n_weights + self.n_context

    @property
    def noise_var(self) -> float:
        """``sigma^2``."""
        return self.promp.noise_var

    @property
    def forgetting(self) -> float:
        """Forgetting factor ``lambda``."""
        return self._rg.forgetting

    # ------------------------------------------------------------------ learned state
    @property
    def is_fitted(self) -> bool:
        """True once there is a prior or at least one demonstration."""
        return self._rg.is_fitted

    def require_fitted(self) -> None:
        """Raise :class:`~incremp.errors.NotFittedError` without data and without a prior."""
        if not self._rg.is_fitted:
            raise NotFittedError(
                "ContextualProMP has no demonstrations and no prior: call partial_fit(trajectory, "
                "context) or set_prior(...) first"
            )

    @property
    def mean_(self) -> NDArray[np.float64]:
        """``(dim,)`` ``mu_joint = [mu_w; mu_c]`` (eq. 18, with the prior if set)."""
        self.require_fitted()
        return self._rg.mean

    @property
    def cov_(self) -> NDArray[np.float64]:
        """``(dim, dim)`` ``Sigma_joint`` (eq. 20 = ``np.cov(ddof=1)`` without a prior)."""
        self.require_fitted()
        return self._rg.cov

    @property
    def n_samples_(self) -> int | float:
        """Number of demonstrations (effective, hence a float, when ``forgetting < 1``)."""
        n = self._rg.n
        return int(round(n)) if self._rg.forgetting == 1.0 else n

    @property
    def prior_strength(self) -> float:
        """``kappa0`` (0 without a prior)."""
        return self._rg.prior_strength

    @property
    def running(self) -> RunningGaussian:
        """A copy of the underlying :class:`RunningGaussian` (mean, scatter, n, prior)."""
        return self._rg.copy()

    def joint(self) -> Gaussian:
        """``N(mu_joint, Sigma_joint)`` as a :class:`Gaussian`."""
        return Gaussian.trusted(self.mean_, self.cov_)

    @property
    def context_mean_(self) -> NDArray[np.float64]:
        """``(n_context,)`` ``mu_c``."""
        return self.mean_[self.n_weights :]

    @property
    def context_cov_(self) -> NDArray[np.float64]:
        """``(n_context, n_context)`` ``Sigma_cc``."""
        return self.cov_[self.n_weights :, self.n_weights :]

    # ------------------------------------------------------------------ prior
    def set_prior(
        self,
        trajectory=None,
        weight_std: float | ArrayLike = 1.0,
        context_mean: float | ArrayLike = 0.0,
        context_std: float | ArrayLike = 1.0,
        strength: float = 1.0,
    ) -> ContextualProMP:
        """Set the prior ("predefined values" of Algorithm 1); the data statistics are kept.

        The prior is ``N(m0, S0)`` with strength ``kappa0 = strength`` pseudo-observations:
        ``m0 = [weights(trajectory); context_mean]``, ``S0 = diag(weight_std^2, context_std^2)``
        and no cross-covariance, so with no data ``predict(c)`` returns the prior mean
        trajectory (``Psi m0_w``) for every ``c``.

        Args:
            trajectory: ``(n_steps, n_dims)`` prior mean trajectory, or None for zeros.
            weight_std: scalar, per DoF ``(n_dims,)`` or per weight ``(n_weights,)``.
            context_mean: scalar or ``(n_context,)``.
            context_std: scalar or ``(n_context,)``, > 0.
            strength: ``kappa0 >= 0`` (0 removes the prior).

        Returns:
            self.
        """
        nw = self.n_weights
        if trajectory is None:
            w0 = np.zeros(nw)
        else:
            tau = self.promp.check_trajectory(trajectory, "prior trajectory")
            if tau.ndim != 2:
                raise ShapeError(
                    f"prior trajectory must be (n_steps, {self.n_dims}), got {tau.shape}"
                )
            w0 = self.promp.weights_of(tau)
        ws = _broadcast("weight_std", weight_std, nw, self.n_basis)
        cm = _broadcast("context_mean", context_mean, self.n_context)
        cs = _broadcast("context_std", context_std, self.n_context)
        if np.any(ws < 0) or np.any(cs <= 0):
            raise ValueError(
                f"weight_std must be >= 0 and context_std > 0, got min {ws.min()} and {cs.min()}"
            )
        m0 = np.concatenate([w0, cm])
        s0 = np.diag(np.concatenate([ws, cs]) ** 2)
        self._rg.set_prior(m0, s0, strength)
        self._cond = None
        return self

    @classmethod
    def with_prior(
        cls,
        n_dims: int,
        n_context: int,
        *,
        trajectory=None,
        weight_std: float | ArrayLike = 1.0,
        context_mean: float | ArrayLike = 0.0,
        context_std: float | ArrayLike = 1.0,
        strength: float = 1.0,
        **kwargs: Any,
    ) -> ContextualProMP:
        """Construct a model (``**kwargs`` go to the constructor) and :meth:`set_prior` it."""
        model = cls(n_dims, n_context, **kwargs)
        return model.set_prior(trajectory, weight_std, context_mean, context_std, strength)

    # ------------------------------------------------------------------ input checks
    def _context(self, context: ArrayLike, *, batch: bool = False) -> NDArray[np.float64]:
        c = np.asarray(context, dtype=float)
        if c.shape != (self.n_context,):
            if c.ndim == 0 and self.n_context == 1:
                c = c.reshape(1)
            elif not (batch and c.ndim == 2 and c.shape[1] == self.n_context):
                expected = f"({self.n_context},)" + (f" or (B, {self.n_context})" if batch else "")
                raise ShapeError(f"context must have shape {expected}, got {c.shape}")
        # (a Python loop over a short vector is 5x faster than np.isfinite for one context)
        if c.ndim == 1:
            values = c.tolist()
            ok = all(map(math.isfinite, values)) and max(map(abs, values)) <= MAX_MAGNITUDE
        else:
            ok = bool(np.isfinite(c).all()) and (c.size == 0 or np.abs(c).max() <= MAX_MAGNITUDE)
        if not ok:
            check_finite("context", c)
            check_magnitude("context", c)
        return c

    def check_context(self, context: ArrayLike, *, batch: bool = False) -> NDArray[np.float64]:
        """``context`` as a ``(n_context,)`` (or, with ``batch``, ``(B, n_context)``) array.

        Raises:
            ShapeError: for another shape; NonFiniteError: for NaN, inf or a magnitude above
                :data:`~incremp.core.running.MAX_MAGNITUDE`.
        """
        return self._context(context, batch=batch)

    def check_weights(self, weights: ArrayLike) -> NDArray[np.float64]:
        """``weights`` as a ``(n_weights,)`` array (shape, finiteness and magnitude checked)."""
        w = np.asarray(weights, dtype=float)
        if w.shape != (self.n_weights,):
            raise ShapeError(f"weights must have shape ({self.n_weights},), got {w.shape}")
        check_values("weights", w)
        return w

    _weights = check_weights

    def trajectory_weights(self, trajectory) -> NDArray[np.float64]:
        """Eq. 4 for one ``(n_steps, n_dims)`` trajectory (checked)."""
        tau = self.promp.check_trajectory(trajectory)
        if tau.ndim != 2:
            raise ShapeError(f"trajectory must be (n_steps, {self.n_dims}), got {tau.shape}")
        return self.promp.weights_of(tau)

    def _sample(self, trajectory, context) -> NDArray[np.float64]:
        return np.concatenate([self.trajectory_weights(trajectory), self._context(context)])

    # ------------------------------------------------------------------ learning
    #: Basis-space statistics of the posterior at one step count, kept current by
    #: :meth:`_learn`: ``[accumulator, version, n_steps, R^T, quad]`` with ``R = Psi [Psi_n,wc |
    #: mu_w]`` (``(T D, C + 1)``, time-major rows; kept transposed, so that updates write whole
    #: rows; :attr:`StepTerms.rows`) and ``quad = [V; r_i r_j for i <= j]`` (``(1 + C (C + 1) /
    #: 2, T D)``; None until a std is asked for) with ``V[t, d] = psi_t^T Psi_n,dd psi_t`` and
    #: ``r_i`` the rows of ``R_wc^T``; ``Psi_n`` the posterior scatter (the data scatter ``S``
    #: without a prior) and ``mu`` the posterior mean. See :meth:`_kept_rows`.
    _kept: list | None = None

    def _kept_now(self, n_steps: int | None = None) -> list | None:
        """:attr:`_kept` if it describes the accumulator's current state (at ``n_steps``)."""
        k = self._kept
        rg = self._rg
        if k is None or k[0] is not rg or k[1] != rg._version:
            return None
        return k if n_steps is None or k[2] == n_steps else None

    def _learn(self, x: NDArray[np.float64]) -> None:
        """Eqs. 18-19 on the accumulator, and the same update of the kept ``R`` and ``quad``.

        The posterior mean and scatter take the same rank-1 step as the data's (eqs. 18-19):
        with ``delta = x - mu``, ``k = kappa0 + n`` (``n`` after forgetting by ``lambda``;
        ``kappa0 = 0`` without a prior), ``a = k / (k + 1)``, ``Psi_n <- lambda Psi_n + a delta
        delta^T`` and ``mu <- mu + delta / (k + 1)`` (the Normal-Inverse-Wishart update; with a
        prior only without forgetting, which does not decay the prior). With ``p = Psi delta_w``
        (``(T, D)``, one product) they make ``R_wc <- lambda R_wc + a p delta_c^T``, ``R_mu <-
        R_mu + p / (k + 1)`` and ``V <- lambda V + a p^2``; the products ``r_i r_j`` are formed
        anew from the new ``R``.
        """
        rg = self._rg
        k = self._kept_now()
        self._cond = None
        lam = rg.forgetting
        k0 = rg._prior_strength
        if k is None or (k0 > 0.0 and lam != 1.0):
            self._kept = None
            rg.update(x, checked=True)
            return
        kn = k0 + rg._n * lam
        nw, nc = self.n_weights, self.n_context
        delta = x - (rg.mean if k0 > 0.0 else rg._mean)
        rg.update(x, checked=True)
        a = kn / (kn + 1.0)
        coef = np.empty(nc + 1)  # [a delta_c; 1 / (k + 1)]
        np.multiply(delta[nw:], a, out=coef[:nc])
        coef[nc] = 1.0 / (kn + 1.0)
        self._kept = self._kept_step(k, delta, coef, a, lam, 1.0)

    def _kept_step(self, k: list, delta, coef, a: float, before: float, after: float) -> list:
        """The kept ``[R^T, quad]`` after one rank-1 step, as a new list (for the new version).

        ``R^T <- after_wc (before_wc R^T + coef p^T)``, ``V <- after (before V + a p^2)``, the
        products ``r_i r_j`` anew; ``p = Psi delta_w`` (time-major) and ``before`` / ``after``
        scale the ``wc`` rows and ``V`` only (forgetting). New arrays: a prediction running
        meanwhile keeps a consistent state.
        """
        nc = self.n_context
        right = np.ascontiguousarray(delta[: self.n_weights].reshape(self.n_dims, -1).T)
        p = (self.promp.basis_matrix(k[2]) @ right).reshape(-1)  # (T D,), time-major
        rt = k[3]
        if before != 1.0:
            rt = rt * np.array([before] * nc + [1.0])[:, None]
        # one serial BLAS call (m n k = T D (C + 1), below OpenBLAS's threading threshold)
        rt = blas.dgemm(1.0, p[:, None], coef[None, :], beta=1.0, c=rt.T).T
        if after != 1.0:
            rt[:nc] *= after
        rt.setflags(write=False)
        quad = k[4]
        if quad is not None:
            p *= p
            p *= a
            v = np.add(quad[0] * before if before != 1.0 else quad[0], p, out=p)
            if after != 1.0:
                v *= after
            quad = _quad_rows(v, rt)
        return [self._rg, self._rg._version, k[2], rt, quad]

    def _kept_rows(self, cond: Conditioning, n_steps: int) -> NDArray[np.float64] | None:
        """The kept ``R^T`` at ``n_steps`` for :meth:`Conditioning.for_steps`, or None.

        Made once (:meth:`Conditioning.basis_rows`) for the state ``cond`` was built from, then
        kept current by :meth:`_learn`; any other change (remove, merge, reset, a prior change,
        a new accumulator) changes the accumulator's version, and the next prediction makes it
        anew. None with no degrees of freedom, and with a prior and forgetting.
        """
        k = self._kept_now(n_steps)
        if k is not None:
            return k[3]
        rg = self._rg
        if rg.dof <= 0.0 or cond.version != rg._version:
            return None
        if rg.has_prior and rg.forgetting != 1.0:
            return None
        rt = cond.basis_rows(self.promp.basis_matrix(n_steps))
        self._kept = [rg, rg._version, n_steps, rt, None]
        return rt

    def _kept_quad(self, cond: Conditioning, n_steps: int) -> NDArray[np.float64] | None:
        """The kept ``quad`` at ``n_steps`` (``V`` made once as ``Q @ triangles``), or None."""
        k = self._kept_now(n_steps)
        if k is None or cond.version != k[1]:
            return None
        quad = k[4]
        if quad is None:
            q = self.promp.basis_pairs(n_steps)
            if q is None:
                return None
            quad = k[4] = _quad_rows((q @ cond.triangles()[0]).reshape(-1), k[3])
        return quad

    def partial_fit(self, trajectory, context: ArrayLike) -> ContextualProMP:
        """Learn one demonstration: eq. 4, then the Welford update of eqs. 18-20; O(d^2).

        Args:
            trajectory: ``(n_steps, n_dims)`` (any ``n_steps >= 2``) or an object with
                ``.positions``.
            context: ``(n_context,)``.

        Returns:
            self.
        """
        self._learn(self._sample(trajectory, context))
        return self

    def partial_fit_weights(self, weights: ArrayLike, context: ArrayLike) -> ContextualProMP:
        """Learn one ``(n_weights,)`` weight vector with its context (eqs. 18-20)."""
        self._learn(np.concatenate([self.check_weights(weights), self._context(context)]))
        return self

    def fit(self, trajectories: Sequence, contexts: ArrayLike) -> ContextualProMP:
        """Reset the data (the prior stays) and :meth:`partial_fit` every pair in order.

        All inputs are checked first; on error the model is unchanged.
        """
        contexts = np.asarray(contexts, dtype=float)
        trajectories = list(trajectories)
        if contexts.ndim == 1 and self.n_context == 1:
            contexts = contexts[:, None]
        if contexts.ndim != 2 or contexts.shape != (len(trajectories), self.n_context):
            raise ShapeError(
                f"contexts must have shape ({len(trajectories)}, {self.n_context}), "
                f"got {contexts.shape}"
            )
        xs = [self._sample(t, c) for t, c in zip(trajectories, contexts, strict=True)]
        rg = self._rg.copy().reset()
        for x in xs:
            rg.update(x, checked=True)
        self._rg = rg
        self._cond = None
        return self

    def remove(self, trajectory, context: ArrayLike) -> ContextualProMP:
        """Undo one :meth:`partial_fit` with the same trajectory and context (exact inverse).

        With ``forgetting < 1`` only the most recent demonstration can be removed exactly.

        Raises:
            ValueError: if there is nothing to remove or the pair was not learned (the model is
                then unchanged).
        """
        self._unlearn(self._sample(trajectory, context))
        return self

    def remove_weights(self, weights: ArrayLike, context: ArrayLike) -> ContextualProMP:
        """Undo one :meth:`partial_fit_weights`."""
        self._unlearn(np.concatenate([self.check_weights(weights), self._context(context)]))
        return self

    def _unlearn(self, x: NDArray[np.float64]) -> None:
        """The inverse of :meth:`_learn` (the accumulator's exact downdate), kept rows too.

        With ``delta = x - mu``, ``k = kappa0 + n`` before the removal and ``b = k / (k - 1)``:
        ``Psi_n <- (Psi_n - b delta delta^T) / lambda`` and ``mu <- mu - delta / (k - 1)``
        (eqs. 18-19 solved for the previous state), so ``R_wc <- (R_wc - b p delta_c^T) /
        lambda``, ``R_mu <- R_mu - p / (k - 1)`` and ``V <- (V - b p^2) / lambda``. The kept
        statistics are dropped when the removal empties the data or the degrees of freedom.
        """
        rg = self._rg
        k = self._kept_now()
        if k is None:
            rg.remove(x)
            self._cond = self._kept = None
            return
        lam = rg.forgetting
        k0 = rg._prior_strength
        kn = k0 + rg._n
        mu = rg.mean if k0 > 0.0 else rg._mean  # (the removal replaces the array)
        rg.remove(x)  # raises if x is not held: nothing has changed then
        self._cond = None
        if rg._n <= 0.0 or rg.dof <= 0.0 or (k0 > 0.0 and lam != 1.0):
            self._kept = None
            return
        nw, nc = self.n_weights, self.n_context
        delta = x - mu
        b = kn / (kn - 1.0)
        coef = np.empty(nc + 1)  # -[b delta_c; 1 / (k - 1)]
        np.multiply(delta[nw:], -b, out=coef[:nc])
        coef[nc] = -1.0 / (kn - 1.0)
        self._kept = self._kept_step(k, delta, coef, -b, 1.0, 1.0 / lam)

    def reset(self) -> ContextualProMP:
        """Forget every demonstration (the prior stays). Returns self."""
        self._rg.reset()
        self._cond = None
        return self

    # ------------------------------------------------------------------ inference
    def conditioning(self) -> Conditioning:
        """The :class:`Conditioning` of the current state (built on first use after an update).

        Raises:
            NotFittedError: with no data and no prior.
            SingularContextError: if ``Sigma_cc + J`` is singular (``context_jitter = 0``) or,
                without a prior, a context coordinate barely varied.
        """
        cond = self._cond
        if cond is None:
            cond = self._cond = self._build_conditioning()
        return cond

    def _build_conditioning(self) -> Conditioning:
        rg = self._rg
        if not rg.is_fitted:
            self.require_fitted()
        promp = self.promp
        try:
            cond = Conditioning(rg.snapshot(), promp.n_dims, promp.n_basis, self.context_jitter)
            cond.version = rg._version
            return cond
        except np.linalg.LinAlgError as err:
            raise SingularContextError(
                f"the context covariance is singular after {self.n_samples_} "
                f"demonstration(s) with context_jitter={self.context_jitter}: teach more "
                "varied contexts, set a prior, or use context_jitter > 0"
            ) from err

    _conditioner = conditioning

    def clear_cache(self) -> ContextualProMP:
        """Drop the cached conditioning (as every update does); the next predict rebuilds it."""
        self._cond = None
        return self

    def regression_matrix(self) -> NDArray[np.float64]:
        """``(n_weights, n_context)`` ``K = Sigma_wc (Sigma_cc + J)^-1`` of eq. 12 (read-only)."""
        return readonly(self.conditioning().gain.copy())

    def context_factor(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(mu_c, L)``: the context mean and the lower Cholesky factor of ``Sigma_cc + J``."""
        cond = self.conditioning()
        return cond.mu_c, cond.chol

    def predict(
        self,
        context: ArrayLike,
        n_steps: int = 100,
        via_points: Sequence[ViaPoint] | None = None,
        *,
        out: NDArray[np.float64] | None = None,
    ) -> TrajectoryDistribution:
        """``p(tau | c)`` (eqs. 11-17) for a context ``(n_context,)`` or a batch ``(B, n_context)``.

        Args:
            context: the context(s).
            n_steps: samples of the returned trajectories (phase ``linspace(0, 1, n_steps)``).
            via_points: optional :class:`ViaPoint` s to condition on as well (after the context).
            out: without via points, an optional writable C-contiguous float64 array of shape
                ``(n_steps, n_dims)`` (or ``(B, n_steps, n_dims)``) to write the mean(s) into (it
                becomes ``.mean``); saves allocating fresh memory when predicting many contexts
                repeatedly.

        Returns:
            A :class:`TrajectoryDistribution`; ``.mean`` is ``(n_steps, n_dims)`` (or
            ``(B, n_steps, n_dims)``), ``.std`` likewise, ``.cov()`` on demand.

        Raises:
            NotFittedError: with no data and no prior (SingularContextError: see
                :meth:`conditioning`).
            ShapeError, NonFiniteError: for a bad context.
        """
        c = self._context(context, batch=True)
        cond = self.conditioning()
        if via_points:
            terms = cond.for_steps(self.promp, n_steps)
            return self._predict_via(c, cond, terms, via_points, evidence=False)[0]
        terms = cond._steps.get(n_steps)
        if terms is None:
            terms = cond.for_steps(self.promp, n_steps, self._kept_rows(cond, n_steps))
        mean, y = self._mean(c, cond, terms, out)
        promp = self.promp
        return TrajectoryDistribution.lazy(
            terms.psi,
            promp.n_dims,
            promp.noise_var,
            mean=mean,
            weight_mean_fn=lambda: cond.mu_w + y @ cond.rows,  # mu_w + K (c - mu_c), eq. 12
            weight_cov_fn=cond.cond_cov,
            std_fn=lambda: cond.std(promp, terms, self._kept_quad(cond, n_steps)),
        )

    def _mean(
        self, c, cond: Conditioning, terms: StepTerms, out
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The mean trajectory (eqs. 12 and 16) from the cached terms, and ``A_s^-1 (c - mu_c)``.

        One product of the step rows with ``[A_s^-1 (c - mu_c); 1]`` (``c1``, a new array: the
        lazy weight mean never sees the caller's ``c``); returns its first ``C`` entries ``y``
        (``K (c - mu_c) = Psi_n,wc y``).
        """
        n_steps, d = terms.psi.shape[0], self.n_dims
        nc = self.n_context
        rows = terms.rows
        if c.ndim == 1:
            dc = [x - m for x, m in zip(c.tolist(), cond._mu_c_f, strict=True)]
            y = cond.solve(dc)  # Python floats: a few us less than numpy for C <= 3
            _warn_if_far(math.sqrt(max(small.dot(dc, y), 0.0) / cond._scale))
            y.append(1.0)
            c1 = np.array(y)
            if out is None:
                mean = (c1 @ rows).reshape(n_steps, d)
                mean.setflags(write=False)
            else:
                mean = self._check_out(out, (n_steps, d))
                np.matmul(c1, rows, out=mean.reshape(-1))
            return mean, c1[:nc]
        b = c.shape[0]
        shape = (b, n_steps, d)
        c1 = np.empty((b, nc + 1))
        dc = c - cond.mu_c
        c1[:, :nc] = cond.solve_rows(dc)
        c1[:, nc] = 1.0
        if b:
            _warn_if_far(math.sqrt(float(cond.novelty_sq(dc, c1[:, :nc]).max())))
        if out is None:
            mean = (c1 @ rows).reshape(shape)
            mean.setflags(write=False)
        else:
            mean = self._check_out(out, shape)
            np.matmul(c1, rows, out=mean.reshape(b, -1))
        return mean, c1[:, :nc]

    def _predict_via(
        self,
        c,
        cond: Conditioning,
        terms: StepTerms,
        via_points: Sequence[ViaPoint],
        *,
        evidence: bool,
    ) -> tuple[TrajectoryDistribution, NDArray[np.float64] | float | None]:
        """``p(tau | c, via points)`` and ``log p(via points | c)`` (O(m d^2), no eigh)."""
        dc = c - cond.mu_c
        _warn_if_far(math.sqrt(float(np.max(cond.novelty_sq(dc, cond.solve_rows(dc))))))
        obs = via_point_blocks(self.promp.basis, self.n_dims, list(via_points))
        wm, wc_fn, log_ev = observe_blocks(
            cond.weight_mean(c), cond.cond_cov(), obs, evidence=evidence
        )
        dist = TrajectoryDistribution.lazy(
            terms.psi,
            self.n_dims,
            self.noise_var,
            weight_mean_fn=lambda: wm,
            weight_cov_fn=wc_fn,
        )
        return dist, log_ev

    def predict_via_points(
        self, context: ArrayLike, via_points: Sequence[ViaPoint], n_steps: int = 100
    ) -> tuple[TrajectoryDistribution, NDArray[np.float64] | float]:
        """:meth:`predict` with via points, plus ``log p(via points | c)`` (their evidence).

        The evidence is the log density of the observed values under the prediction for ``c``
        (observation noise included); a mixture weighs its components with it.
        """
        c = self._context(context, batch=True)
        cond = self.conditioning()
        terms = cond.for_steps(self.promp, n_steps)
        return self._predict_via(c, cond, terms, via_points, evidence=True)

    @staticmethod
    def _check_out(out, shape: tuple[int, ...]) -> NDArray[np.float64]:
        if not isinstance(out, np.ndarray) or out.shape != shape or out.dtype != np.float64:
            got = (getattr(out, "shape", None), getattr(out, "dtype", type(out).__name__))
            raise ShapeError(f"out must be a float64 array of shape {shape}, got {got}")
        if not (out.flags.c_contiguous and out.flags.writeable):
            raise ShapeError("out must be C-contiguous and writable")
        return out

    def trajectory_prior(self, n_steps: int = 100) -> TrajectoryDistribution:
        """``p(tau)`` (eqs. 7-9) of the weight marginal ``N(mu_w, Sigma_ww)`` of eq. 10."""
        self.require_fitted()
        nw = self.n_weights
        mean, cov = self.mean_, self.cov_
        return TrajectoryDistribution(
            self.promp.basis_matrix(int(n_steps)), mean[:nw], cov[:nw, :nw], self.noise_var
        )

    def predict_weights(self, context: ArrayLike) -> Gaussian:
        """``p(w | c) = N(mu_w|c, Sigma_w|c)`` of eqs. 12-13 for one ``(n_context,)`` context."""
        c = self._context(context)
        cond = self.conditioning()
        return Gaussian.trusted(cond.weight_mean(c), cond.cond_cov())

    def novelty(self, context: ArrayLike) -> float | NDArray[np.float64]:
        """Mahalanobis distance of ``context`` under ``p(c) = N(mu_c, Sigma_cc + J)``.

        About 1 for a context like the taught ones (``sqrt(n_context)`` on average), large for one
        far from them ("this one needs teaching"). A float for ``(n_context,)``, ``(B,)`` for a
        batch.
        """
        c = self._context(context, batch=True)
        cond = self.conditioning()
        dc = c - cond.mu_c
        d = np.sqrt(cond.novelty_sq(dc, cond.solve_rows(dc)))
        return float(d) if c.ndim == 1 else d

    # ------------------------------------------------------------------ copies and files
    def copy(self) -> ContextualProMP:
        """An independent deep copy (learning one does not change the other)."""
        out = ContextualProMP.__new__(ContextualProMP)
        out.promp = self.promp.unfitted_copy()  # (its basis caches: no new SVD)
        out.n_context = self.n_context
        out.context_jitter = self.context_jitter
        out._rg = rg = self._rg.copy()
        out._cond = None
        k = self._kept_now()
        if k is not None:  # (read-only arrays, replaced by every update: shared)
            out._kept = [rg, rg._version, k[2], k[3], k[4]]
        return out

    def to_state(self) -> tuple[dict[str, Any], dict[str, NDArray[np.float64]]]:
        """The exact state: a JSON-able header and named arrays (see :meth:`from_state`)."""
        arrays = self._rg.to_arrays()
        header = {
            "format": FILE_FORMAT,
            "schema_version": SCHEMA_VERSION,
            "n_dims": self.n_dims,
            "n_context": self.n_context,
            "n_basis": self.n_basis,
            "width": self.promp.width,
            "ridge": self.promp.ridge,
            "noise_var": self.noise_var,
            "context_jitter": self.context_jitter,
            "forgetting": self.forgetting,
            "n_fingerprints": int(arrays["fingerprints"].shape[0])
            if "fingerprints" in arrays
            else 0,
        }
        return header, arrays

    @staticmethod
    def file_limits(header: dict[str, Any], prefix: str = "") -> dict[str, int]:
        """``{array name: largest number of elements}`` a file with ``header`` may hold.

        Raises:
            ModelFileError: if the header's dimensions are missing or out of bounds.
        """
        modelfile.check_header(header, FILE_FORMAT, SCHEMA_VERSION)
        dim = modelfile.check_dims(header)
        n_prints = (
            modelfile.header_int(header, "n_fingerprints", 0, 10**8)
            if ("n_fingerprints" in header)
            else 0
        )
        return RunningGaussian.array_sizes(dim, n_prints, prefix)

    @classmethod
    def from_state(cls, header: dict[str, Any], arrays: dict[str, ArrayLike]) -> ContextualProMP:
        """Rebuild a model from :meth:`to_state` output.

        Raises:
            ModelFileError: if the header is foreign or from a newer schema, or the arrays are
                missing or inconsistent.
        """
        modelfile.check_header(header, FILE_FORMAT, SCHEMA_VERSION)
        modelfile.check_dims(header)
        try:
            model = cls(
                int(header["n_dims"]),
                int(header["n_context"]),
                n_basis=int(header["n_basis"]),
                width=float(header["width"]),
                noise_var=float(header["noise_var"]),
                ridge=float(header["ridge"]),
                context_jitter=float(header["context_jitter"]),
                forgetting=float(header["forgetting"]),
            )
            rg = RunningGaussian.from_arrays(arrays)
        except (KeyError, TypeError, ValueError, OverflowError) as err:
            raise ModelFileError(f"inconsistent model state: {err}") from err
        if rg.dim != model.dim or rg.forgetting != model.forgetting:
            raise ModelFileError(
                f"model state has dimension {rg.dim} (forgetting {rg.forgetting}); the header "
                f"implies {model.dim} (forgetting {model.forgetting})"
            )
        model._rg = rg
        return model

    def save(self, path: str | os.PathLike) -> Path:
        """Write the model to ``path`` (an ``.npz``: arrays plus a JSON header; no pickle).

        The file is written to a temporary name and renamed, so a crash never leaves half a
        file under ``path``. The name is used as given (no suffix added).

        Returns:
            The path written.
        """
        return modelfile.write(path, *self.to_state())

    @classmethod
    def load(cls, path: str | os.PathLike) -> ContextualProMP:
        """Read a model written by :meth:`save`; learning resumes exactly where it stopped.

        Reading is bounded by what the header implies (see :mod:`incremp.core.modelfile`);
        ``skill.*`` entries and header keys of a skill export are ignored.

        Raises:
            FileNotFoundError: if ``path`` does not exist.
            ModelFileError: if the file is truncated, not an incremp model, too large for its
                header, or from a newer schema.
        """
        header, arrays = modelfile.read(path, cls.file_limits)
        return cls.from_state(header, arrays)
