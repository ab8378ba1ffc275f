"""A mixture of joint Gaussians over ``[weights; context]``, learned online (the paper's Sec. V).

The paper models ``p(w, c)`` as one Gaussian (eq. 10), which "entails that w and c are linearly
correlated" and names a Gaussian mixture as the way out for skills whose movement jumps with the
context (forehand / backhand). :class:`ContextualMixture` is that mixture::

    p(w, c) = sum_k pi_k N([w; c]; mu_k, Sigma_k)

learned from the same ``partial_fit(trajectory, context)`` calls as
:class:`~incremp.core.contextual.ContextualProMP`, so the two are interchangeable in the teaching
loop. Every component *is* a :class:`~incremp.core.contextual.ContextualProMP` with the model's
Normal-Inverse-Wishart prior (:meth:`ContextualMixture.set_prior`), so a component born from one
demonstration has a well-defined mean and covariance, and a one-component mixture is exactly the
single Gaussian.

**Prediction.** For a context ``c`` (gmr's ``GMM.condition``, eqs. 11-17 per component)::

    p(k | c)       = pi_k N(c; mu_c,k, Sigma_cc,k) / sum_l pi_l N(c; mu_c,l, Sigma_cc,l)
    p(tau | c, k)  = eqs. 12-17 with component k's joint,    pi_k = n_k / n

:meth:`ContextualMixture.predict` returns both (a :class:`MixturePrediction`); its ``.mean`` (what
the robot executes) is the mean of the *most probable* component, never the average of two modes.

**Which component a demonstration belongs to** is decided by one criterion, stated in trajectory
units. A set of demonstrations is *consistent* if one affine map from context to trajectory, the
model of a single Gaussian (eq. 12), fitted to them by least squares, reproduces each of them within
``mode_distance``: ``max_t ||tau_i(t) - tau_hat(t; c_i)|| <= mode_distance`` for every member ``i``
(the norm over the DoFs, ``t`` on ``eval_steps`` phases). Sets of at most ``n_context + 1``
demonstrations are always consistent (the fit is exact); a demonstration on the other side of a jump
is not. The mixture keeps the partition with the **fewest consistent components**, tie-broken by the
smallest sum ``J`` of mean squared deviations:

* **create**: a new demonstration joins the component that stays consistent with it at the lowest
  score ``dJ / mode_distance^2 - log p(k | c)``; if it is consistent with none, it opens a new
  component;
* **merge**: two components are merged when their union is consistent (smallest ``dJ`` first);
* **re-split**: the union of two components is re-partitioned into two when that lowers ``J``
  with both parts consistent. Candidates: the current split and the split at the hyperplane in
  context space where the union's movement jumps (a step fitted to its residuals), each refined
  by alternating the two affine fits (each demonstration to the fit reproducing it better). This
  undoes early mistakes: two or three demonstrations of different modes are always consistent,
  so they may share a component until the jump shows;
* **dissolve**: a component is dissolved when each of its demonstrations can join another one (in
  turn, each by the create rule);
* **evict**: after :meth:`~ContextualMixture.remove`, a component that became inconsistent gives up
  its worst-fitting demonstration, which is re-assigned by the create rule.

The search runs after every update until nothing changes (at most a few passes); it is greedy, so
the partition found can depend on the order of the demonstrations. To revise assignments the model
keeps the ``n`` demonstration vectors ``[w; c]`` it was taught (``n x dim`` floats, 1.1 kB each for
7 DoF x 20 bases); each component's statistics are the Welford accumulation (eqs. 18-20) of its
members in the order they were taught, so :meth:`~ContextualMixture.save` / ``load`` and
``remove`` are exact.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg
import scipy.special
from numpy.typing import ArrayLike, NDArray

from incremp.core import modelfile
from incremp.core.contextual import (
    DEFAULT_CONTEXT_JITTER,
    ContextualProMP,
    SingularContextError,
)
from incremp.core.contextual import FILE_FORMAT as _PROMP_FORMAT
from incremp.core.gaussian import Gaussian, jitter_diagonal, readonly
from incremp.core.promp import (
    DEFAULT_NOISE_VAR,
    DEFAULT_RIDGE,
    ProMP,
    TrajectoryDistribution,
    ViaPoint,
)
from incremp.core.running import MAX_MAGNITUDE
from incremp.core.threads import single_threaded_blas
from incremp.errors import ModelFileError, ShapeError

__all__ = ["ContextualMixture", "MixturePrediction"]

#: ``format`` entry of a saved mixture's header.
FILE_FORMAT = "incremp.ContextualMixture"
#: Current schema version of saved mixtures; files with a larger version are refused.
SCHEMA_VERSION = 1
#: Default ``mode_distance`` (trajectory units).
DEFAULT_MODE_DISTANCE = 1.0
#: Default number of phases at which deviations are measured.
DEFAULT_EVAL_STEPS = 50
_MAX_PASSES = 8
_LLOYD_ITERATIONS = 20
_CACHE_SIZE = 4096
_TEMPLATE = "template."


# ---------------------------------------------------------------------------------------------
# The consistency criterion (pure functions)
# ---------------------------------------------------------------------------------------------
def affine_fit(
    x: NDArray[np.float64], n_weights: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Least-squares affine fit ``w ~ w0 + B (c - c0)`` over the rows ``[w; c]`` of ``x``.

    ``w0, c0`` are the means and ``B = S_wc (S_cc + E)^-1`` (``S`` the data scatter, ``E``
    ``1e-9`` of its diagonal, per coordinate: the minimum-norm solution for rank-deficient contexts,
    and independent of the units of each context coordinate), i.e. the
    regression of eq. 12 on these demonstrations alone, without any prior.

    Args:
        x: ``(m, n_weights + n_context)`` rows ``[w; c]``, ``m >= 1``.
        n_weights: how many leading columns are weights.

    Returns:
        ``(w0 (n_weights,), c0 (n_context,), B^T (n_context, n_weights))``.
    """
    w, c = x[:, :n_weights], x[:, n_weights:]
    w0, c0 = w.mean(axis=0), c.mean(axis=0)
    dc = c - c0
    s_cc = dc.T @ dc
    s_cc[np.diag_indices_from(s_cc)] += jitter_diagonal(s_cc, 1e-9)  # per coordinate: scale-free
    b_t = np.linalg.solve(s_cc, dc.T @ (w - w0))
    return w0, c0, b_t


def affine_residuals(x: NDArray[np.float64], n_weights: int) -> NDArray[np.float64]:
    """``(m, n_weights)`` residuals ``w_i - (w0 + B (c_i - c0))`` of :func:`affine_fit` on ``x``."""
    w0, c0, b_t = affine_fit(x, n_weights)
    return x[:, :n_weights] - w0 - (x[:, n_weights:] - c0) @ b_t


def trajectory_deviations(
    residuals: NDArray[np.float64], psi: NDArray[np.float64], n_dims: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Size of residual weight vectors as trajectories.

    Args:
        residuals: ``(m, n_dims * N)`` DoF-major weight residuals.
        psi: ``(T, N)`` basis matrix of the evaluation phases.
        n_dims: degrees of freedom.

    Returns:
        ``(max_dev, mean_sq)``: per row, ``max_t ||Psi r(t)||`` and ``mean_t ||Psi r(t)||^2``
        (the norm over the DoFs).
    """
    m = residuals.shape[0]
    traj = residuals.reshape(m, n_dims, psi.shape[1]) @ psi.T  # (m, n_dims, T)
    sq = np.sum(traj * traj, axis=1)
    return np.sqrt(sq.max(axis=1)), sq.mean(axis=1)


def trajectory_factor(psi: NDArray[np.float64]) -> NDArray[np.float64]:
    """``R^T`` (``(N, r)``) from ``Psi = Q R``: ``||Psi r||^2 = ||r^T R^T||^2`` for any ``r``.

    Mean squared deviations and Gram matrices of residual trajectories are then computed on
    ``r`` rows of ``R`` instead of ``T`` phases (the same numbers up to rounding, ``T / N``
    times fewer flops); the maximum over the phases still needs the trajectories themselves.
    """
    return np.ascontiguousarray(np.linalg.qr(psi, mode="r").T)


def mean_squares(
    residuals: NDArray[np.float64], psi_r: NDArray[np.float64], n_dims: int, n_steps: int
) -> NDArray[np.float64]:
    """``mean_t ||Psi r(t)||^2`` per row of ``residuals`` (as :func:`trajectory_deviations`).

    Args:
        residuals: ``(m, n_dims * N)`` DoF-major weight residuals.
        psi_r: :func:`trajectory_factor` of the ``(n_steps, N)`` evaluation basis.
        n_dims: degrees of freedom.
        n_steps: ``T``, the number of evaluation phases.
    """
    m = residuals.shape[0]
    w = residuals.reshape(m * n_dims, psi_r.shape[0]) @ psi_r  # (m D, r)
    w *= w
    return w.reshape(m, -1).sum(axis=1) / n_steps


def _split_directions(c: NDArray[np.float64]) -> list[NDArray[np.float64]]:
    """Unit directions in context space along which a jump is looked for.

    One context: the axis. Two: 16 directions evenly spaced over 180 degrees. More: the
    coordinate axes and the principal axes of the contexts.
    """
    n = c.shape[1]
    if n == 1:
        return [np.ones(1)]
    if n == 2:
        a = np.pi * np.arange(16) / 16
        return list(np.column_stack([np.cos(a), np.sin(a)]))
    dc = c - c.mean(axis=0)
    _, _, vt = np.linalg.svd(dc, full_matrices=False)
    return list(np.eye(n)) + list(vt)


# ---------------------------------------------------------------------------------------------
# Prediction value
# ---------------------------------------------------------------------------------------------
class MixturePrediction:
    """``p(tau | c)`` of a mixture: the component posteriors and each component's distribution.

    ``mean``, ``std``, ``cov()``, ``weight_mean`` and ``weight_cov`` are those of the **most
    probable** component (what the robot executes), so the object can stand in for the
    :class:`~incremp.core.promp.TrajectoryDistribution` of a single Gaussian.

    Attributes:
        posteriors: ``(K,)`` ``p(k | c)`` (``(B, K)`` for a batch of contexts); read-only.
        components: ``K`` :class:`~incremp.core.promp.TrajectoryDistribution` s, ``p(tau | c, k)``.
        best: index of the most probable component (``(B,)`` for a batch).
    """

    __slots__ = ("posteriors", "components", "best", "_mean", "_std")

    def __init__(
        self, posteriors: NDArray[np.float64], components: Sequence[TrajectoryDistribution]
    ):
        p = np.array(posteriors, dtype=float)
        self.posteriors = readonly(p)
        self.components = tuple(components)
        if p.shape[-1] != len(self.components):
            raise ShapeError(
                f"{p.shape[-1]} posteriors for {len(self.components)} component distributions"
            )
        best = np.argmax(p, axis=-1)
        self.best = int(best) if p.ndim == 1 else readonly(best)
        self._mean: NDArray | None = None
        self._std: NDArray | None = None

    def __repr__(self) -> str:
        return (
            f"MixturePrediction(n_components={self.n_components}, n_steps={self.n_steps}, "
            f"best={self.best})"
        )

    @property
    def n_components(self) -> int:
        """``K``."""
        return len(self.components)

    @property
    def n_steps(self) -> int:
        """Samples of the trajectories."""
        return self.components[0].n_steps

    @property
    def n_dims(self) -> int:
        """Degrees of freedom."""
        return self.components[0].n_dims

    @property
    def batch_size(self) -> int | None:
        """``B`` for a batch of contexts, None for one."""
        return None if self.posteriors.ndim == 1 else self.posteriors.shape[0]

    def _gather(self, name: str) -> NDArray[np.float64]:
        if self.batch_size is None:
            return getattr(self.components[self.best], name)
        stacked = np.stack([np.asarray(getattr(d, name)) for d in self.components])  # (K, B, ...)
        return readonly(stacked[self.best, np.arange(self.batch_size)])

    @property
    def mean(self) -> NDArray[np.float64]:
        """``(n_steps, n_dims)`` mean of the most probable component (``(B, ...)`` for a batch)."""
        if self._mean is None:
            self._mean = self._gather("mean")
        return self._mean

    @property
    def std(self) -> NDArray[np.float64]:
        """Marginal standard deviations of the most probable component, shaped as :attr:`mean`."""
        if self._std is None:
            self._std = self._gather("std")
        return self._std

    @property
    def weight_mean(self) -> NDArray[np.float64]:
        """Weight mean of the most probable component."""
        return self._gather("weight_mean")

    @property
    def weight_cov(self) -> NDArray[np.float64]:
        """Weight covariance of the most probable component (one context only)."""
        self._single("weight_cov")
        return self.components[self.best].weight_cov

    def cov(self) -> NDArray[np.float64]:
        """Full trajectory covariance of the most probable component (one context only)."""
        self._single("cov()")
        return self.components[self.best].cov()

    def _single(self, what: str) -> None:
        if self.batch_size is not None:
            raise ShapeError(f"{what} of a batch prediction: predict one context")

    def mixture_mean(self) -> NDArray[np.float64]:
        """``sum_k p(k | c) mean_k``: the average of the modes. Never executed (for plots only)."""
        means = np.stack([np.asarray(d.mean) for d in self.components])  # (K, [B,] T, D)
        p = np.moveaxis(self.posteriors, -1, 0)
        return (
            np.tensordot(p, means, axes=(0, 0))
            if p.ndim == 1
            else np.einsum("kb,kbtd->btd", p, means)
        )


def step_gains(
    order: NDArray[np.intp], ps: NDArray[np.float64], q: NDArray[np.float64], s_res: NDArray
) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    """Least-squares gains of the step fits ``j [u^T c > t]`` of ``s_res``, one per cut.

    ``order`` sorts the members by their projections ``u^T c``, ``ps`` are the sorted
    projections; ``q`` is an orthonormal basis of the affine design ``[1, c]`` and ``s_res`` is
    orthogonal to it. For the indicator ``e`` of the members above a cut, the gain is
    ``(e^T s_res)^2 / (|e|^2 - |q^T e|^2)`` (the denominator: ``e``'s squared residual against
    the design). Suffix sums give every cut in O(m C) instead of forming the ``(m, m)``
    indicator matrix.

    Returns:
        ``(start, gain)``: for each cut the first sorted position above it, and its gain (0
        where the step is in the span of the design).
    """
    cuts = np.flatnonzero(np.diff(ps) > 1e-12 * (1.0 + np.abs(ps[:-1])))
    start = cuts + 1
    sq = np.cumsum(q[order][::-1], axis=0)[::-1][start]  # q^T e for every cut, (J, C + 1)
    num = np.cumsum(s_res[order][::-1])[::-1][start]  # e^T s_res
    norm = (order.shape[0] - start) - np.einsum("jc,jc->j", sq, sq)
    return start, np.where(norm > 1e-12, num * num / np.maximum(norm, 1e-300), 0.0)


# ---------------------------------------------------------------------------------------------
# The model
# ---------------------------------------------------------------------------------------------
class _Component:
    """One component: its members (ledger rows, in order), its model and its cost ``J``."""

    __slots__ = ("members", "model", "cost", "gate")

    def __init__(self, members: NDArray[np.intp], model: ContextualProMP, cost: float):
        self.members = members
        self.model = model
        self.cost = cost
        self.gate: tuple[NDArray, NDArray, float] | None = None


class ContextualMixture:
    """A mixture of joint Gaussians ``p(w, c)`` learned online (see the module docstring).

    Args:
        n_dims: degrees of freedom of the trajectories.
        n_context: length of a context vector.
        n_basis: basis functions per DoF (20 in the paper).
        width: basis width (None: the default of the basis).
        noise_var: ``sigma^2`` of eqs. 2 and 17.
        ridge: relative ridge of eq. 4.
        context_jitter: relative jitter added to each component's ``Sigma_cc`` (as in
            :class:`~incremp.core.contextual.ContextualProMP`; also used for ``p(k | c)``).
        mode_distance: the consistency threshold in trajectory units (positions of the
            trajectories, e.g. radians for joints): the smallest difference between two ways of
            doing the task that should be kept apart, larger than how much a person's
            demonstrations of one way scatter about a linear dependence on the context.
        eval_steps: number of phases at which deviations are measured.

    Attributes:
        promp: the :class:`~incremp.core.promp.ProMP` that maps trajectories to weights.

    Every component gets the prior of :meth:`set_prior`, a pseudo-demonstration of the prior's mean
    trajectory at the prior's mean context. A component sees only its share of the data, so the
    prior pulls it more than it pulls a single Gaussian: prefer a weak prior (strength about 0.1).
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
        *,
        mode_distance: float = DEFAULT_MODE_DISTANCE,
        eval_steps: int = DEFAULT_EVAL_STEPS,
    ):
        self._template = ContextualProMP(
            n_dims, n_context, n_basis, width, noise_var, ridge, context_jitter
        )
        mode_distance = float(mode_distance)
        if not (np.isfinite(mode_distance) and mode_distance > 0):
            raise ValueError(
                f"mode_distance must be a positive finite number, got {mode_distance!r}"
            )
        if (
            isinstance(eval_steps, bool)
            or not isinstance(eval_steps, int | np.integer)
            or eval_steps < 2
        ):
            raise ValueError(f"eval_steps must be an integer >= 2, got {eval_steps!r}")
        self.mode_distance = mode_distance
        self.eval_steps = int(eval_steps)
        self._psi = self.promp.basis_matrix(self.eval_steps)
        self._psi_r = readonly(trajectory_factor(self._psi))
        self._x = np.zeros((0, self.dim))
        self._labels = np.zeros(0, dtype=np.intp)
        self._components: list[_Component] = []
        self._forget_cache()

    def __repr__(self) -> str:
        return (
            f"ContextualMixture(n_dims={self.n_dims}, n_context={self.n_context}, "
            f"n_basis={self.n_basis}, n_samples_={self.n_samples_}, "
            f"n_components_={self.n_components_}, mode_distance={self.mode_distance!r})"
        )

    # ------------------------------------------------------------------ sizes and parameters
    @property
    def promp(self) -> ProMP:
        """The :class:`~incremp.core.promp.ProMP` shared by every component."""
        return self._template.promp

    @property
    def n_dims(self) -> int:
        """Degrees of freedom."""
        return self._template.n_dims

    @property
    def n_context(self) -> int:
        """Length of a context."""
        return self._template.n_context

    @property
    def n_basis(self) -> int:
        """Basis functions per DoF."""
        return self._template.n_basis

    @property
    def n_weights(self) -> int:
        """``n_dims * n_basis``."""
        return self._template.n_weights

    @property
    def dim(self) -> int:
        """Dimension of the joint, ``n_weights + n_context``."""
        return self._template.dim

    @property
    def noise_var(self) -> float:
        """``sigma^2``."""
        return self._template.noise_var

    @property
    def context_jitter(self) -> float:
        """Relative jitter of ``Sigma_cc``."""
        return self._template.context_jitter

    @property
    def prior_strength(self) -> float:
        """``kappa0`` of every component's prior (0 without a prior)."""
        return self._template.prior_strength

    # ------------------------------------------------------------------ learned state
    @property
    def is_fitted(self) -> bool:
        """True once there is a prior or at least one demonstration."""
        return self._template.is_fitted or self.n_samples_ > 0

    @property
    def n_samples_(self) -> int:
        """Number of demonstrations learned."""
        return int(self._x.shape[0])

    @property
    def n_components_(self) -> int:
        """Number of components (0 before the first demonstration)."""
        return len(self._components)

    @property
    def labels_(self) -> NDArray[np.intp]:
        """``(n_samples_,)`` component of each demonstration, in the order taught; a copy."""
        return self._labels.copy()

    @property
    def samples_(self) -> NDArray[np.float64]:
        """``(n_samples_, dim)`` the ``[w; c]`` vectors taught, in order; a copy."""
        return self._x.copy()

    @property
    def priors_(self) -> NDArray[np.float64]:
        """``(K,)`` mixing proportions ``pi_k = n_k / n``."""
        n = np.array([c.members.size for c in self._components], dtype=float)
        return n / n.sum() if n.size else n

    @property
    def means_(self) -> NDArray[np.float64]:
        """``(K, dim)`` component means ``mu_k`` (posterior, with the prior)."""
        return np.array([c.model.mean_ for c in self._components]).reshape(-1, self.dim)

    @property
    def covariances_(self) -> NDArray[np.float64]:
        """``(K, dim, dim)`` component covariances ``Sigma_k`` (posterior, with the prior)."""
        return np.array([c.model.cov_ for c in self._components]).reshape(-1, self.dim, self.dim)

    def component(self, k: int) -> ContextualProMP:
        """A copy of component ``k`` as a :class:`~incremp.core.contextual.ContextualProMP`."""
        if not 0 <= int(k) < self.n_components_:
            raise IndexError(f"component {k} does not exist; the mixture has {self.n_components_}")
        return self._components[int(k)].model.copy()

    def deviations(self) -> NDArray[np.float64]:
        """``(n_samples_,)`` each demonstration's deviation from its component's affine fit.

        ``max_t ||tau_i(t) - tau_hat(t; c_i)||`` in trajectory units; all are at most
        :attr:`mode_distance` (the consistency criterion).
        """
        out = np.zeros(self.n_samples_)
        for comp in self._components:
            out[comp.members] = self._deviations(comp.members)
        return out

    # ------------------------------------------------------------------ prior
    def set_prior(
        self,
        trajectory=None,
        weight_std: float | ArrayLike = 1.0,
        context_mean: float | ArrayLike = 0.0,
        context_std: float | ArrayLike = 1.0,
        strength: float = 1.0,
    ) -> ContextualMixture:
        """Set every component's Normal-Inverse-Wishart prior (as ``ContextualProMP.set_prior``).

        The demonstrations are kept; the components are rebuilt with the new prior.

        Returns:
            self.
        """
        self._template.set_prior(trajectory, weight_std, context_mean, context_std, strength)
        for comp in self._components:
            comp.model = self._build(comp.members)
            comp.gate = None
            self._gate_stack = None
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
    ) -> ContextualMixture:
        """Construct a mixture (``**kwargs`` go to the constructor) and :meth:`set_prior` it."""
        model = cls(n_dims, n_context, **kwargs)
        return model.set_prior(trajectory, weight_std, context_mean, context_std, strength)

    # ------------------------------------------------------------------ input checks
    def _context(self, context: ArrayLike, *, batch: bool = False) -> NDArray[np.float64]:
        return self._template.check_context(context, batch=batch)

    def _row(self, weights: ArrayLike, context: ArrayLike) -> NDArray[np.float64]:
        return np.concatenate([self._template.check_weights(weights), self._context(context)])

    def _trajectory_weights(self, trajectory) -> NDArray[np.float64]:
        return self._template.trajectory_weights(trajectory)

    def _check_jitter(self) -> None:
        """A mixture needs ``context_jitter > 0`` or a prior (refused before any change)."""
        if self.context_jitter == 0.0 and not self._template.is_fitted:
            raise SingularContextError(
                "ContextualMixture with context_jitter=0 and no prior cannot be fitted: a "
                "component born from one demonstration has a zero context covariance, so "
                "p(k | c) is undefined. Use context_jitter > 0 (the default is "
                f"{DEFAULT_CONTEXT_JITTER:g}) or set a prior (set_prior(...))"
            )

    # ------------------------------------------------------------------ criterion
    def _evaluate(self, members: NDArray[np.intp]) -> tuple[bool, float]:
        """``(consistent, J)`` of the demonstrations ``members`` (memoized).

        ``J`` is the sum of the members' mean squared deviations (:func:`mean_squares`); the
        consistency test (every ``max_t`` deviation at most :attr:`mode_distance`) is decided
        by two exact bounds where they suffice (:meth:`_consistent`), else by the trajectories.
        """
        key = members.tobytes()
        hit = self._cache.get(key)
        if hit is None:
            resid = affine_residuals(self._x[members], self.n_weights)
            msq = mean_squares(resid, self._psi_r, self.n_dims, self.eval_steps)
            hit = (self._consistent(resid, msq), float(msq.sum()))
            if len(self._cache) >= _CACHE_SIZE:
                self._cache.clear()
            self._cache[key] = hit
        return hit

    def _consistent(self, resid: NDArray[np.float64], msq: NDArray[np.float64]) -> bool:
        """Whether ``max_t ||Psi r_i(t)|| <= mode_distance`` for every residual row ``r_i``.

        Exact bounds decide most rows without the ``(m, D, T)`` trajectories: the maximum over
        the phases is at least the mean (``msq``), and at most ``sum_d max_n |r_dn|^2``, since
        every row ``psi_t`` of the basis is a convex combination (non-negative, summing to 1).
        A relative margin of 1e-9 keeps the rounding of either side from deciding; only rows
        between the bounds get their trajectories (:func:`trajectory_deviations`).
        """
        d2 = self.mode_distance**2
        if bool(np.any(msq > d2 * (1.0 + 1e-9))):
            return False
        m = resid.shape[0]
        peak = np.abs(resid.reshape(m, self.n_dims, self.n_basis)).max(axis=2)
        peak *= peak
        open_rows = peak.sum(axis=1) > d2 * (1.0 - 1e-9)
        if not open_rows.any():
            return True
        dev, _ = trajectory_deviations(resid[open_rows], self._psi, self.n_dims)
        return bool(np.all(dev <= self.mode_distance))

    def _deviations(self, members: NDArray[np.intp]) -> NDArray[np.float64]:
        """``max_t`` deviation of each of ``members`` from their affine fit (trajectory units)."""
        resid = affine_residuals(self._x[members], self.n_weights)
        return trajectory_deviations(resid, self._psi, self.n_dims)[0]

    def _forget_cache(self) -> None:
        """Drop memoized evaluations (after the ledger's row indices changed)."""
        self._cache = {}
        self._tried = set()
        self._gate_stack = None

    def _build(self, members: NDArray[np.intp]) -> ContextualProMP:
        """A component model: the prior, then the members' Welford updates in ledger order."""
        model = self._template.copy()
        nw = self.n_weights
        for i in members:
            model.partial_fit_weights(self._x[i, :nw], self._x[i, nw:])
        return model

    def _gate(self, comp: _Component) -> tuple[NDArray, NDArray, float]:
        """``(mu_c, L^-1, log det)`` of component ``comp``'s ``Sigma_cc + J = L L^T``."""
        if comp.gate is None:
            # L and L^-1 of the component's conditioning (its C x C factor, in plain floats: a
            # LAPACK triangular solve here waited milliseconds for OpenBLAS threads, unguarded)
            cond = comp.model.conditioning()
            logdet = 2.0 * float(np.sum(np.log(np.diag(cond.chol))))
            comp.gate = (cond.mu_c, cond.chol_inv, logdet)
        return comp.gate

    def _gates(self) -> tuple[NDArray, NDArray, NDArray]:
        """Stacked gates: ``mu (K, C)``, ``L^-1 (K, C, C)``, ``log pi_k - log det_k / 2 (K,)``."""
        if self._gate_stack is None:
            gates = [self._gate(comp) for comp in self._components]
            mu = np.array([g[0] for g in gates])
            inv = np.array([g[1] for g in gates])
            const = np.log(self.priors_) - 0.5 * np.array([g[2] for g in gates])
            self._gate_stack = (mu, inv, const)
        return self._gate_stack

    def _log_posteriors(self, c: NDArray[np.float64]) -> NDArray[np.float64]:
        """``log p(k | c)`` for ``(n_context,)`` -> ``(K,)`` or ``(B, n_context)`` -> ``(B, K)``."""
        mu, inv, const = self._gates()
        r = np.einsum("kij,...kj->...ki", inv, c[..., None, :] - mu)
        logp = const - 0.5 * np.einsum("...ki,...ki->...k", r, r)
        # numpy's logaddexp reduction: the stable log-sum-exp without scipy's ~70 us dispatch
        return logp - np.logaddexp.reduce(logp, axis=-1, keepdims=True)

    # ------------------------------------------------------------------ the partition search
    def _commit(self, k: int, members: NDArray[np.intp], cost: float) -> None:
        comp = self._components[k]
        old = comp.members
        if (
            old.size
            and members.size == old.size + 1
            and np.array_equal(members[:-1], old)
            and (members[-1] > old[-1])
        ):
            nw = self.n_weights
            i = members[-1]
            comp.model.partial_fit_weights(self._x[i, :nw], self._x[i, nw:])  # same as a rebuild
        else:
            comp.model = self._build(members)
        comp.members, comp.cost, comp.gate = members, cost, None
        self._gate_stack = None
        self._labels[members] = k

    def _new_component(self, members: NDArray[np.intp]) -> None:
        cost = self._evaluate(members)[1]
        self._components.append(_Component(members, self._build(members), cost))
        self._gate_stack = None
        self._labels[members] = len(self._components) - 1

    def _drop_empty(self) -> None:
        keep = [c for c in self._components if c.members.size]
        self._gate_stack = None
        if len(keep) != len(self._components):
            self._components = keep
            for k, comp in enumerate(keep):
                self._labels[comp.members] = k

    def _best_home(
        self,
        i: int,
        homes: dict[int, tuple[NDArray[np.intp], float]],
        log_post: NDArray[np.float64],
    ) -> tuple[int, NDArray[np.intp], float] | None:
        """The best consistent home of row ``i`` among ``homes`` (``k -> (members, J)``)."""
        best = None
        d2 = self.mode_distance**2
        for k, (members, cost) in homes.items():
            cand = np.sort(np.append(members, i))
            ok, new_cost = self._evaluate(cand)
            if not ok:
                continue
            score = (new_cost - cost) / d2 - log_post[k]
            if best is None or score < best[0]:
                best = (score, k, cand, new_cost)
        return None if best is None else best[1:]

    def _assign(self, i: int) -> None:
        """Put row ``i`` into its best consistent component, or a new one (the create rule)."""
        if self._components:
            log_post = self._log_posteriors(self._x[i, self.n_weights :])
            homes = {k: (c.members, c.cost) for k, c in enumerate(self._components)}
            found = self._best_home(i, homes, log_post)
            if found is not None:
                k, members, cost = found
                self._commit(k, members, cost)
                return
        self._new_component(np.array([i], dtype=np.intp))

    def _evict(self) -> bool:
        """Re-assign the worst member of every inconsistent component; True if any."""
        evicted = []
        for comp in self._components:
            n_before = comp.members.size
            while comp.members.size > 1:
                if self._evaluate(comp.members)[0]:
                    break
                worst = comp.members[int(np.argmax(self._deviations(comp.members)))]
                evicted.append(worst)
                comp.members = comp.members[comp.members != worst]
            if comp.members.size != n_before:
                comp.model = self._build(comp.members)
                comp.cost = self._evaluate(comp.members)[1]
                comp.gate = None
                self._gate_stack = None
        if not evicted:
            return False
        self._labels[np.array(evicted)] = -1
        self._drop_empty()
        for i in sorted(evicted):
            self._assign(int(i))
        return True

    def _merge_once(self) -> bool:
        """Merge the consistent pair with the smallest ``dJ``; True if one was merged."""
        best = None
        comps = self._components
        for a in range(len(comps)):
            for b in range(a + 1, len(comps)):
                members = np.sort(np.concatenate([comps[a].members, comps[b].members]))
                ok, cost = self._evaluate(members)
                if ok:
                    dj = cost - comps[a].cost - comps[b].cost
                    if best is None or dj < best[0]:
                        best = (dj, a, b, members, cost)
        if best is None:
            return False
        _, a, b, members, cost = best
        comps[b].members = np.zeros(0, dtype=np.intp)
        self._commit(a, members, cost)
        self._drop_empty()
        return True

    def _dissolve_once(self) -> bool:
        """Dissolve one component whose every member fits elsewhere; True if one was dissolved."""
        order = sorted(range(len(self._components)), key=lambda k: self._components[k].members.size)
        for k in order:
            victim = self._components[k]
            homes = {j: (c.members, c.cost) for j, c in enumerate(self._components) if j != k}
            placed = True
            for i in victim.members:
                log_post = self._log_posteriors(self._x[i, self.n_weights :])
                found = self._best_home(int(i), homes, log_post)
                if found is None:
                    placed = False
                    break
                j, members, cost = found
                homes[j] = (members, cost)
            if not placed:
                continue
            victim.members = np.zeros(0, dtype=np.intp)
            for j, (members, cost) in homes.items():
                if members.size != self._components[j].members.size:
                    self._commit(j, members, cost)
            self._drop_empty()
            return True
        return False

    def _lloyd(
        self, members: NDArray[np.intp], first: NDArray[np.bool_]
    ) -> NDArray[np.bool_] | None:
        """Two affine fits by alternation (each member to the fit that reproduces it better)."""
        x = self._x[members]
        nw = self.n_weights
        lab = first.copy()
        for _ in range(_LLOYD_ITERATIONS):
            if lab.all() or not lab.any():
                return None
            msq = []
            for part in (~lab, lab):
                w0, c0, b_t = affine_fit(x[part], nw)
                resid = x[:, :nw] - w0 - (x[:, nw:] - c0) @ b_t
                msq.append(mean_squares(resid, self._psi_r, self.n_dims, self.eval_steps))
            new = msq[1] < msq[0]
            new[np.isclose(msq[1], msq[0], rtol=1e-9, atol=0.0)] = lab[
                np.isclose(msq[1], msq[0], rtol=1e-9, atol=0.0)
            ]
            if np.array_equal(new, lab):
                break
            lab = new
        return None if lab.all() or not lab.any() else lab

    def _jump_split(self, members: NDArray[np.intp]) -> NDArray[np.bool_] | None:
        """Where in context space the members' movement jumps: a split along a hyperplane.

        The residuals of the members' single affine fit are summarized by their first
        principal component score ``s`` (as trajectories). For every direction ``u`` of
        :func:`_split_directions` and every threshold between two projections ``u^T c_i``, ``s``
        is fitted by an affine function of ``c`` plus a step ``j [u^T c > t]``; the split of the
        best such fit (least squares) is returned (None if all contexts coincide).
        """
        x = self._x[members]
        m = members.size
        resid = affine_residuals(x, self.n_weights)
        # (from the trajectories themselves: the Gram matrix in the coordinates of
        # trajectory_factor is equal up to rounding, but the split can sit on a near-tie)
        traj = (resid.reshape(m, self.n_dims, self.n_basis) @ self._psi.T).reshape(m, -1)
        traj -= traj.mean(axis=0)
        gram = traj @ traj.T  # (m, m): cheaper than the SVD of traj; only the top pair is needed
        vals, vecs = scipy.linalg.eigh(gram, subset_by_index=[m - 1, m - 1], check_finite=False)
        score = vecs[:, -1] * np.sqrt(max(vals[-1], 0.0))
        c = x[:, self.n_weights :]
        design = np.column_stack([np.ones(m), c - c.mean(axis=0)])
        q, _ = np.linalg.qr(design)
        s_res = score - q @ (q.T @ score)
        best = None
        for u in _split_directions(c):
            proj = c @ u
            order = np.argsort(proj, kind="stable")
            start, gain = step_gains(order, proj[order], q, s_res)
            if start.size == 0:
                continue
            j = int(np.argmax(gain))
            # a tie (the same split seen from two directions) goes to the first direction,
            # whatever the rounding
            if best is None or gain[j] > best[0] * (1.0 + 1e-9):
                lab = np.zeros(m, dtype=bool)
                lab[order[start[j] :]] = True
                best = (gain[j], lab)
        return None if best is None else best[1]

    def _resplit_once(self) -> bool:
        """Re-partition a pair of components into two with a lower total ``J``; True if done.

        The union of the pair is split two ways, from the current partition and where its
        movement jumps (:meth:`_jump_split`), each refined by alternating affine fits; the best
        split in which both parts are consistent replaces the pair if it lowers ``J``.
        """
        comps = self._components
        tol = 1e-9 * self.mode_distance**2 * max(1, self.n_samples_)
        for a in range(len(comps)):
            for b in range(a + 1, len(comps)):
                key = (comps[a].members.tobytes(), comps[b].members.tobytes())
                if key in self._tried:
                    continue
                members = np.sort(np.concatenate([comps[a].members, comps[b].members]))
                old = comps[a].cost + comps[b].cost
                best = None
                starts = [np.isin(members, comps[b].members), self._jump_split(members)]
                for first in (f for f in starts if f is not None):
                    lab = self._lloyd(members, first)
                    if lab is None:
                        continue
                    pa, pb = members[~lab], members[lab]
                    ok_a, cost_a = self._evaluate(pa)
                    ok_b, cost_b = self._evaluate(pb)
                    if ok_a and ok_b and cost_a + cost_b < old - tol:
                        if best is None or cost_a + cost_b < best[0]:
                            best = (cost_a + cost_b, pa, cost_a, pb, cost_b)
                if best is not None:
                    _, pa, cost_a, pb, cost_b = best
                    self._commit(a, pa, cost_a)
                    self._commit(b, pb, cost_b)
                    return True
                self._tried.add(key)
        return False

    @single_threaded_blas
    def _settle(self) -> None:
        for _ in range(_MAX_PASSES):
            changed = self._evict()
            while len(self._components) > 1 and self._merge_once():
                changed = True
            if len(self._components) > 1 and self._resplit_once():
                changed = True
            while len(self._components) > 1 and self._dissolve_once():
                changed = True
            if not changed:
                return

    # ------------------------------------------------------------------ learning
    def partial_fit(self, trajectory, context: ArrayLike) -> ContextualMixture:
        """Learn one demonstration (eq. 4, then the create / merge rules); see the module doc.

        Args:
            trajectory: ``(n_steps, n_dims)`` (any ``n_steps >= 2``) or an object with
                ``.positions``.
            context: ``(n_context,)``.

        Returns:
            self.
        """
        return self.partial_fit_weights(self._trajectory_weights(trajectory), context)

    def partial_fit_weights(self, weights: ArrayLike, context: ArrayLike) -> ContextualMixture:
        """Learn one ``(n_weights,)`` weight vector with its ``(n_context,)`` context."""
        row = self._row(weights, context)
        self._check_jitter()
        self._x = np.vstack([self._x, row[None]])
        self._labels = np.append(self._labels, -1)
        self._assign(self.n_samples_ - 1)
        self._settle()
        return self

    def fit(self, trajectories: Sequence, contexts: ArrayLike) -> ContextualMixture:
        """Reset the demonstrations (the prior stays) and :meth:`partial_fit` every pair in order.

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
        rows = [
            self._row(self._trajectory_weights(t), c)
            for t, c in zip(trajectories, contexts, strict=True)
        ]
        self.reset()
        for row in rows:
            self.partial_fit_weights(row[: self.n_weights], row[self.n_weights :])
        return self

    def remove(self, trajectory, context: ArrayLike) -> ContextualMixture:
        """Forget one demonstration learned by :meth:`partial_fit` with the same inputs.

        Raises:
            ValueError: if the pair was not learned (the model is then unchanged).
        """
        return self.remove_weights(self._trajectory_weights(trajectory), context)

    def remove_weights(self, weights: ArrayLike, context: ArrayLike) -> ContextualMixture:
        """Forget one demonstration learned by :meth:`partial_fit_weights` (the latest equal one).

        Its component is rebuilt from the remaining members; if that makes it inconsistent, the
        worst-fitting members are re-assigned (the evict rule), then merges and dissolves run.

        Raises:
            ValueError: if ``[weights; context]`` was not learned (the model is then unchanged).
        """
        row = self._row(weights, context)
        scale = np.maximum(np.abs(self._x), np.abs(row)) if self.n_samples_ else row
        match = np.flatnonzero(np.all(np.abs(self._x - row) <= 1e-12 * (1.0 + scale), axis=1))
        if match.size == 0:
            raise ValueError(
                "cannot remove: this (weights, context) pair was not learned by the mixture "
                f"({self.n_samples_} demonstrations; context {row[self.n_weights :].tolist()})"
            )
        i = int(match[-1])
        k = int(self._labels[i])
        self._forget_cache()
        keep = np.arange(self.n_samples_) != i
        self._x = self._x[keep]
        self._labels = self._labels[keep]
        for comp in self._components:
            m = comp.members[comp.members != i]
            comp.members = m - (m > i)
        comp = self._components[k]
        if comp.members.size:
            comp.model = self._build(comp.members)
            comp.cost = self._evaluate(comp.members)[1]
            comp.gate = None
            self._gate_stack = None
        else:
            self._components[k].members = np.zeros(0, dtype=np.intp)
        self._drop_empty()
        self._settle()
        return self

    def reset(self) -> ContextualMixture:
        """Forget every demonstration (the prior stays). Returns self."""
        self._x = np.zeros((0, self.dim))
        self._labels = np.zeros(0, dtype=np.intp)
        self._components = []
        self._forget_cache()
        return self

    # ------------------------------------------------------------------ inference
    def _models(self) -> list[ContextualProMP]:
        return [c.model for c in self._components] or [self._template]

    def trajectory_prior(self, n_steps: int = 100) -> MixturePrediction:
        """``p(tau) = sum_k pi_k p(tau | k)``: each component's weight marginal (eqs. 7-9).

        ``mean``/``std`` are those of the largest component (as in :meth:`predict`); without
        demonstrations, the prior's.
        """
        models = self._models()
        priors = self.priors_ if self._components else np.ones(1)
        return MixturePrediction(priors, [m.trajectory_prior(n_steps) for m in models])

    def responsibilities(self, context: ArrayLike) -> NDArray[np.float64]:
        """``p(k | c)``: ``(K,)`` for one ``(n_context,)`` context, ``(B, K)`` for a batch."""
        c = self._context(context, batch=True)
        if not self._components:
            self._template.require_fitted()
            return np.ones(c.shape[:-1] + (1,))
        return np.exp(self._log_posteriors(c))

    def predict(
        self,
        context: ArrayLike,
        n_steps: int = 100,
        via_points: Sequence[ViaPoint] | None = None,
    ) -> MixturePrediction:
        """``p(k | c)`` and every ``p(tau | c, k)`` (eqs. 11-17 per component).

        With via points, every component is conditioned on them as well
        (:meth:`ContextualProMP.predict_via_points`), and the posteriors become
        ``p(k | c, y) ~ p(k | c) p(y | c, k)``: a via point that only one mode can reach selects
        that mode.

        Args:
            context: ``(n_context,)`` or a batch ``(B, n_context)``.
            n_steps: samples of the returned trajectories.
            via_points: optional :class:`~incremp.core.promp.ViaPoint` s.

        Returns:
            A :class:`MixturePrediction`; its ``.mean`` is the most probable component's mean.
            Before the first demonstration there is one component: the prior.

        Raises:
            NotFittedError: with no data and no prior.
        """
        c = self._context(context, batch=True)
        if not via_points:
            post = self.responsibilities(c)
            return MixturePrediction(post, [m.predict(c, n_steps=n_steps) for m in self._models()])
        results = [m.predict_via_points(c, via_points, n_steps) for m in self._models()]
        log_ev = np.stack([np.asarray(r[1], dtype=float) for r in results], axis=-1)
        if self._components:
            logp = self._log_posteriors(c) + log_ev
        else:
            self._template.require_fitted()
            logp = log_ev
        post = np.exp(logp - scipy.special.logsumexp(logp, axis=-1, keepdims=True))
        return MixturePrediction(post, [r[0] for r in results])

    def condition(self, context: ArrayLike) -> tuple[NDArray[np.float64], tuple[Gaussian, ...]]:
        """The conditional mixture in weight space, ``p(w | c) = sum_k p(k | c) N(w; ...)``.

        Args:
            context: one ``(n_context,)`` context.

        Returns:
            ``(posteriors (K,), K Gaussians p(w | c, k))`` (eqs. 12-13 per component).
        """
        c = self._context(context)
        post = self.responsibilities(c)
        return post, tuple(m.predict_weights(c) for m in self._models())

    def predict_weights(self, context: ArrayLike) -> Gaussian:
        """``p(w | c, k*)`` of the most probable component ``k*`` for one context."""
        post, gaussians = self.condition(context)
        return gaussians[int(np.argmax(post))]

    def novelty(self, context: ArrayLike) -> float | NDArray[np.float64]:
        """Mahalanobis distance of ``context`` to the nearest component's ``p(c | k)``.

        With one component this is :meth:`ContextualProMP.novelty`. A float for one context,
        ``(B,)`` for a batch.
        """
        c = self._context(context, batch=True)
        d = np.min(np.stack([np.atleast_1d(m.novelty(c)) for m in self._models()]), axis=0)
        return float(d[0]) if c.ndim == 1 else d

    # ------------------------------------------------------------------ copies and files
    def copy(self) -> ContextualMixture:
        """An independent deep copy (learning one does not change the other)."""
        out = ContextualMixture.__new__(ContextualMixture)
        out._template = self._template.copy()
        out.mode_distance = self.mode_distance
        out.eval_steps = self.eval_steps
        out._psi, out._psi_r = self._psi, self._psi_r  # read-only, of the same basis
        out._x = self._x.copy()
        out._labels = self._labels.copy()
        out._components = [
            _Component(c.members.copy(), c.model.copy(), c.cost) for c in self._components
        ]
        out._cache = dict(self._cache)
        out._tried = set(self._tried)
        out._gate_stack = None
        return out

    def to_state(self) -> tuple[dict[str, Any], dict[str, NDArray]]:
        """The exact state: a JSON-able header and named arrays (see :meth:`from_state`).

        The arrays are the prior (``template.*``, a ``ContextualProMP`` state without data), the
        demonstrations ``samples`` ``(n, dim)`` and their ``labels`` ``(n,)``; the components are
        rebuilt from them.
        """
        t_header, t_arrays = self._template.to_state()
        header = {
            "format": FILE_FORMAT,
            "schema_version": SCHEMA_VERSION,
            "template": t_header,
            "mode_distance": self.mode_distance,
            "eval_steps": self.eval_steps,
            "n_samples": self.n_samples_,
            "n_components": self.n_components_,
        }
        arrays: dict[str, NDArray] = {_TEMPLATE + k: v for k, v in t_arrays.items()}
        arrays["samples"] = self._x.copy()
        arrays["labels"] = self._labels.astype(np.int64)
        return header, arrays

    @staticmethod
    def file_limits(header: dict[str, Any]) -> dict[str, int]:
        """``{array name: largest number of elements}`` a mixture file with ``header`` may hold.

        Raises:
            ModelFileError: if the header's dimensions are missing or out of bounds.
        """
        modelfile.check_header(header, FILE_FORMAT, SCHEMA_VERSION, what="mixture")
        template = header.get("template")
        if not isinstance(template, dict):
            raise ModelFileError(f"mixture header has no 'template' object (got {template!r})")
        limits = ContextualProMP.file_limits(template, _TEMPLATE)
        dim = modelfile.check_dims(template)
        n = modelfile.header_int(header, "n_samples", 0, modelfile.MAX_FILE_BYTES // (8 * dim))
        limits.update({"samples": n * dim, "labels": n})
        return limits

    @classmethod
    def from_state(cls, header: dict[str, Any], arrays: dict[str, ArrayLike]) -> ContextualMixture:
        """Rebuild a mixture from :meth:`to_state` output.

        Raises:
            ModelFileError: if the header is foreign or from a newer schema, or the arrays are
                missing or inconsistent.
        """
        modelfile.check_header(header, FILE_FORMAT, SCHEMA_VERSION, what="mixture")
        try:
            t_arrays = {
                k[len(_TEMPLATE) :]: v for k, v in arrays.items() if k.startswith(_TEMPLATE)
            }
            t_header = header["template"]
            if isinstance(t_header, dict) and t_header.get("format") != _PROMP_FORMAT:
                raise ModelFileError(f"the mixture's template is not a {_PROMP_FORMAT}")
            template = ContextualProMP.from_state(t_header, t_arrays)
            x = np.array(arrays["samples"], dtype=float)
            labels = np.array(arrays["labels"])
            out = cls.__new__(cls)
            out._template = template
            out.mode_distance = float(header["mode_distance"])
            out.eval_steps = int(header["eval_steps"])
        except (KeyError, TypeError, ValueError, OverflowError) as err:
            if isinstance(err, ModelFileError):
                raise
            raise ModelFileError(f"inconsistent mixture state: {err}") from err
        if not (np.isfinite(out.mode_distance) and out.mode_distance > 0) or not (
            2 <= out.eval_steps <= 100_000
        ):
            raise ModelFileError(
                f"mixture header has mode_distance {out.mode_distance!r} and eval_steps "
                f"{out.eval_steps!r}; expected a positive number and an integer in [2, 100000]"
            )
        if labels.dtype.kind not in "iu":
            raise ModelFileError(f"the mixture's labels must be integers, got {labels.dtype}")
        if template.n_samples_ != 0:
            raise ModelFileError(
                f"the prior template holds {template.n_samples_} samples, expected 0"
            )
        if x.ndim != 2 or x.shape[1] != template.dim or labels.shape != (x.shape[0],):
            raise ModelFileError(
                f"samples {x.shape} / labels {labels.shape} do not match dimension {template.dim}"
            )
        if not np.all(np.isfinite(x)):
            raise ModelFileError("the mixture's samples hold NaN or inf")
        if x.size and float(np.abs(x).max()) > MAX_MAGNITUDE:
            raise ModelFileError(
                f"the mixture's samples hold a value of magnitude {float(np.abs(x).max()):.3g},"
                f" above the bound {MAX_MAGNITUDE:g}"
            )
        k = int(labels.max()) + 1 if labels.size else 0
        if labels.size and (labels.min() < 0 or set(np.unique(labels).tolist()) != set(range(k))):
            raise ModelFileError(
                f"labels must be 0..K-1 with every component used, got {np.unique(labels)}"
            )
        out._psi = out.promp.basis_matrix(out.eval_steps)
        out._psi_r = readonly(trajectory_factor(out._psi))
        out._forget_cache()
        out._x = x
        out._labels = labels.astype(np.intp)
        out._components = []
        for j in range(k):
            members = np.flatnonzero(out._labels == j)
            out._components.append(
                _Component(members, out._build(members), out._evaluate(members)[1])
            )
        return out

    def save(self, path: str | os.PathLike) -> Path:
        """Write the mixture to ``path`` (an ``.npz``: arrays plus a JSON header; no pickle).

        Written to a temporary name and renamed, so a crash never leaves half a file.

        Returns:
            The path written.
        """
        return modelfile.write(path, *self.to_state())

    @classmethod
    def load(cls, path: str | os.PathLike) -> ContextualMixture:
        """Read a mixture written by :meth:`save`; learning resumes exactly where it stopped.

        Raises:
            FileNotFoundError: if ``path`` does not exist.
            ModelFileError: if the file is truncated, not an incremp mixture, or from a newer
                schema.
        """
        header, arrays = modelfile.read(path, cls.file_limits)
        return cls.from_state(header, arrays)
