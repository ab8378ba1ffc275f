"""Online mean and scatter of a stream of vectors (Welford, eqs. 18-20), with an optional prior.

:class:`RunningGaussian` keeps the *data* statistics (effective count ``n``, mean ``xbar``,
scatter ``S_data = sum (x - xbar)(x - xbar)^T``) and combines them with an optional
Normal-Inverse-Wishart prior only when the mean or covariance is read.

**Update (eqs. 18-19).** With the current count ``n`` (``M - 1`` in the paper), for a new ``x``::

    n' = n + 1,   delta = x - xbar,   xbar' = xbar + delta / n',   S' = S + (n / n') delta delta^T

which is a rank-1 update: O(d^2), no inverse (a BLAS ``dgemm`` of inner dimension 1, which
OpenBLAS does not split over threads at these sizes: see :func:`_rank1`). ``remove(x)`` applies
the exact algebraic inverse, ``merge`` combines two accumulators (Chan et al.'s pairwise
formula).

**Which samples are held.** Every update also stores a *fingerprint* of ``x``: the ``k = 4``
numbers ``R x`` for a fixed ``(4, d)`` matrix ``R`` (32 bytes a sample; the samples themselves are
not stored). ``remove(x)`` refuses an ``x`` whose fingerprint matches none held (to 1e-9
relative, so a recomputation that differs in the last bits still matches); a random vector
matches with probability zero. Accumulators read from files written before fingerprints existed
hold none (``fingerprints is None``); their ``remove`` falls back to checking that the downdated
scatter stays positive semi-definite (smallest eigenvalue, O(d^3)).

**Magnitudes.** Entries larger than :data:`MAX_MAGNITUDE` (1e100) in absolute value are refused:
the scatter holds squares of differences times counts, and ``(1e160)^2`` overflows to ``inf``.

**Forgetting.** With ``forgetting = lambda < 1``, ``n`` and ``S`` are multiplied by ``lambda``
before each update, so a sample that is ``a`` updates old has weight ``lambda^a`` (an effective
memory of about ``1 / (1 - lambda)`` samples). The prior is not forgotten.

**Prior (Normal-Inverse-Wishart).** The prior mean ``m0``, covariance ``S0`` and strength
``kappa0`` (in pseudo-observations) act like ``kappa0`` earlier samples with mean ``m0`` and
covariance ``S0``. The NIW posterior hyperparameters after the data are::

    kappa_n = kappa0 + n
    mean    = (kappa0 m0 + n xbar) / kappa_n
    scatter = kappa0 S0 + S_data + (kappa0 n / kappa_n) (xbar - m0)(xbar - m0)^T   (Psi_n)
    cov     = scatter / nu_n,        nu_n = kappa0 + max(n - 1, 0)

so that ``cov = S0`` with no data, the covariance is well defined after one sample
(``S0 + (xbar - m0)(xbar - m0)^T / (kappa0 + 1)``), and with ``kappa0 -> 0`` it becomes
eq. 20, ``S_data / (n - 1)`` (``np.cov`` with ``ddof=1``). The point estimate is ``Psi_n / nu_n``
with ``nu0 = kappa0`` degrees of freedom, Bessel-corrected for the data (the textbook NIW
expectation ``Psi_n / (nu_n - d - 1)`` would need more than ``d + 1`` pseudo-observations for a
142-dimensional joint). Guard: without a prior and with ``n <= 1`` the covariance is the zero
matrix (eq. 20 would divide 0 by 0); with ``n = 0`` and no prior there is no mean at all and
reading it raises :class:`~incremp.errors.NotFittedError`.
"""

from __future__ import annotations

import weakref

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import blas

from incremp.core.gaussian import readonly
from incremp.errors import NonFiniteError, NotFittedError, ShapeError, check_finite

#: Largest absolute value accepted in a sample (squares and counts stay far from overflow).
MAX_MAGNITUDE = 1e100
#: Length of a sample's fingerprint ``R x``.
FINGERPRINT_SIZE = 4
#: Relative tolerance within which a fingerprint matches.
_FINGERPRINT_RTOL = 1e-9
#: Relative tolerance under which a downdated count is considered zero.
_COUNT_EPS = 1e-9
#: Relative tolerance within which the last remaining sample must equal the ``x`` removed.
_LAST_SAMPLE_RTOL = 1e-6


def check_values(name: str, a: NDArray[np.float64]) -> None:
    """Finite and within :data:`MAX_MAGNITUDE` (one pass; the detailed checks only on failure)."""
    if a.size and not float(np.abs(a).max()) <= MAX_MAGNITUDE:  # NaN fails the comparison
        check_finite(name, a)
        check_magnitude(name, a)


def check_magnitude(name: str, a: NDArray[np.float64], bound: float = MAX_MAGNITUDE) -> None:
    """Raise :class:`~incremp.errors.NonFiniteError` if an entry of ``a`` exceeds ``bound``.

    ``a`` must already be finite. Called on every sample and context the core accepts.
    """
    big = float(np.max(np.abs(a))) if a.size else 0.0
    if big > bound:
        raise NonFiniteError(
            f"{name} has an entry of magnitude {big:.3g}, above the bound {bound:.0e}: the "
            "model's statistics would overflow; rescale the data (other units)"
        )


def fingerprint_matrix(dim: int) -> NDArray[np.float64]:
    """The fixed ``(FINGERPRINT_SIZE, dim)`` matrix ``R`` of the fingerprints (a cosine basis).

    Deterministic and the same on every machine (no random stream involved).
    """
    i = np.arange(1, dim + 1, dtype=float)
    freq = np.array([np.sqrt(2.0), np.sqrt(3.0), np.sqrt(5.0), np.sqrt(7.0)])[:FINGERPRINT_SIZE]
    return np.cos(np.outer(freq, i) * np.pi * 0.61803398874989485)


_R_CACHE: dict[int, NDArray[np.float64]] = {}


def _fingerprint_matrix(dim: int) -> NDArray[np.float64]:
    r = _R_CACHE.get(dim)
    if r is None:
        r = _R_CACHE.setdefault(dim, readonly(fingerprint_matrix(dim)))
    return r


def _fingerprint_of(x: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(R x, |R| |x|)``: the fingerprint and the scale its tolerance is relative to."""
    r = _fingerprint_matrix(x.shape[0])
    return r @ x, np.abs(r) @ np.abs(x)


#: OpenBLAS runs a ``dgemm`` on the calling thread when ``m n k`` is at most this.
GEMM_SERIAL_MAX = 262_144


def serial_matmul(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``a @ b`` for 2-D arrays, in row blocks of at most :data:`GEMM_SERIAL_MAX` ``m n k``.

    OpenBLAS runs each block on the calling thread, so the product never waits for worker
    threads (the cold path of a prediction is a few such products of ~1e5 flops); the result
    equals ``a @ b``.
    """
    m, k = a.shape
    n = b.shape[1]
    step = max(1, GEMM_SERIAL_MAX // max(k * n, 1))
    if m <= step:
        return a @ b
    out = np.empty((m, n))
    for start in range(0, m, step):
        np.matmul(a[start : start + step], b, out=out[start : start + step])
    return out


def _rank1(scatter: NDArray[np.float64], alpha: float, v: NDArray[np.float64]) -> None:
    """``scatter += alpha v v^T`` in place (scatter symmetric, C-contiguous).

    As BLAS ``dgemm`` calls with inner dimension 1 on column blocks of the F-ordered view, each
    of at most :data:`GEMM_SERIAL_MAX` entries: OpenBLAS runs such a product on the calling thread,
    while it splits ``dger`` (the textbook rank-1 call) over all its threads from ``m n`` above
    8192, which costs milliseconds on a busy machine. Measured in ``benchmarks/core.py`` (4 us at
    d = 142 with any thread count, against 4 us - 4 ms for ``dger`` with the default threads and
    36-130 us for a BLAS-free numpy update); no thread count is changed.
    """
    d = v.shape[0]
    col = v.reshape(-1, 1)
    f_view = scatter.T
    step = max(1, GEMM_SERIAL_MAX // max(d, 1))
    for start in range(0, d, step):
        stop = min(start + step, d)
        blas.dgemm(
            alpha,
            col,
            col[start:stop],
            beta=1.0,
            c=f_view[:, start:stop],
            trans_b=1,
            overwrite_c=True,
        )


class Moments:
    """A frozen snapshot of a :class:`RunningGaussian`'s posterior, read block by block.

    :meth:`RunningGaussian.snapshot` makes one in O(d): it shares the accumulator's scatter, and
    the accumulator copies its scatter before its next in-place update while a snapshot is alive
    (copy-on-write), so a snapshot never sees later updates. Conditioning reads only the blocks
    it needs (:meth:`cov_rows`, :meth:`scatter_blocks`, :meth:`cov_entries`), never the whole
    ``(d, d)`` covariance unless asked (:meth:`cov`).
    """

    __slots__ = ("n", "dof", "_mean", "_data_mean", "_scatter", "_k0", "_m0", "_s0", "__weakref__")

    def __init__(self, rg: RunningGaussian):
        self.n = n = rg._n
        k0 = self._k0 = rg._prior_strength
        self.dof = k0 + max(n - 1.0, 0.0)  # (as RunningGaussian.dof)
        self._data_mean = readonly(rg._mean.copy())
        # the posterior mean with a prior on first use (a conditioning with kept statistics
        # needs only its context entries, :meth:`tail_mean`)
        self._mean = None if k0 > 0.0 else self._data_mean
        self._scatter = rg._scatter
        self._m0, self._s0 = rg._prior_mean, rg._prior_cov

    @property
    def mean(self) -> NDArray[np.float64]:
        """``(d,)`` posterior mean (read-only; as :attr:`RunningGaussian.mean` at the snapshot)."""
        mean = self._mean
        if mean is None:
            k0, n = self._k0, self.n
            mean = np.multiply(self._m0, k0)
            if n > 0.0:
                mean += n * self._data_mean
            mean /= k0 + n
            self._mean = mean = readonly(mean)
        return mean

    @property
    def dim(self) -> int:
        """Dimension ``d``."""
        return self._scatter.shape[0]

    @property
    def has_prior(self) -> bool:
        """Whether the posterior includes a prior."""
        return self._k0 > 0.0

    def _prior_delta(self) -> tuple[float, NDArray[np.float64]] | None:
        if self._k0 > 0.0 and self.n > 0.0:
            k0, n = self._k0, self.n
            return k0 * n / (k0 + n), self._data_mean - self._m0
        return None

    def cov_rows(self, start: int, stop: int) -> NDArray[np.float64]:
        """Rows ``start:stop`` of the covariance, ``(stop - start, d)``, in O((stop - start) d)."""
        d = self._scatter.shape[0]
        if self.dof <= 0.0:
            return np.zeros((stop - start, d))
        if self._k0 > 0.0:
            out = self._posterior_rows(start, stop)
        else:
            out = self._scatter[start:stop].copy()
        out /= self.dof
        return out

    def _posterior_rows(self, start: int, stop: int) -> NDArray[np.float64]:
        """Rows of the posterior scatter ``kappa0 S0 + S + beta (xbar - m0)(xbar - m0)^T``."""
        out = self._k0 * self._s0[start:stop]
        out += self._scatter[start:stop]
        pd = self._prior_delta()
        if pd is not None:
            out += pd[0] * np.multiply.outer(pd[1][start:stop], pd[1])
        return out

    def scaled_rows(self, start: int) -> tuple[NDArray[np.float64], float]:
        """``(rows, scale)``: ``rows * scale`` are the covariance rows ``start:`` (all columns).

        ``rows`` are the posterior scatter's and ``scale = 1 / dof``: without a prior a view of
        the data scatter's rows (no copy; do not write to it), with one the computed rows (a new
        array). With no degrees of freedom: zeros and 1.
        """
        if self.dof <= 0.0:
            return self.cov_rows(start, self._scatter.shape[0]), 1.0
        if self._k0 == 0.0:
            return self._scatter[start:], 1.0 / self.dof
        return self._posterior_rows(start, self._scatter.shape[0]), 1.0 / self.dof

    def context_moments(self, start: int) -> tuple[list[float], list[list[float]], float]:
        """``(mean, rows, scale)`` of the trailing block ``start:`` as Python floats.

        ``mean`` equals ``self.mean[start:]`` and ``rows * scale`` the covariance block
        ``[start:, start:]`` (``rows`` the posterior scatter's, as :meth:`scaled_rows`), from
        the ``(d - start)^2`` entries only: the few numbers of the context block of
        conditioning, without forming the posterior mean's other entries.
        """
        dof, k0, n = self.dof, self._k0, self.n
        x = self._data_mean[start:].tolist()
        if dof <= 0.0:  # (no prior: one sample at most)
            return x, [[0.0] * len(x) for _ in x], 1.0
        block = self._scatter[start:, start:].tolist()
        if k0 == 0.0:
            return x, block, 1.0 / dof
        m0 = self._m0[start:].tolist()
        t = k0 + n
        if n > 0.0:  # (the same operations as `mean`, so the same floats)
            mean = [(m * k0 + n * xi) / t for m, xi in zip(m0, x, strict=True)]
            beta = k0 * n / t
        else:
            mean = [m * k0 / t for m in m0]
            beta = 0.0
        dc = [xi - m for xi, m in zip(x, m0, strict=True)]
        s0 = self._s0[start:, start:].tolist()
        for i, row in enumerate(block):  # k0 S0 + S + beta (xbar - m0)(xbar - m0)^T, as cov_rows
            bi = beta * dc[i]
            for j in range(len(row)):
                row[j] = k0 * s0[i][j] + row[j] + bi * dc[j]
        return mean, block, 1.0 / dof

    def cov(self) -> NDArray[np.float64]:
        """The whole ``(d, d)`` covariance (a new array)."""
        return self.cov_rows(0, self._scatter.shape[0])

    def scatter_blocks(self, n_blocks: int, size: int) -> tuple[NDArray[np.float64], float] | None:
        """``(blocks, scale)`` with ``blocks * scale`` the first ``n_blocks`` diagonal blocks.

        ``blocks`` is a read-only ``(n_blocks, size, size)`` strided view of the scatter (no
        copy) and ``scale = 1 / dof``; None with a prior or no degrees of freedom (then read the
        entries with :meth:`cov_entries`).
        """
        if self._k0 > 0.0 or self.dof <= 0.0:
            return None
        s = self._scatter
        step = s.strides[0] * size + s.strides[1] * size
        view = np.lib.stride_tricks.as_strided(
            s, (n_blocks, size, size), (step, s.strides[0], s.strides[1]), writeable=False
        )
        return view, 1.0 / self.dof

    def scaled_entries(self, flat: NDArray[np.intp]) -> tuple[NDArray[np.float64], float]:
        """``(entries, scale)`` with ``entries * scale`` the covariance entries at ``flat``.

        The posterior scatter's entries and ``1 / dof`` (without a prior one gather of the data
        scatter, no division); with no degrees of freedom :meth:`cov_entries` and 1.
        """
        dof = self.dof
        if dof <= 0.0:
            return self.cov_entries(flat), 1.0
        if self._k0 == 0.0:
            return self._scatter.reshape(-1).take(flat), 1.0 / dof
        return self._posterior_entries(flat), 1.0 / dof

    def cov_entries(self, flat: NDArray[np.intp]) -> NDArray[np.float64]:
        """The covariance entries at flat indices ``i * d + j`` (any shape), in O(flat.size).

        For the few entries conditioning needs (e.g. the upper triangles of the diagonal weight
        blocks, for marginal variances) without forming the ``(d, d)`` matrix.
        """
        if self.dof <= 0.0:
            return np.zeros(flat.shape)
        out = self._posterior_entries(flat)
        out /= self.dof
        return out

    def _posterior_entries(self, flat: NDArray[np.intp]) -> NDArray[np.float64]:
        """The posterior scatter's entries at ``flat`` (the data scatter's without a prior)."""
        out = self._scatter.reshape(-1).take(flat)
        if self._k0 > 0.0:
            out += self._k0 * self._s0.reshape(-1).take(flat)
            pd = self._prior_delta()
            if pd is not None:
                d = self._scatter.shape[0]
                out += pd[0] * pd[1].take(flat // d) * pd[1].take(flat % d)
        return out


class RunningGaussian:
    """Online Gaussian estimate of a stream of ``dim``-vectors (eqs. 18-20, optional NIW prior).

    Args:
        dim: dimension ``d`` of the vectors.
        prior_mean: ``(d,)`` prior mean ``m0`` (default zeros when a prior is used).
        prior_cov: ``(d, d)`` prior covariance ``S0`` (default identity when a prior is used).
        prior_strength: ``kappa0`` in pseudo-observations; 0 disables the prior.
        forgetting: ``lambda`` in ``(0, 1]``; 1 keeps every sample with equal weight.
    """

    def __init__(
        self,
        dim: int,
        *,
        prior_mean: ArrayLike | None = None,
        prior_cov: ArrayLike | None = None,
        prior_strength: float = 0.0,
        forgetting: float = 1.0,
    ):
        if isinstance(dim, bool) or not isinstance(dim, int | np.integer) or dim < 1:
            raise ValueError(f"dim must be a positive integer, got {dim!r}")
        self.dim = int(dim)
        forgetting = float(forgetting)
        if not (0.0 < forgetting <= 1.0):
            raise ValueError(f"forgetting must be in (0, 1], got {forgetting!r}")
        self.forgetting = forgetting
        self._prior_mean: NDArray[np.float64] | None = None
        self._prior_cov: NDArray[np.float64] | None = None
        self._prior_strength = 0.0
        self._reset_data()
        self.set_prior(prior_mean, prior_cov, prior_strength)

    # ------------------------------------------------------------------ prior
    def set_prior(
        self,
        mean: ArrayLike | None = None,
        cov: ArrayLike | None = None,
        strength: float = 1.0,
    ) -> None:
        """Replace the prior (the data statistics are kept); ``strength = 0`` removes it.

        Args:
            mean: ``(d,)`` prior mean, default zeros.
            cov: ``(d, d)`` symmetric PSD prior covariance, default identity.
            strength: ``kappa0 >= 0`` pseudo-observations.
        """
        strength = float(strength)
        if not (np.isfinite(strength) and 0.0 <= strength <= MAX_MAGNITUDE):
            raise ValueError(f"prior strength must be a finite number >= 0, got {strength!r}")
        self._version += 1
        if strength == 0.0:
            self._prior_mean = self._prior_cov = None
            self._prior_strength = 0.0
            return
        m = np.zeros(self.dim) if mean is None else np.array(mean, dtype=float)
        s = np.eye(self.dim) if cov is None else np.array(cov, dtype=float)
        if m.shape != (self.dim,):
            raise ShapeError(f"prior mean must have shape ({self.dim},), got {m.shape}")
        if s.shape != (self.dim, self.dim):
            raise ShapeError(f"prior cov must have shape ({self.dim}, {self.dim}), got {s.shape}")
        check_finite("prior mean", m)
        check_finite("prior cov", s)
        check_magnitude("prior mean", m)
        check_magnitude("prior cov", s)
        if not np.allclose(s, s.T, rtol=1e-10, atol=1e-12 * max(1.0, np.abs(s).max())):
            raise ValueError("prior cov must be symmetric")
        if np.linalg.eigvalsh(0.5 * (s + s.T))[0] < -1e-10 * max(1.0, np.abs(s).max()):
            raise ValueError("prior cov must be positive semi-definite")
        m.setflags(write=False)
        s = 0.5 * (s + s.T)
        s.setflags(write=False)
        self._prior_mean, self._prior_cov, self._prior_strength = m, s, strength

    @property
    def prior_strength(self) -> float:
        """``kappa0`` (0 without a prior)."""
        return self._prior_strength

    @property
    def prior_mean(self) -> NDArray[np.float64] | None:
        """``(d,)`` prior mean, or None."""
        return self._prior_mean

    @property
    def prior_cov(self) -> NDArray[np.float64] | None:
        """``(d, d)`` prior covariance, or None."""
        return self._prior_cov

    @property
    def has_prior(self) -> bool:
        """Whether a prior with positive strength is set."""
        return self._prior_strength > 0.0

    # ------------------------------------------------------------------ state
    #: Bumped on every change of the data statistics or the prior (see :attr:`version`).
    _version = 0

    @property
    def version(self) -> int:
        """A counter that changes with every update, removal, merge, reset or prior change.

        Lets a caller keep quantities derived from the statistics and know when they are stale
        (:class:`~incremp.core.contextual.ContextualProMP` keeps its basis-space variances so).
        """
        return self._version

    @property
    def n(self) -> float:
        """Effective number of data samples (an integer when ``forgetting == 1``)."""
        return self._n

    @property
    def is_fitted(self) -> bool:
        """True if there is data or a prior, i.e. ``mean`` is defined."""
        return self._n > 0.0 or self.has_prior

    @property
    def data_mean(self) -> NDArray[np.float64]:
        """``(d,)`` mean of the data alone (zeros with no data); a copy."""
        return self._mean.copy()

    @property
    def data_scatter(self) -> NDArray[np.float64]:
        """``(d, d)`` scatter ``S`` of the data alone (eq. 19); a copy."""
        return self._scatter.copy()

    @property
    def fingerprints(self) -> NDArray[np.float64] | None:
        """``(m, FINGERPRINT_SIZE)`` fingerprints of the samples held (None: unknown history)."""
        if self._prints is None:
            return None
        return self._prints[: self._n_prints].copy()

    def _check_fitted(self) -> None:
        if not self.is_fitted:
            raise NotFittedError(
                "RunningGaussian has no data and no prior: call update() or set a prior first"
            )

    @property
    def mean(self) -> NDArray[np.float64]:
        """``(d,)`` posterior mean (eq. 18 without a prior)."""
        self._check_fitted()
        if not self.has_prior:
            return self._mean.copy()
        k0, n = self._prior_strength, self._n
        out = np.multiply(self._prior_mean, k0)
        if n > 0.0:
            out += n * self._mean
        out /= k0 + n
        return out

    @property
    def scatter(self) -> NDArray[np.float64]:
        """``(d, d)`` posterior scatter ``Psi_n`` (the data scatter ``S`` without a prior)."""
        if not self.has_prior:
            return self._scatter.copy()
        k0, n = self._prior_strength, self._n
        out = k0 * self._prior_cov + self._scatter
        if n > 0.0:
            _rank1(out, k0 * n / (k0 + n), self._mean - self._prior_mean)
        return out

    @property
    def dof(self) -> float:
        """Divisor ``nu_n = kappa0 + max(n - 1, 0)`` of the covariance."""
        return self._prior_strength + max(self._n - 1.0, 0.0)

    @property
    def cov(self) -> NDArray[np.float64]:
        """``(d, d)`` covariance ``scatter / nu_n`` (eq. 20 without a prior; see module doc)."""
        self._check_fitted()
        nu = self.dof
        if nu <= 0.0:
            return np.zeros((self.dim, self.dim))
        out = self.scatter
        out /= nu
        return out

    def snapshot(self) -> Moments:
        """A frozen :class:`Moments` of the posterior now, in O(d) (the scatter is shared)."""
        self._check_fitted()
        snap = Moments(self)
        self._readers = weakref.ref(snap)
        return snap

    def _own_scatter(self) -> None:
        """Copy the scatter before an in-place write if a live snapshot shares it."""
        readers = self._readers
        if readers is not None:
            if readers() is not None:
                self._scatter = self._scatter.copy()
            self._readers = None

    # ------------------------------------------------------------------ updates
    def check_sample(self, x: ArrayLike, name: str = "x") -> NDArray[np.float64]:
        """``x`` as a ``(d,)`` float array; raises if its shape, finiteness or magnitude is bad."""
        x = np.asarray(x, dtype=float)
        if x.shape != (self.dim,):
            raise ShapeError(f"{name} must have shape ({self.dim},), got {x.shape}")
        check_values(name, x)
        return x

    def update(self, x: ArrayLike, *, checked: bool = False) -> RunningGaussian:
        """Add one sample ``(d,)`` or several ``(B, d)`` in row order (eqs. 18-19); O(d^2) each.

        Args:
            x: the sample(s).
            checked: the caller has already checked ``x`` (a ``(d,)`` float array, finite,
                within :data:`MAX_MAGNITUDE`, see :meth:`check_sample`); skips the checks.

        Returns:
            self.
        """
        if checked:
            self._update(x)
            return self
        a = np.asarray(x, dtype=float)
        if a.ndim == 2:
            if a.shape[1] != self.dim:
                raise ShapeError(
                    f"x must have shape ({self.dim},) or (B, {self.dim}), got {a.shape}"
                )
            check_finite("x", a)
            check_magnitude("x", a)
            for row in a:
                self._update(row)
            return self
        self._update(self.check_sample(a))
        return self

    def _update(self, x: NDArray[np.float64]) -> None:
        self._own_scatter()
        self._version += 1
        lam = self.forgetting
        if lam != 1.0:
            self._n *= lam
            self._scatter *= lam
        n_old = self._n
        n_new = n_old + 1.0
        delta = x - self._mean
        self._mean += delta / n_new
        if n_old > 0.0:
            _rank1(self._scatter, n_old / n_new, delta)
        self._n = n_new
        if self._prints is not None:
            self._add_print(_fingerprint_matrix(x.shape[0]) @ x)

    def _add_print(self, f: NDArray[np.float64]) -> None:
        if self._n_prints == self._prints.shape[0]:
            grown = np.empty((max(8, 2 * self._n_prints), FINGERPRINT_SIZE))
            grown[: self._n_prints] = self._prints[: self._n_prints]
            self._prints = grown
        self._prints[self._n_prints] = f
        self._n_prints += 1

    def _find_print(self, x: NDArray[np.float64]) -> int | None:
        """Index of the latest fingerprint matching ``x``; None if there is none."""
        f, scale = _fingerprint_of(x)
        held = self._prints[: self._n_prints]
        tol = _FINGERPRINT_RTOL * (scale + np.abs(held)) + 1e-300
        hits = np.flatnonzero(np.all(np.abs(held - f) <= tol, axis=1))
        return int(hits[-1]) if hits.size else None

    def _drop_print(self, i: int) -> None:
        held = self._prints
        held[i : self._n_prints - 1] = held[i + 1 : self._n_prints]
        self._n_prints -= 1

    def remove(self, x: ArrayLike) -> RunningGaussian:
        """Undo one :meth:`update` with ``x``: the exact algebraic inverse.

        With ``forgetting == 1`` any previously added sample can be removed, in any order. With
        ``forgetting < 1`` this inverts the *most recent* update exactly (older samples have been
        down-weighted by an unknown power of ``lambda``).

        Raises:
            ValueError: if there is no data, or ``x`` is not a sample held: its fingerprint
                matches none (or, without fingerprints, removing it would make the scatter
                indefinite, or it differs from the only sample held); the accumulator is then
                unchanged.
        """
        x = self.check_sample(x)
        if self._n < 1.0 - _COUNT_EPS:
            raise ValueError(f"cannot remove a sample: the effective count is {self._n:g} < 1")
        hit = None
        if self._prints is not None:
            hit = self._find_print(x)
            if hit is None:
                raise ValueError(
                    f"cannot remove x: it is not one of the {self._n_prints} samples held (no "
                    "fingerprint matches; x was never added, or was already removed)"
                )
        n_new = self._n - 1.0
        if n_new <= _COUNT_EPS * max(1.0, self._n):
            self._remove_last(x)
        else:
            self._downdate(x, n_new, check_psd=self._prints is None)
        if hit is not None:
            self._drop_print(hit)
        return self

    def _remove_last(self, x: NDArray[np.float64]) -> None:
        # the last sample: it must be the mean (up to the rounding of earlier downdates)
        scale = max(1.0, float(np.max(np.abs(x))), float(np.max(np.abs(self._mean))))
        gap = float(np.max(np.abs(x - self._mean)))
        if gap > _LAST_SAMPLE_RTOL * scale:
            raise ValueError(
                "cannot remove x: the accumulator holds one sample and x differs from it by "
                f"up to {gap:.3g} (x was not added to this accumulator)"
            )
        self._n = 0.0
        self._mean = np.zeros(self.dim)
        self._scatter = np.zeros((self.dim, self.dim))
        self._version += 1

    def _downdate(self, x: NDArray[np.float64], n_new: float, *, check_psd: bool) -> None:
        delta = x - self._mean
        scatter = self._scatter.copy()
        _rank1(scatter, -self._n / n_new, delta)
        diag = np.diag(scatter)
        tol = 1e-9 * max(
            float(np.max(np.diag(self._scatter))), float(np.max(delta * delta)), 1e-300
        )
        smallest = float(diag.min())
        if check_psd and smallest >= -tol:
            smallest = float(np.linalg.eigvalsh(0.5 * (scatter + scatter.T))[0])
        if smallest < -tol:
            raise ValueError(
                "cannot remove x: the scatter would become indefinite (x was not added to this "
                f"accumulator); its smallest eigenvalue would be {smallest:.3g}"
            )
        mean = self._mean - delta / n_new
        lam = self.forgetting
        if lam != 1.0:
            n_new /= lam
            scatter /= lam
        self._n, self._mean, self._scatter = n_new, mean, scatter
        self._version += 1

    def _reset_data(self) -> None:
        self._version += 1
        self._n = 0.0
        self._mean = np.zeros(self.dim)
        self._scatter = np.zeros((self.dim, self.dim))
        self._prints: NDArray[np.float64] | None = np.empty((0, FINGERPRINT_SIZE))
        self._n_prints = 0
        self._readers: weakref.ref | None = None

    def reset(self) -> RunningGaussian:
        """Forget all data (the prior stays). Returns self."""
        self._reset_data()
        return self

    def merge(self, other: RunningGaussian) -> RunningGaussian:
        """Add the data of ``other`` to this accumulator in place (Chan et al.); returns self.

        The result equals updating with all samples of both (with ``forgetting == 1``). Both must
        have the same dimension, forgetting factor and prior.
        """
        if not isinstance(other, RunningGaussian):
            raise TypeError(f"can only merge a RunningGaussian, got {type(other).__name__}")
        if other.dim != self.dim:
            raise ShapeError(f"cannot merge dimension {other.dim} into dimension {self.dim}")
        if other.forgetting != self.forgetting:
            raise ValueError(
                f"cannot merge forgetting {other.forgetting} into forgetting {self.forgetting}"
            )
        if not self._same_prior(other):
            raise ValueError("cannot merge accumulators with different priors")
        na, nb = self._n, other._n
        if nb == 0.0:
            return self
        prints = None
        if self._prints is not None and other._prints is not None:
            prints = np.concatenate(
                [self._prints[: self._n_prints], other._prints[: other._n_prints]]
            )
        if na == 0.0:
            self._n, self._mean, self._scatter = nb, other._mean.copy(), other._scatter.copy()
        else:
            n = na + nb
            delta = other._mean - self._mean
            scatter = self._scatter + other._scatter
            _rank1(scatter, na * nb / n, delta)
            self._mean = self._mean + delta * (nb / n)
            self._scatter = scatter
            self._n = n
        self._set_prints(prints)
        self._version += 1
        return self

    def _same_prior(self, other: RunningGaussian) -> bool:
        return self._prior_strength == other._prior_strength and (
            not self.has_prior
            or (
                np.array_equal(self._prior_mean, other._prior_mean)
                and np.array_equal(self._prior_cov, other._prior_cov)
            )
        )

    def _set_prints(self, prints: NDArray[np.float64] | None) -> None:
        if prints is None:
            self._prints, self._n_prints = None, 0
        else:
            self._prints = np.array(prints, dtype=float).reshape(-1, FINGERPRINT_SIZE)
            self._n_prints = self._prints.shape[0]

    def copy(self) -> RunningGaussian:
        """An independent deep copy."""
        out = RunningGaussian.__new__(RunningGaussian)
        out.dim = self.dim
        out.forgetting = self.forgetting
        out._n = self._n
        out._mean = self._mean.copy()
        out._scatter = self._scatter.copy()
        out._readers = None
        out._set_prints(self.fingerprints)
        out._prior_mean = self._prior_mean
        out._prior_cov = self._prior_cov
        out._prior_strength = self._prior_strength
        return out

    # ------------------------------------------------------------------ state
    def to_arrays(self, prefix: str = "") -> dict[str, NDArray[np.float64]]:
        """The exact state as arrays (for saving); see :meth:`from_arrays`."""
        arrays = {
            f"{prefix}n": np.array(self._n),
            f"{prefix}data_mean": self._mean.copy(),
            f"{prefix}data_scatter": self._scatter.copy(),
            f"{prefix}forgetting": np.array(self.forgetting),
            f"{prefix}prior_strength": np.array(self._prior_strength),
        }
        if self.has_prior:
            arrays[f"{prefix}prior_mean"] = self._prior_mean.copy()
            arrays[f"{prefix}prior_cov"] = self._prior_cov.copy()
        if self._prints is not None:
            arrays[f"{prefix}fingerprints"] = self.fingerprints
        return arrays

    @staticmethod
    def array_sizes(dim: int, n_samples: int, prefix: str = "") -> dict[str, int]:
        """The largest number of elements each array of :meth:`to_arrays` may have.

        For bounding a model file before reading it; ``n_samples`` bounds the fingerprints.
        """
        return {
            f"{prefix}n": 1,
            f"{prefix}data_mean": dim,
            f"{prefix}data_scatter": dim * dim,
            f"{prefix}forgetting": 1,
            f"{prefix}prior_strength": 1,
            f"{prefix}prior_mean": dim,
            f"{prefix}prior_cov": dim * dim,
            f"{prefix}fingerprints": FINGERPRINT_SIZE * n_samples,
        }

    @classmethod
    def from_arrays(cls, arrays, prefix: str = "") -> RunningGaussian:
        """Rebuild exactly what :meth:`to_arrays` wrote.

        Raises:
            KeyError: if an array is missing; ShapeError / ValueError if arrays are inconsistent.
        """
        mean = np.array(arrays[f"{prefix}data_mean"], dtype=float)
        if mean.ndim != 1 or mean.shape[0] < 1:
            raise ShapeError(f"data_mean must be a non-empty 1-D array, got shape {mean.shape}")
        d = mean.shape[0]
        scatter = np.array(arrays[f"{prefix}data_scatter"], dtype=float)
        if scatter.shape != (d, d):
            raise ShapeError(f"data_scatter must have shape ({d}, {d}), got {scatter.shape}")
        n = float(np.asarray(arrays[f"{prefix}n"]))
        for name, a in (("data_mean", mean), ("data_scatter", scatter)):
            check_finite(name, a)
            check_magnitude(name, a, MAX_MAGNITUDE**2)
        if not (np.isfinite(n) and 0 <= n <= MAX_MAGNITUDE):
            raise ValueError(f"n must be a finite count >= 0, got {n}")
        strength = float(np.asarray(arrays[f"{prefix}prior_strength"]))
        out = cls(
            d,
            prior_mean=arrays[f"{prefix}prior_mean"] if strength > 0 else None,
            prior_cov=arrays[f"{prefix}prior_cov"] if strength > 0 else None,
            prior_strength=strength,
            forgetting=float(np.asarray(arrays[f"{prefix}forgetting"])),
        )
        out._n, out._mean, out._scatter = n, mean, np.ascontiguousarray(scatter)
        out._version += 1
        out._readers = None
        prints = arrays.get(f"{prefix}fingerprints") if hasattr(arrays, "get") else None
        if prints is None:
            out._set_prints(None)  # a file from before fingerprints: remove checks PSD instead
        else:
            prints = np.array(prints, dtype=float)
            if prints.ndim != 2 or prints.shape[1] != FINGERPRINT_SIZE:
                raise ShapeError(
                    f"fingerprints must have shape (m, {FINGERPRINT_SIZE}), got {prints.shape}"
                )
            check_finite("fingerprints", prints)
            out._set_prints(prints)
        return out
