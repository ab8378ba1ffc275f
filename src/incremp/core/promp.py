"""Probabilistic Movement Primitives (eqs. 2-9) and conditioning on via points.

The weights of one trajectory (eq. 4), the trajectory distribution (eqs. 7-9), via points.

Layouts used throughout:

* a trajectory is ``(n_steps, n_dims)``, sampled uniformly over the movement, phase
  ``z = linspace(0, 1, n_steps)``;
* a weight vector is ``(n_dims * n_basis,)`` and **DoF-major**: ``w[d * N:(d + 1) * N]`` are the
  weights of degree of freedom ``d``, so ``trajectory[:, d] = Psi @ w[d * N:(d + 1) * N]``;
* a flattened trajectory (the rows/columns of :meth:`TrajectoryDistribution.cov`) is
  **time-major**, ``trajectory.ravel()``: entry ``t * n_dims + d``.

Eq. 4 is solved through the SVD of the basis matrix ``Psi = U S V^T``, never through the normal
equations (whose condition number is the square of ``Psi``'s: 2e15 at bases 2 spacings wide).
``w = V f(S) (U^T tau)``, the two factors applied one after the other. With ``ridge = 0`` (the
default) ``f(s) = 1 / s`` above ``numpy.linalg.lstsq``'s cutoff ``eps * max(n_steps, N) * s_max``
and the directions below it are dropped: the least-squares solution of minimum norm, within 1e-8
(relative fit residual) of ``lstsq`` for demonstration-like trajectories up to bases 4 spacings
wide (tested). With ``ridge > 0`` it is the Tikhonov filter ``f(s) = s / (s^2 + lambda)`` with
``lambda = ridge * mean(s^2)`` (relative, so independent of ``n_steps``). The factors are
computed once per ``n_steps`` and cached (8 lengths), since demonstrations may differ in length.
"""

from __future__ import annotations

import functools
import math
import threading
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from incremp.core.basis import NormalizedGaussianBasis, phase
from incremp.core.gaussian import Gaussian, psd_factor, readonly, symmetrize
from incremp.core.running import (
    GEMM_SERIAL_MAX,
    MAX_MAGNITUDE,
    RunningGaussian,
    check_magnitude,
    check_values,
)
from incremp.core.threads import single_threaded
from incremp.errors import NotFittedError, ShapeError, check_finite

#: Default relative ridge of eq. 4 (0: the minimum-norm least-squares solution, see above).
DEFAULT_RIDGE = 0.0
#: Default observation noise variance ``sigma^2`` of eq. 2 (trajectory units squared).
DEFAULT_NOISE_VAR = 1e-6
#: Default noise variance of a via point.
DEFAULT_VIA_NOISE_VAR = 1e-6
#: How many ``n_steps`` the basis matrix and projection caches hold (32 kB each at 100 steps).
CACHE_SIZE = 8
#: Most entries the process-wide cache of :func:`basis_pairs` holds over all its entries (512 kB:
#: e.g. 100, 150 and 200 steps at 20 bases); a larger single entry is not cached and its stds take
#: the batched path. Shared by every model with the same basis (all components of a mixture).
PAIRS_CACHE_ELEMENTS = 65_536
_pairs_cache: OrderedDict[tuple[int, float, int], NDArray[np.float64]] = OrderedDict()
_pairs_lock = threading.Lock()


def positions(trajectory) -> NDArray[np.float64]:
    """The positions of a trajectory given as an array or an object with ``.positions``."""
    return np.asarray(getattr(trajectory, "positions", trajectory), dtype=float)


# ---------------------------------------------------------------------------------------------
# Via points
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class ViaPoint:
    """An observation of the trajectory (or its phase derivative) at one phase.

    Prefer the constructors :meth:`position` and :meth:`velocity`.

    Attributes:
        phase: phase ``z`` in ``[0, 1]`` (``t / duration``).
        value: ``(k,)`` observed values for the DoFs in ``dims``.
        derivative: 0 for a position, 1 for ``d tau / dz`` (phase velocity).
        noise_var: scalar or ``(k,)`` observation noise variance (>= 0).
        dims: the ``k`` DoF indices observed, or None for all DoFs (then ``k = n_dims``).
    """

    phase: float
    value: NDArray[np.float64]
    derivative: int = 0
    noise_var: float | NDArray[np.float64] = DEFAULT_VIA_NOISE_VAR
    dims: tuple[int, ...] | None = None

    def __post_init__(self):
        z = float(self.phase)
        if not (np.isfinite(z) and -1e-12 <= z <= 1.0 + 1e-12):
            raise ValueError(f"via point phase must be in [0, 1], got {self.phase!r}")
        object.__setattr__(self, "phase", z)
        value = np.atleast_1d(np.array(self.value, dtype=float))
        if value.ndim != 1:
            raise ShapeError(f"via point value must be 1-D, got shape {value.shape}")
        check_finite("via point value", value)
        check_magnitude("via point value", value)
        object.__setattr__(self, "value", readonly(value))
        if self.derivative not in (0, 1):
            raise ValueError(f"via point derivative must be 0 or 1, got {self.derivative!r}")
        noise = np.array(self.noise_var, dtype=float)
        if noise.ndim == 0:
            noise = np.full(value.shape, float(noise))
        if noise.shape != value.shape:
            raise ShapeError(
                f"via point noise_var must be scalar or {value.shape}, got {noise.shape}"
            )
        if not np.all(np.isfinite(noise) & (noise >= 0)):
            raise ValueError(f"via point noise_var must be finite and >= 0, got {noise}")
        object.__setattr__(self, "noise_var", readonly(noise))
        if self.dims is not None:
            dims = tuple(int(d) for d in self.dims)
            if len(dims) != value.shape[0] or len(set(dims)) != len(dims):
                raise ShapeError(f"via point dims {dims} must be {value.shape[0]} distinct indices")
            object.__setattr__(self, "dims", dims)

    @classmethod
    def position(
        cls,
        phase: float,
        value: ArrayLike,
        *,
        noise_var: float | ArrayLike = DEFAULT_VIA_NOISE_VAR,
        dims: Sequence[int] | None = None,
    ) -> ViaPoint:
        """A position via point ``tau(z) = value``."""
        return cls(phase, value, 0, noise_var, None if dims is None else tuple(dims))

    @classmethod
    def velocity(
        cls,
        phase: float,
        value: ArrayLike,
        *,
        duration: float = 1.0,
        noise_var: float | ArrayLike = DEFAULT_VIA_NOISE_VAR,
        dims: Sequence[int] | None = None,
    ) -> ViaPoint:
        """A velocity via point ``d tau / dt = value`` for a movement lasting ``duration``.

        Since ``z = t / duration``, ``d tau / dz = duration * d tau / dt``; the value and the
        noise (``noise_var`` in (units/s)^2) are converted accordingly.
        """
        duration = float(duration)
        if not (np.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be positive, got {duration!r}")
        v = np.asarray(value, dtype=float) * duration
        nv = np.asarray(noise_var, dtype=float) * duration**2
        return cls(phase, v, 1, nv, None if dims is None else tuple(dims))


class Observation:
    """The linear observation ``y = H w + eps`` of via points, kept in its block form.

    Row ``r`` of ``H`` is zero but for the basis vector ``psi[r]`` in the columns of DoF
    ``dims[r]`` (``dims[r] * N`` to ``(dims[r] + 1) * N``), so ``H Sigma`` is ``m`` products
    ``psi[r] @ Sigma[block(dims[r])]`` (O(m N d) instead of the dense O(m d^2)).

    Attributes:
        dims: ``(m,)`` DoF of each row.
        psi: ``(m, N)`` basis vector of each row (``(1, N)`` when :attr:`shared`).
        y: ``(m,)`` observed values.
        noise: ``(m,)`` observation noise variances.
        n_dims: DoFs of the weight vector.
        shared: True when there is one basis vector for DoFs ``0 .. n_dims - 1`` in order (one
            via point of every DoF): then ``H Sigma`` is a single product.
    """

    __slots__ = ("dims", "psi", "y", "noise", "n_dims", "shared")

    def __init__(self, dims, psi, y, noise, n_dims: int, shared: bool):
        self.dims, self.psi, self.y, self.noise = dims, psi, y, noise
        self.n_dims, self.shared = n_dims, shared

    @property
    def m(self) -> int:
        """Number of observed values."""
        return self.dims.shape[0]

    def dense(self) -> NDArray[np.float64]:
        """The ``(m, n_dims * N)`` matrix ``H``."""
        m, n = self.dims.shape[0], self.psi.shape[1]
        h = np.zeros((m, self.n_dims, n))
        h[np.arange(m), self.dims] = self.psi
        return h.reshape(m, self.n_dims * n)

    def times_cov(self, cov: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(m, d)`` ``H cov`` for a ``(d, d)`` ``cov`` (``d = n_dims * N``)."""
        n = self.psi.shape[1]
        cov3 = cov.reshape(self.n_dims, n, cov.shape[1])
        if self.shared:
            return np.matmul(self.psi[0], cov3)
        return np.matmul(self.psi[:, None, :], cov3[self.dims])[:, 0, :]

    def apply(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """``x H^T`` for ``x`` of shape ``(..., d)``: ``(..., m)``."""
        n = self.psi.shape[1]
        x3 = x.reshape(x.shape[:-1] + (self.n_dims, n))
        if self.shared:
            return x3 @ self.psi[0]
        return np.einsum("...rn,rn->...r", x3[..., self.dims, :], self.psi)


def via_point_blocks(
    basis: NormalizedGaussianBasis, n_dims: int, via_points: Sequence[ViaPoint]
) -> Observation:
    """The :class:`Observation` of a list of via points (one row per observed DoF of each).

    Raises:
        TypeError: for an entry that is not a :class:`ViaPoint`; ShapeError: for a via point whose
            values or dims do not match ``n_dims``.
    """
    if len(via_points) == 1:  # the common case, checked without building lists
        vp = via_points[0]
        if isinstance(vp, ViaPoint) and vp.dims is None and vp.value.shape[0] == n_dims:
            psi = basis.at(vp.phase, vp.derivative)
            return Observation(_all_dims(n_dims), psi[None], vp.value, vp.noise_var, n_dims, True)
    dims: list[int] = []
    psis = []
    for vp in via_points:
        if not isinstance(vp, ViaPoint):
            raise TypeError(f"via points must be ViaPoint objects, got {type(vp).__name__}")
        k = vp.value.shape[0]
        if vp.dims is None:
            if k != n_dims:
                raise ShapeError(
                    f"via point at phase {vp.phase} has value shape {vp.value.shape} and dims "
                    f"None; expected {n_dims} values or dims within [0, {n_dims})"
                )
            dims.extend(range(n_dims))
        elif len(vp.dims) != k or not all(0 <= d < n_dims for d in vp.dims):
            raise ShapeError(
                f"via point at phase {vp.phase} has value shape {vp.value.shape} and dims "
                f"{vp.dims}; expected {n_dims} values or dims within [0, {n_dims})"
            )
        else:
            dims.extend(vp.dims)
        psis.append((k, basis.at(vp.phase, vp.derivative)))
    n = basis.n_basis
    if len(via_points) == 1:
        vp = via_points[0]
        k, psi = psis[0]
        if vp.dims is None or tuple(vp.dims) == tuple(range(n_dims)):  # one psi for all DoFs
            return Observation(_all_dims(n_dims), psi[None], vp.value, vp.noise_var, n_dims, True)
        return Observation(
            np.array(dims, dtype=np.intp),
            np.broadcast_to(psi, (k, n)),
            vp.value,
            vp.noise_var,
            n_dims,
            False,
        )
    rows = np.empty((len(dims), n))
    r = 0
    for k, psi in psis:
        rows[r : r + k] = psi
        r += k
    y = np.concatenate([vp.value for vp in via_points]) if via_points else np.zeros(0)
    noise = np.concatenate([vp.noise_var for vp in via_points]) if via_points else np.zeros(0)
    return Observation(np.array(dims, dtype=np.intp), rows, y, noise, n_dims, False)


@functools.lru_cache(maxsize=16)
def _all_dims(n_dims: int) -> NDArray[np.intp]:
    return readonly(np.arange(n_dims))


def via_point_rows(
    basis: NormalizedGaussianBasis, n_dims: int, via_points: Sequence[ViaPoint]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The linear observation model ``y = H w + eps`` of a list of via points.

    Returns:
        ``(H, y, noise)``: ``(m, n_dims * N)``, ``(m,)`` and ``(m,)`` with one row per observed
        DoF of every via point (the dense form of :func:`via_point_blocks`).
    """
    obs = via_point_blocks(basis, n_dims, via_points)
    return obs.dense(), obs.y, obs.noise


def condition_on_observations(
    mean: NDArray[np.float64],
    cov: NDArray[np.float64],
    h: NDArray[np.float64],
    y: NDArray[np.float64],
    noise: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Bayesian update of ``N(mean, cov)`` with ``y = H w + eps``, ``eps ~ N(0, diag(noise))``.

    All observations are used at once (one Cholesky of ``H cov H^T + diag(noise)``, with a
    relative jitter of 1e-12 so that exact (zero-noise) observations are allowed). O(m d^2) for
    ``m`` observed values: no eigendecomposition; the posterior covariance ``cov - B^T B`` is
    symmetrized (PSD up to rounding).

    Args:
        mean: ``(d,)`` or ``(B, d)`` prior means (one covariance for all).
        cov: ``(d, d)`` prior covariance.
        h: ``(m, d)`` observation matrix (see :func:`via_point_rows`).
        y: ``(m,)`` observed values.
        noise: ``(m,)`` observation noise variances.

    Returns:
        ``(mean, cov)``: posterior means (same shape as ``mean``) and a symmetric covariance.
    """
    new_mean, new_cov, _ = observe(mean, cov, h, y, noise)
    return new_mean, new_cov()


def observe(
    mean: NDArray[np.float64],
    cov: NDArray[np.float64],
    h: NDArray[np.float64],
    y: NDArray[np.float64],
    noise: NDArray[np.float64],
    *,
    evidence: bool = False,
) -> tuple[
    NDArray[np.float64], Callable[[], NDArray[np.float64]], NDArray[np.float64] | float | None
]:
    """:func:`condition_on_observations` with a lazy covariance, plus ``log p(y)``.

    The posterior mean costs O(m d) after ``H cov`` (O(m d^2) flops as one product); the
    posterior covariance ``cov - B^T B`` (O(m d^2)) is computed when the returned function is
    first called. Products large enough for OpenBLAS to split over its threads run on one BLAS
    thread (:mod:`incremp.core.threads`): on a busy machine the split is slower.

    Returns:
        ``(mean, cov_fn, log_evidence)``; ``cov_fn()`` gives the symmetric posterior
        covariance (computed once); ``log_evidence`` (only with ``evidence=True``, else None)
        is a float, or ``(B,)`` for ``B`` means (the log density of ``y`` under
        ``N(H mean, H cov H^T + diag(noise))``).
    """
    if h.shape[0] == 0:
        return _observe_nothing(mean, cov, evidence)
    if h.shape[0] * cov.shape[0] ** 2 <= GEMM_SERIAL_MAX:
        return _observe(mean, cov, _Dense(h), y, noise, evidence)
    with single_threaded():
        return _observe(mean, cov, _Dense(h), y, noise, evidence)


def observe_blocks(
    mean: NDArray[np.float64],
    cov: NDArray[np.float64],
    obs: Observation,
    *,
    evidence: bool = False,
) -> tuple[
    NDArray[np.float64], Callable[[], NDArray[np.float64]], NDArray[np.float64] | float | None
]:
    """:func:`observe` with ``H`` in its block form: ``H cov`` in O(m N d), not O(m d^2).

    The same algebra and results as ``observe(mean, cov, obs.dense(), obs.y, obs.noise)``
    (tested); its products are small enough to run on the calling thread, so no thread guard
    is needed but for the posterior covariance (which has its own).
    """
    if obs.m == 0:
        return _observe_nothing(mean, cov, evidence)
    return _observe(mean, cov, obs, obs.y, obs.noise, evidence)


def _observe_nothing(mean, cov, evidence):
    zero = 0.0 if mean.ndim == 1 else np.zeros(mean.shape[0])
    return mean.copy(), _once(lambda: symmetrize(cov)), zero if evidence else None


class _Dense:
    """A dense ``H`` with the two products :func:`_observe` needs (as :class:`Observation`)."""

    __slots__ = ("h",)

    def __init__(self, h: NDArray[np.float64]):
        self.h = h

    def times_cov(self, cov: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.h @ cov

    def apply(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        return x @ self.h.T


def _observe(mean, cov, obs, y, noise, evidence):
    m = y.shape[0]
    hs = obs.times_cov(cov)  # (m, d)
    # G = H cov H^T + diag(noise): symmetric up to rounding, LAPACK reads its lower half
    gram = np.ascontiguousarray(obs.apply(hs))  # contiguous for the diagonal view
    diag = gram.reshape(-1)[:: m + 1]  # a view (``gram.flat`` indexing is 3x slower)
    diag += noise
    diag += 1e-12 * max(float(gram.trace()) / m, 0.0)
    resid = y - obs.apply(mean)  # (m,) or (B, m)
    # one LAPACK call: the Cholesky factor of G and alpha = G^-1 resid
    chol, alpha, info = _posv(gram, resid.T, lower=1, overwrite_a=1, overwrite_b=0)
    if info != 0:
        raise np.linalg.LinAlgError(
            "the via points are contradictory or redundant with zero noise (H Sigma H^T + "
            "diag(noise) is singular): give them a noise_var > 0"
        )
    new_mean = alpha.T @ hs
    new_mean += mean
    if not evidence:
        return new_mean, _posterior_cov(cov, hs, chol), None
    logdet = 2.0 * sum(math.log(v) for v in np.diag(chol).tolist())
    quad = np.sum(resid.T * alpha, axis=0)
    log_ev = -0.5 * (quad + logdet + m * math.log(2.0 * math.pi))
    return (
        new_mean,
        _posterior_cov(cov, hs, chol),
        float(log_ev) if np.ndim(log_ev) == 0 else log_ev,
    )


def _observe_shared(mean, cov, psi, y, noise):
    """:func:`_observe` for one via point of every DoF (``H = I_D (x) psi^T``), one mean.

    The same algebra in fewer numpy calls: ``H cov`` is ``psi @ cov`` per DoF block (one
    batched product), ``G = (H cov) H^T`` and ``H mean`` likewise.
    """
    n_dims, n = y.shape[0], psi.shape[0]
    hs = psi @ cov.reshape(n_dims, n, -1)  # (D, d), contiguous
    gram = hs.reshape(n_dims, n_dims, n) @ psi  # (D, D), contiguous
    diag = gram.reshape(-1)[:: n_dims + 1]
    diag += noise
    diag += 1e-12 * max(float(gram.trace()) / n_dims, 0.0)
    resid = y - mean.reshape(n_dims, n) @ psi
    chol, alpha, info = _posv(gram, resid, lower=1, overwrite_a=1, overwrite_b=1)
    if info != 0:
        raise np.linalg.LinAlgError(
            "the via points are contradictory or redundant with zero noise (H Sigma H^T + "
            "diag(noise) is singular): give them a noise_var > 0"
        )
    new_mean = alpha @ hs
    new_mean += mean
    return new_mean, _posterior_cov(cov, hs, chol)


def _posterior_cov(cov, hs, chol) -> Callable[[], NDArray[np.float64]]:
    """The lazy ``cov - (H cov)^T G^-1 H cov`` from ``hs = H cov`` and ``G``'s factor."""

    def posterior_cov() -> NDArray[np.float64]:
        # L^-1 H cov, so that cov - b^T b = cov - (H cov)^T G^-1 H cov. dtrtri inverts the
        # m x m factor in place of its lower half (dposv left G's upper half in ``chol``, hence
        # the tril); not dtrtrs on the (m, d) right side, which OpenBLAS splits over its threads
        # (4-8 ms instead of 0.1 ms on a busy machine, measured)
        inv, _ = scipy.linalg.lapack.dtrtri(chol, lower=1)
        b = np.tril(inv) @ hs
        if hs.shape[0] * cov.shape[0] ** 2 <= GEMM_SERIAL_MAX:
            out = b.T @ b
        else:
            with single_threaded():
                out = b.T @ b
        np.subtract(cov, out, out=out)
        return symmetrize(out)

    return _once(posterior_cov)


_posv = scipy.linalg.lapack.dposv


def _once(fn: Callable[[], NDArray[np.float64]]) -> Callable[[], NDArray[np.float64]]:
    """``fn`` computed on the first call only; later calls return the same read-only array."""
    box: list[NDArray[np.float64]] = []

    def get() -> NDArray[np.float64]:
        if not box:
            box.append(readonly(fn()))
        return box[0]

    return get


# ---------------------------------------------------------------------------------------------
# Trajectory distribution
# ---------------------------------------------------------------------------------------------
class TrajectoryDistribution:
    """The Gaussian over trajectories of eqs. 7-9 (or 15-17 after conditioning on a context).

    ``mean = Psi mu_w`` and ``Sigma_tau = sigma^2 I + Psi Sigma_w Psi^T``, with ``Psi`` the block
    basis matrix. For a batch of ``B`` weight means (one per context) the covariance is shared.
    Computed lazily: ``.std`` needs only the diagonal blocks of ``Sigma_w``; the full
    ``(n_steps * n_dims)^2`` matrix is formed only by :meth:`cov`.

    Args:
        psi: ``(n_steps, N)`` basis matrix.
        weight_mean: ``(n_dims * N,)`` or ``(B, n_dims * N)`` DoF-major weight means.
        weight_cov: ``(n_dims * N, n_dims * N)`` weight covariance (symmetric PSD).
        noise_var: ``sigma^2`` of eq. 2.
    """

    __slots__ = (
        "_psi",
        "_n_dims",
        "_noise_var",
        "_mean",
        "_std",
        "_weight_mean",
        "_weight_cov",
        "_mean_fn",
        "_weight_mean_fn",
        "_weight_cov_fn",
        "_std_fn",
    )

    def __init__(
        self, psi: ArrayLike, weight_mean: ArrayLike, weight_cov: ArrayLike, noise_var: float
    ):
        psi = np.array(psi, dtype=float)
        wm = np.array(weight_mean, dtype=float)
        wc = np.array(weight_cov, dtype=float)
        if psi.ndim != 2:
            raise ShapeError(f"psi must be (n_steps, n_basis), got shape {psi.shape}")
        n_basis = psi.shape[1]
        if wm.ndim not in (1, 2) or wm.shape[-1] % n_basis:
            raise ShapeError(
                f"weight_mean must be (n_dims * {n_basis},) or (B, n_dims * {n_basis}), "
                f"got {wm.shape}"
            )
        dn = wm.shape[-1]
        if wc.shape != (dn, dn):
            raise ShapeError(f"weight_cov must have shape ({dn}, {dn}), got {wc.shape}")
        for name, a in (("psi", psi), ("weight_mean", wm), ("weight_cov", wc)):
            check_finite(name, a)
        noise_var = float(noise_var)
        if not (np.isfinite(noise_var) and noise_var >= 0):
            raise ValueError(f"noise_var must be finite and >= 0, got {noise_var!r}")
        self._init(psi, dn // n_basis, noise_var)
        self._weight_mean = readonly(wm)
        self._weight_cov = readonly(wc)

    def _init(self, psi, n_dims, noise_var) -> None:
        self._psi = psi
        self._n_dims = n_dims
        self._noise_var = noise_var
        self._mean = self._std = self._weight_mean = self._weight_cov = None
        self._mean_fn = self._weight_mean_fn = self._weight_cov_fn = self._std_fn = None

    @classmethod
    def lazy(
        cls,
        psi: NDArray[np.float64],
        n_dims: int,
        noise_var: float,
        *,
        mean: NDArray[np.float64] | None = None,
        weight_mean_fn: Callable[[], NDArray[np.float64]],
        weight_cov_fn: Callable[[], NDArray[np.float64]],
        std_fn: Callable[[], NDArray[np.float64]] | None = None,
    ) -> TrajectoryDistribution:
        """A fast constructor for the models' predictions, without validation.

        The caller guarantees the shapes; everything but ``mean`` is computed on demand by the
        functions given.
        """
        out = cls.__new__(cls)
        out._init(psi, n_dims, noise_var)
        out._mean = mean
        out._weight_mean_fn = weight_mean_fn
        out._weight_cov_fn = weight_cov_fn
        out._std_fn = std_fn
        return out

    def __repr__(self) -> str:
        b = "" if self.batch_size is None else f", batch_size={self.batch_size}"
        return f"TrajectoryDistribution(n_steps={self.n_steps}, n_dims={self.n_dims}{b})"

    @property
    def n_steps(self) -> int:
        """Number of time steps ``T``."""
        return self._psi.shape[0]

    @property
    def n_dims(self) -> int:
        """Number of degrees of freedom."""
        return self._n_dims

    @property
    def noise_var(self) -> float:
        """``sigma^2`` (eq. 2)."""
        return self._noise_var

    @property
    def phase(self) -> NDArray[np.float64]:
        """``(n_steps,)`` phases ``linspace(0, 1, n_steps)``."""
        return phase(self.n_steps)

    @property
    def weight_mean(self) -> NDArray[np.float64]:
        """``(n_dims * N,)`` or ``(B, n_dims * N)`` weight means (read-only)."""
        if self._weight_mean is None:
            self._weight_mean = readonly(np.asarray(self._weight_mean_fn()))
        return self._weight_mean

    @property
    def weight_cov(self) -> NDArray[np.float64]:
        """``(n_dims * N, n_dims * N)`` symmetric PSD weight covariance (read-only)."""
        if self._weight_cov is None:
            self._weight_cov = self._weight_cov_fn()
        return self._weight_cov

    @property
    def batch_size(self) -> int | None:
        """``B`` for a batch, None for a single distribution."""
        if self._mean is not None:
            return self._mean.shape[0] if self._mean.ndim == 3 else None
        wm = self.weight_mean
        return wm.shape[0] if wm.ndim == 2 else None

    @property
    def mean(self) -> NDArray[np.float64]:
        """``(n_steps, n_dims)`` mean trajectory (eq. 8 / 16); ``(B, n_steps, n_dims)`` batched."""
        if self._mean is None:
            w = self.weight_mean
            n = self._psi.shape[1]
            wd = w.reshape(w.shape[:-1] + (self._n_dims, n))
            self._mean = readonly(np.matmul(self._psi, np.swapaxes(wd, -1, -2)))
        return self._mean

    @property
    def std(self) -> NDArray[np.float64]:
        """Marginal standard deviations, same shape as :attr:`mean` (read-only).

        ``sqrt(sigma^2 + diag(Psi_d Sigma_w,dd Psi_d^T))`` from the diagonal DoF blocks only.
        """
        if self._std is None:
            if self._std_fn is not None:
                std = self._std_fn()
            else:
                std = marginal_std(self._psi, self.weight_cov, self._n_dims, self._noise_var)
            b = self.batch_size
            if b is not None:
                std = np.broadcast_to(std, (b,) + std.shape)
            self._std = readonly(std) if std.flags.writeable else std
        return self._std

    @property
    def var(self) -> NDArray[np.float64]:
        """Marginal variances (``std ** 2``)."""
        return self.std**2

    def cov(self) -> NDArray[np.float64]:
        """The full ``(n_steps * n_dims, n_steps * n_dims)`` covariance (eq. 9 / 17), time-major.

        Rows and columns follow ``mean.ravel()`` (entry ``t * n_dims + d``). Formed from a PSD
        factor of ``Sigma_w``, hence exactly symmetric and PSD (positive definite if
        ``noise_var > 0``). Shared by every member of a batch.
        """
        factor = psd_factor(self.weight_cov)  # (D N, r): Cholesky, eigh only if singular
        n = self._psi.shape[1]
        blocks = factor.reshape(self._n_dims, n, -1)
        a = np.matmul(self._psi, blocks)  # (D, T, r)
        a = np.swapaxes(a, 0, 1).reshape(self.n_steps * self._n_dims, -1)
        out = a @ a.T
        out = 0.5 * (out + out.T)
        out[np.diag_indices_from(out)] += self._noise_var
        return out

    def weights(self) -> Gaussian:
        """The weight distribution ``N(mu_w, Sigma_w)`` (single distributions only)."""
        if self.batch_size is not None:
            raise ShapeError("weights() of a batch: index weight_mean instead")
        return Gaussian(self.weight_mean, self.weight_cov)

    def sample(self, rng: np.random.Generator, n: int | None = None) -> NDArray[np.float64]:
        """Sample trajectories ``(n_steps, n_dims)`` (or ``(n, n_steps, n_dims)``), noise included.

        Single distributions only.
        """
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        if self.batch_size is not None:
            raise ShapeError("sample() of a batch is not supported; predict one context")
        w = Gaussian(self.weight_mean, self.weight_cov).sample(rng, 1 if n is None else n)
        nb = self._psi.shape[1]
        tau = np.matmul(self._psi, np.swapaxes(w.reshape(w.shape[0], self._n_dims, nb), 1, 2))
        if self._noise_var > 0:
            tau = tau + np.sqrt(self._noise_var) * rng.standard_normal(tau.shape)
        return tau[0] if n is None else tau


def basis_pairs(basis: NormalizedGaussianBasis, n_steps: int) -> NDArray[np.float64] | None:
    """``(n_steps, P)`` products ``q_t,p = w_p psi_t,i_p psi_t,j_p`` over the basis pairs.

    The pairs ``p`` are the ``P = N (N + 1) / 2`` upper-triangle index pairs ``i_p <= j_p``
    (:func:`basis_pair_indices`), ``w_p = 2`` off the diagonal and 1 on it, so that
    ``psi_t^T A psi_t = q_t . (A's upper triangle)`` for any symmetric ``A``: the marginal
    variances of every step and DoF are one matrix product ``Q @ triangles`` (half the flops of
    ``Psi @ A`` summed against ``Psi``, and no reduction). ``Q`` depends only on the basis, so it
    is kept in one process-wide cache of at most :data:`PAIRS_CACHE_ELEMENTS` entries (least
    recently used first out); None for a step count too large for it.
    """
    key = (basis.n_basis, float(basis.width), int(n_steps))
    with _pairs_lock:
        q = _pairs_cache.get(key)
        if q is not None:
            _pairs_cache.move_to_end(key)
            return q
    i, j, w = basis_pair_indices(basis.n_basis)
    if n_steps * i.shape[0] > PAIRS_CACHE_ELEMENTS:
        return None
    psi = basis.matrix(phase(n_steps))
    q = psi[:, i]
    q *= psi[:, j]
    q *= w
    readonly(q)
    with _pairs_lock:
        _pairs_cache[key] = q
        total = sum(a.size for a in _pairs_cache.values())
        while total > PAIRS_CACHE_ELEMENTS:
            total -= _pairs_cache.popitem(last=False)[1].size
    return q


@functools.lru_cache(maxsize=16)
def basis_pair_indices(
    n_basis: int,
) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.float64]]:
    """``(i, j, w)``: the ``N (N + 1) / 2`` pairs ``i <= j`` and their weights (2 off-diagonal)."""
    i, j = np.triu_indices(n_basis)
    w = np.where(i == j, 1.0, 2.0)
    return readonly(i), readonly(j), readonly(w)


def marginal_std(
    psi: NDArray[np.float64], weight_cov: NDArray[np.float64], n_dims: int, noise_var: float
) -> NDArray[np.float64]:
    """``(n_steps, n_dims)`` ``sqrt(noise_var + diag(Psi Sigma_dd Psi^T))``, no T x T matrix."""
    n = psi.shape[1]
    blocks = np.stack([weight_cov[d * n : (d + 1) * n, d * n : (d + 1) * n] for d in range(n_dims)])
    var = np.sum(np.matmul(psi, blocks) * psi, axis=2).T  # (D, T, N) -> (T, D)
    return np.sqrt(noise_var + np.clip(var, 0.0, None))


# ---------------------------------------------------------------------------------------------
# ProMP
# ---------------------------------------------------------------------------------------------
class ProMP:
    """A ProMP over ``n_dims`` degrees of freedom with ``n_basis`` normalized Gaussians each.

    Args:
        n_dims: degrees of freedom (joints, or x/y).
        n_basis: basis functions per DoF (``N``; the paper uses 20).
        width: basis width in phase units (None: see :class:`NormalizedGaussianBasis`).
        ridge: relative ridge of eq. 4 (see the module docstring).
        noise_var: observation noise variance ``sigma^2`` of eq. 2.

    Attributes:
        basis: the :class:`NormalizedGaussianBasis`.
        weight_mean_, weight_cov_, n_samples_: set by :meth:`fit` (eq. 5).
    """

    def __init__(
        self,
        n_dims: int,
        n_basis: int = 20,
        width: float | None = None,
        ridge: float = DEFAULT_RIDGE,
        noise_var: float = DEFAULT_NOISE_VAR,
    ):
        if isinstance(n_dims, bool) or not isinstance(n_dims, int | np.integer) or n_dims < 1:
            raise ValueError(f"n_dims must be a positive integer, got {n_dims!r}")
        self.n_dims = int(n_dims)
        self.basis = NormalizedGaussianBasis(n_basis, width)
        ridge = float(ridge)
        if not (np.isfinite(ridge) and ridge >= 0):
            raise ValueError(f"ridge must be finite and >= 0, got {ridge!r}")
        self.ridge = ridge
        noise_var = float(noise_var)
        if not (np.isfinite(noise_var) and noise_var >= 0):
            raise ValueError(f"noise_var must be finite and >= 0, got {noise_var!r}")
        self.noise_var = noise_var
        self._psi_cache: OrderedDict[int, NDArray] = OrderedDict()
        self._psi_t_cache: OrderedDict[int, NDArray] = OrderedDict()
        self._proj_cache: OrderedDict[int, NDArray] = OrderedDict()
        self._fitted: RunningGaussian | None = None
        self._fitted_gaussian: Gaussian | None = None

    def unfitted_copy(self) -> ProMP:
        """A new, unfitted ProMP with the same basis, ridge and noise.

        It starts with this one's cached basis matrices and eq. 4 factors (read-only arrays of
        the basis alone: a copy of a model needs no new SVD); the caches themselves are its own.
        """
        out = ProMP.__new__(ProMP)
        out.n_dims, out.ridge, out.noise_var = self.n_dims, self.ridge, self.noise_var
        out.basis = NormalizedGaussianBasis(self.n_basis, self.width)
        out._psi_cache = OrderedDict(self._psi_cache)
        out._psi_t_cache = OrderedDict(self._psi_t_cache)
        out._proj_cache = OrderedDict(self._proj_cache)
        out._fitted = None
        out._fitted_gaussian = None
        return out

    def __repr__(self) -> str:
        return (
            f"ProMP(n_dims={self.n_dims}, n_basis={self.n_basis}, width={self.basis.width!r}, "
            f"ridge={self.ridge!r}, noise_var={self.noise_var!r})"
        )

    @property
    def n_basis(self) -> int:
        """Basis functions per DoF ``N``."""
        return self.basis.n_basis

    @property
    def width(self) -> float:
        """Basis width in phase units."""
        return self.basis.width

    @property
    def n_weights(self) -> int:
        """``n_dims * n_basis``."""
        return self.n_dims * self.basis.n_basis

    # ------------------------------------------------------------------ basis matrices
    @staticmethod
    def _cached(cache: OrderedDict, key: int, make: Callable[[], NDArray]) -> NDArray:
        value = cache.get(key)
        if value is None:
            value = readonly(make())
            cache[key] = value
            if len(cache) > CACHE_SIZE:
                cache.popitem(last=False)
        return value

    def basis_matrix(self, n_steps: int) -> NDArray[np.float64]:
        """``(n_steps, N)`` matrix ``Psi`` (eq. 3) at ``z = linspace(0, 1, n_steps)``; cached."""
        return self._cached(self._psi_cache, n_steps, lambda: self.basis.matrix(phase(n_steps)))

    def _basis_matrix_t(self, n_steps: int) -> NDArray[np.float64]:
        """``(N, n_steps)`` ``Psi^T``, C-contiguous; cached."""
        return self._cached(
            self._psi_t_cache, n_steps, lambda: np.ascontiguousarray(self.basis_matrix(n_steps).T)
        )

    def svd_factors(self, n_steps: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(U^T (r, n_steps), V f(S) (N, r))`` of eq. 4 from the SVD of ``Psi``; cached.

        ``w = V f(S) (U^T tau)``, applied factor by factor (forming the product first would lose
        the accuracy the SVD gives for an ill-conditioned ``Psi``). ``f`` is ``1 / s`` above
        ``lstsq``'s cutoff (``ridge = 0``) or the Tikhonov filter (module docstring).
        """

        def make() -> tuple[NDArray, NDArray]:
            psi = self.basis_matrix(n_steps)
            u, sv, vt = np.linalg.svd(psi, full_matrices=False)
            if self.ridge > 0.0:
                f = sv / (sv * sv + self.ridge * float(np.mean(sv * sv)))
            else:
                cut = np.finfo(float).eps * max(psi.shape) * (sv[0] if sv.size else 0.0)
                keep = sv > cut
                u, sv, vt = u[:, keep], sv[keep], vt[keep]
                f = 1.0 / sv
            return readonly(np.ascontiguousarray(u.T)), readonly(vt.T * f)

        factors = self._proj_cache.get(n_steps)
        if factors is None:
            factors = make()
            self._proj_cache[n_steps] = factors
            if len(self._proj_cache) > CACHE_SIZE:
                self._proj_cache.popitem(last=False)
        return factors

    def basis_pairs(self, n_steps: int) -> NDArray[np.float64] | None:
        """The basis pair products of :func:`basis_pairs` at ``n_steps`` (None if too large)."""
        return basis_pairs(self.basis, n_steps)

    def projection(self, n_steps: int) -> NDArray[np.float64]:
        """``(N, n_steps)`` ``V f(S) U^T`` of eq. 4, as a new array.

        :meth:`weights` applies the factors of :meth:`svd_factors` one after the other instead,
        which is more accurate for an ill-conditioned ``Psi``.
        """
        ut, vf = self.svd_factors(n_steps)
        return vf @ ut

    # ------------------------------------------------------------------ weights <-> trajectory
    def check_trajectory(self, trajectory, name: str = "trajectory") -> NDArray[np.float64]:
        """``trajectory`` as a ``(n_steps, n_dims)`` or ``(B, n_steps, n_dims)`` float array.

        Raises:
            ShapeError: for another shape; NonFiniteError: for NaN, inf or magnitudes above
                :data:`~incremp.core.running.MAX_MAGNITUDE`.
        """
        tau = positions(trajectory)
        if tau.ndim not in (2, 3) or tau.shape[-1] != self.n_dims or tau.shape[-2] < 2:
            raise ShapeError(
                f"{name} must have shape (n_steps >= 2, {self.n_dims}) (or a batch "
                f"(B, n_steps, {self.n_dims})), got {tau.shape}"
            )
        check_values(name, tau)
        return tau

    def weights_of(self, tau: NDArray[np.float64]) -> NDArray[np.float64]:
        """Eq. 4 for a trajectory already checked by :meth:`check_trajectory` (no checks)."""
        ut, vf = self.svd_factors(tau.shape[-2])
        w = vf @ (ut @ tau)  # (N, D) or (B, N, D)
        return np.swapaxes(w, -1, -2).reshape(tau.shape[:-2] + (self.n_weights,))

    def weights(self, trajectory) -> NDArray[np.float64]:
        """DoF-major weights of eq. 4 for a ``(n_steps, n_dims)`` trajectory.

        Args:
            trajectory: ``(n_steps, n_dims)`` array (or an object with ``.positions``), or a
                batch ``(B, n_steps, n_dims)`` of equal length.

        Returns:
            ``(n_dims * n_basis,)`` (or ``(B, n_dims * n_basis)``) weights.
        """
        return self.weights_of(self.check_trajectory(trajectory))

    def _check_weights(self, weights: ArrayLike) -> NDArray[np.float64]:
        w = np.asarray(weights, dtype=float)
        if w.ndim not in (1, 2) or w.shape[-1] != self.n_weights:
            raise ShapeError(
                f"weights must have shape ({self.n_weights},) or (B, {self.n_weights}), "
                f"got {w.shape}"
            )
        if w.ndim == 1 and float(w @ w) <= MAX_MAGNITUDE:  # one pass; NaN fails the test
            return w
        check_values("weights", w)
        return w

    def trajectory(self, weights: ArrayLike, n_steps: int = 100) -> NDArray[np.float64]:
        """``(n_steps, n_dims)`` trajectory ``Psi w`` (eq. 2 without noise); batches lead."""
        w = self._check_weights(weights)
        wd = w.reshape(w.shape[:-1] + (self.n_dims, self.n_basis))
        # (W Psi^T)^T with Psi^T contiguous: one product without copying either operand (the
        # result is a transposed view of a (..., n_dims, n_steps) array)
        return np.swapaxes(np.matmul(wd, self._basis_matrix_t(n_steps)), -1, -2)

    def velocity(self, weights: ArrayLike, n_steps: int = 100, duration: float = 1.0) -> NDArray:
        """``(n_steps, n_dims)`` velocity ``d tau / dt`` of a movement lasting ``duration``."""
        w = self._check_weights(weights)
        duration = float(duration)
        if not (np.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be a positive finite number, got {duration!r}")
        dpsi = self.basis.derivative(phase(n_steps)) / duration
        wd = w.reshape(w.shape[:-1] + (self.n_dims, self.n_basis))
        return np.matmul(dpsi, np.swapaxes(wd, -1, -2))

    # ------------------------------------------------------------------ fit (eq. 5)
    def fit(self, trajectories: Sequence) -> ProMP:
        """Fit ``p(w) = N(mu_w, Sigma_w)`` (eq. 5) to demonstrations of any lengths.

        ``Sigma_w`` is the sample covariance (``ddof = 1``; zero for a single demonstration).

        Args:
            trajectories: sequence of ``(n_steps_i, n_dims)`` arrays.

        Returns:
            self.
        """
        taus = [self.check_trajectory(t, f"trajectories[{i}]") for i, t in enumerate(trajectories)]
        if not taus:
            raise ShapeError("fit needs at least one trajectory")
        if any(t.ndim != 2 for t in taus):
            raise ShapeError("fit takes a sequence of 2-D (n_steps, n_dims) trajectories")
        rg = RunningGaussian(self.n_weights)
        for t in taus:
            rg.update(self.weights_of(t))
        self._fitted = rg
        self._fitted_gaussian = None
        return self

    def _require_fit(self) -> RunningGaussian:
        if self._fitted is None:
            raise NotFittedError("ProMP is not fitted: call fit(trajectories) or pass weights=")
        return self._fitted

    @property
    def weight_mean_(self) -> NDArray[np.float64]:
        """``(n_dims * N,)`` ``mu_w`` after :meth:`fit`."""
        return self._require_fit().mean

    @property
    def weight_cov_(self) -> NDArray[np.float64]:
        """``(n_dims * N, n_dims * N)`` ``Sigma_w`` after :meth:`fit`."""
        return self._require_fit().cov

    @property
    def n_samples_(self) -> int:
        """Number of demonstrations used by :meth:`fit`."""
        return int(self._require_fit().n)

    def weight_distribution(self) -> Gaussian:
        """``N(mu_w, Sigma_w)`` after :meth:`fit` (an immutable value, made once per fit)."""
        if self._fitted_gaussian is None:
            rg = self._require_fit()
            self._fitted_gaussian = Gaussian.trusted(rg.mean, rg.cov)
        return self._fitted_gaussian

    # ------------------------------------------------------------------ distributions
    def distribution(
        self, n_steps: int = 100, weights: Gaussian | None = None
    ) -> TrajectoryDistribution:
        """``p(tau)`` of eqs. 7-9 for ``weights`` (default: the fitted ``p(w)``)."""
        g = self.weight_distribution() if weights is None else weights
        if g.dim != self.n_weights:
            raise ShapeError(
                f"weights must be a Gaussian of dimension {self.n_weights}, got {g.dim}"
            )
        return TrajectoryDistribution(self.basis_matrix(n_steps), g.mean, g.cov, self.noise_var)

    def condition(
        self, via_points: Sequence[ViaPoint], weights: Gaussian | None = None
    ) -> Gaussian:
        """Condition a weight distribution on via points (all at once; O(m d^2)).

        Args:
            via_points: :class:`ViaPoint` positions and/or velocities, each with its own noise.
            weights: the distribution to condition (default: the fitted ``p(w)``).

        Returns:
            The posterior ``p(w | via points)``.
        """
        g = self.weight_distribution() if weights is None else weights
        if g.dim != self.n_weights:
            raise ShapeError(
                f"weights must be a Gaussian of dimension {self.n_weights}, got {g.dim}"
            )
        vps = list(via_points)
        if len(vps) == 1:  # one via point of every DoF: the short path
            vp = vps[0]
            if isinstance(vp, ViaPoint) and vp.dims is None and vp.value.shape[0] == self.n_dims:
                psi = self.basis.at(vp.phase, vp.derivative)
                mean, cov_fn = _observe_shared(g.mean, g.cov, psi, vp.value, vp.noise_var)
                return Gaussian.trusted(mean, cov_fn)
        obs = via_point_blocks(self.basis, self.n_dims, vps)
        mean, cov_fn, _ = observe_blocks(np.asarray(g.mean), np.asarray(g.cov), obs)
        return Gaussian.trusted(mean, cov_fn)
