"""The fast paths of the core against the reference computations they replace.

* the ``C x C`` factorization in Python floats (``core/small.py``) against LAPACK;
* the marginal variances as ``Q @ triangles`` (basis pair products) and the explained part from
  the step table, against ``diag(Phi Sigma_w|c Phi^T)`` written from the closed form, with and
  without a prior, for step counts inside and beyond the pair cache;
* via points in block form (``observe_blocks``) against the dense ``H`` (``observe``).
"""

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from incremp.core import promp as promp_module
from incremp.core import small
from incremp.core.contextual import ContextualProMP
from incremp.core.gaussian import Gaussian
from incremp.core.promp import (
    ProMP,
    ViaPoint,
    basis_pair_indices,
    basis_pairs,
    observe,
    observe_blocks,
    via_point_blocks,
    via_point_rows,
)

SETTINGS = settings(max_examples=40, deadline=None)


def spd(rng, c, cond_exp):
    q, _ = np.linalg.qr(rng.standard_normal((c, c)))
    eig = 10.0 ** rng.uniform(-cond_exp, 0, c)
    a = (q * eig) @ q.T * 10.0 ** rng.uniform(-6, 6)
    return 0.5 * (a + a.T)


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), c=st.integers(1, 4), cond_exp=st.floats(0, 8))
@example(seed=485958, c=2, cond_exp=7.5)  # found by hypothesis: the tolerance's reason
def test_small_factor_equals_lapack(seed, c, cond_exp):
    a = spd(np.random.default_rng(seed), c, cond_exp)
    got = small.factor(a.tolist(), 1e-12)
    ref = small._factor_lapack(a.tolist(), 1e-12)
    assert got is not None and ref is not None
    low, inv, ainv = (np.array(x) for x in got)
    chol = np.linalg.cholesky(a)
    # a pivot sqrt(a_jj - sum l_jk^2) cancels: its rounding error is about eps * max|a| / l_jj
    # (cond 3e5, seed 485958: l_22 = 7.6e-4 differs from LAPACK's by 9e-15)
    eps = np.finfo(float).eps
    atol = 1e-14 * np.sqrt(a.max()) + 16 * eps * np.abs(a).max() / np.diag(chol).min()
    np.testing.assert_allclose(low, chol, rtol=1e-12, atol=atol)
    np.testing.assert_allclose(low @ low.T, a, rtol=1e-10, atol=1e-13 * np.abs(a).max())
    np.testing.assert_allclose(inv @ low, np.eye(c), atol=1e-8)
    ref_inv = np.linalg.inv(a)
    np.testing.assert_allclose(ainv, ref_inv, rtol=1e-7, atol=1e-9 * np.abs(ref_inv).max())
    for mine, theirs in zip(got, ref, strict=True):
        np.testing.assert_allclose(mine, theirs, rtol=1e-7, atol=1e-9 * np.abs(theirs).max())


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), c=st.integers(1, 4), scale=st.floats(1e-6, 1e6))
def test_small_factor_refuses_what_lapack_refuses(seed, c, scale):
    rng = np.random.default_rng(seed)
    # rank c - 1 with an exactly zero last pivot: the last row and column repeat the first. (A
    # rounded v @ v.T of rank c - 1 is not singular in floating point: at c = 3 its last pivot
    # can sit above the threshold, and LAPACK accepts it too.)
    singular = np.zeros((1, 1))
    if c > 1:
        singular = spd(rng, c, 1) * scale
        singular[-1, :] = singular[0, :]
        singular[:, -1] = singular[:, 0]
    assert small.factor(singular.tolist(), 1e-12) is None
    assert small._factor_lapack(singular.tolist(), 1e-12) is None
    indefinite = spd(rng, c, 1)
    indefinite[-1, -1] = -abs(indefinite[-1, -1])
    assert small.factor(indefinite.tolist(), 1e-12) is None
    nan = spd(rng, c, 1)
    nan[0, 0] = np.nan
    assert small.factor(nan.tolist(), 1e-12) is None


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n_basis=st.integers(1, 25), n_steps=st.integers(2, 120))
def test_basis_pairs_give_every_quadratic_form(seed, n_basis, n_steps):
    model = ProMP(1, n_basis)
    q = basis_pairs(model.basis, n_steps)
    assert q is not None
    psi = model.basis_matrix(n_steps)
    a = np.random.default_rng(seed).standard_normal((n_basis, n_basis))
    a = a + a.T
    i, j, _ = basis_pair_indices(n_basis)
    expected = np.einsum("tn,nm,tm->t", psi, a, psi)
    np.testing.assert_allclose(q @ a[i, j], expected, rtol=1e-10, atol=1e-12 * np.abs(a).max())


def demos(rng, n, n_dims, n_context):
    trajs, contexts = [], []
    for _ in range(n):
        c = rng.uniform(-1, 1, n_context)
        z = np.linspace(0, 1, 30 + int(rng.integers(0, 20)))[:, None]
        amp = 1 + np.arange(n_dims)[None, :]
        tau = c[0] * np.sin(np.pi * z * amp) + c[-1] * z + 0.05 * rng.normal(size=(len(z), n_dims))
        trajs.append(tau)
        contexts.append(c)
    return trajs, np.array(contexts)


def closed_form(model, c, n_steps):
    """Mean and std of p(tau | c) from eqs. 12-13 and 16-17, written out with dense matrices."""
    nw, d, n = model.n_weights, model.n_dims, model.n_basis
    mean, cov = model.mean_, model.cov_
    s_cc = cov[nw:, nw:]
    diag = np.diag(s_cc)
    jit = np.where(diag > 0, model.context_jitter * diag, model.context_jitter)
    s_cc = s_cc + np.diag(jit)
    s_wc = cov[:nw, nw:]
    mu = mean[:nw] + s_wc @ np.linalg.solve(s_cc, c - mean[nw:])
    sigma = cov[:nw, :nw] - s_wc @ np.linalg.solve(s_cc, s_wc.T)
    psi = model.promp.basis_matrix(n_steps)
    phi = np.zeros((n_steps * d, nw))  # time-major rows t * d + k
    for k in range(d):
        phi[k::d, k * n : (k + 1) * n] = psi
    var = np.einsum("ij,jk,ik->i", phi, sigma, phi) + model.noise_var
    return (phi @ mu).reshape(n_steps, d), np.sqrt(var).reshape(n_steps, d), s_cc


@SETTINGS
@given(
    seed=st.integers(0, 2**32 - 1),
    n_dims=st.integers(1, 3),
    n_context=st.integers(1, 3),
    n_basis=st.integers(2, 12),
    prior=st.booleans(),
    n_steps=st.sampled_from([2, 17, 60, 100]),
    beyond_cache=st.booleans(),
)
def test_fast_predict_equals_the_closed_form(
    seed, n_dims, n_context, n_basis, prior, n_steps, beyond_cache
):
    rng = np.random.default_rng(seed)
    model = ContextualProMP(n_dims, n_context, n_basis=n_basis, noise_var=1e-4)
    if prior:
        model.set_prior(weight_std=0.5, context_std=0.7, strength=float(rng.uniform(0.1, 3)))
    trajs, contexts = demos(rng, int(rng.integers(n_context + 2, 12)), n_dims, n_context)
    model.fit(trajs, contexts)
    c = rng.uniform(-1.5, 1.5, n_context)
    with pytest.MonkeyPatch.context() as patch:
        if beyond_cache:  # a pair cache too small for any step count: the batched fallback
            patch.setattr(promp_module, "PAIRS_CACHE_ELEMENTS", 0)
            promp_module._pairs_cache.clear()
        assert (model.promp.basis_pairs(n_steps) is None) == beyond_cache
        dist = model.predict(c, n_steps)
        mean, std, s_cc = closed_form(model, c, n_steps)
    scale = np.abs(mean).max() + 1.0
    np.testing.assert_allclose(dist.mean, mean, rtol=1e-9, atol=1e-11 * scale)
    np.testing.assert_allclose(dist.std, std, rtol=1e-7, atol=1e-10)
    mu_c, chol = model.context_factor()
    np.testing.assert_allclose(chol @ chol.T, s_cc, rtol=1e-10, atol=1e-14 * np.abs(s_cc).max())
    d = np.linalg.solve(chol, c - mu_c)
    assert np.isclose(model.novelty(c), np.sqrt(d @ d), rtol=1e-10)
    batch = model.predict(np.stack([c, c + 0.1]), n_steps)
    np.testing.assert_allclose(batch.mean[0], dist.mean, rtol=1e-12, atol=1e-13 * scale)


def via_points(draw_rng, n_dims, count):
    out = []
    for _ in range(count):
        dims = None
        if draw_rng.random() < 0.5:
            k = int(draw_rng.integers(1, n_dims + 1))
            dims = tuple(int(x) for x in draw_rng.permutation(n_dims)[:k])
        k = n_dims if dims is None else len(dims)
        value = draw_rng.normal(size=k)
        noise = draw_rng.uniform(1e-4, 1e-1, k)
        z = float(draw_rng.uniform(0, 1))
        if draw_rng.random() < 0.3:
            out.append(ViaPoint.velocity(z, value, duration=2.0, noise_var=noise, dims=dims))
        else:
            out.append(ViaPoint.position(z, value, noise_var=noise, dims=dims))
    return out


@SETTINGS
@given(
    seed=st.integers(0, 2**32 - 1),
    n_dims=st.integers(1, 4),
    n_basis=st.integers(2, 10),
    count=st.integers(0, 4),
    batch=st.booleans(),
)
def test_block_via_points_equal_the_dense_observation(seed, n_dims, n_basis, count, batch):
    rng = np.random.default_rng(seed)
    model = ProMP(n_dims, n_basis)
    d = model.n_weights
    a = rng.standard_normal((d, d + 2))
    cov = a @ a.T / d
    mean = rng.normal(size=(3, d) if batch else d)
    vps = via_points(rng, n_dims, count)
    obs = via_point_blocks(model.basis, n_dims, vps)
    h, y, noise = via_point_rows(model.basis, n_dims, vps)
    np.testing.assert_array_equal(obs.dense(), h)
    m1, cov1, ev1 = observe_blocks(mean, cov, obs, evidence=True)
    m2, cov2, ev2 = observe(mean, cov, h, y, noise, evidence=True)
    np.testing.assert_allclose(m1, m2, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(cov1(), cov2(), rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(ev1, ev2, rtol=1e-9, atol=1e-9)
    if count:
        g = model.condition(vps, weights=Gaussian(mean if not batch else mean[0], cov))
        m3, _, _ = observe(mean if not batch else mean[0], cov, h, y, noise)
        np.testing.assert_allclose(g.mean, m3, rtol=1e-9, atol=1e-10)


@SETTINGS
@given(
    n_basis=st.integers(1, 40),
    width_per_spacing=st.floats(0.01, 5.0),
    z=st.floats(0.0, 1.0),
    derivative=st.sampled_from([0, 1]),
)
def test_basis_at_equals_the_basis_matrix(n_basis, width_per_spacing, z, derivative):
    """``at`` (the via-point fast path, maximum from the nearest center) equals ``matrix``."""
    from incremp.core.basis import NormalizedGaussianBasis

    basis = NormalizedGaussianBasis(n_basis, width_per_spacing / max(n_basis - 1, 1))
    psi = basis.matrix([z])[0]
    ref = basis.derivative([z])[0] if derivative else psi
    got = basis.at(z, derivative)
    assert np.all(np.isfinite(got))
    # the derivative psi_n (a_n - sum_m psi_m a_m) cancels: rounding is relative to its terms
    terms = np.abs(psi * (z - basis.centers)).max() / basis.width**2 if derivative else 0.0
    scale = np.abs(ref).max() + terms + 1e-300
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * scale)


@SETTINGS
@given(
    seed=st.integers(0, 2**32 - 1),
    n_dims=st.integers(1, 4),
    n_basis=st.integers(2, 10),
    count=st.integers(1, 3),
    fitted=st.booleans(),
)
def test_condition_equals_the_kalman_closed_form(seed, n_dims, n_basis, count, fitted):
    """``ProMP.condition`` against ``mu + S H^T (H S H^T + N)^-1 (y - H mu)`` written densely."""
    rng = np.random.default_rng(seed)
    model = ProMP(n_dims, n_basis)
    d = model.n_weights
    if fitted:
        z = np.linspace(0, 1, 30)
        trajs = [
            np.outer(np.sin(3 * z + rng.normal()), rng.normal(size=n_dims))
            + 0.1 * rng.normal(size=(30, n_dims))
            for _ in range(d + 3)
        ]
        g = model.fit(trajs).weight_distribution()
        weights = None
    else:
        a = rng.standard_normal((d, d + 2))
        g = Gaussian(rng.normal(size=d), a @ a.T / d)
        weights = g
    vps = via_points(rng, n_dims, count)
    if count == 1 and rng.random() < 0.5:  # the shared fast path: one via point of every DoF
        vps = [ViaPoint.position(float(rng.uniform()), rng.normal(size=n_dims), noise_var=1e-3)]
    h = np.zeros((0, d))
    for vp in vps:
        psi = model.basis.at(vp.phase, vp.derivative)
        dims = range(n_dims) if vp.dims is None else vp.dims
        for k in dims:
            row = np.zeros(d)
            row[k * n_basis : (k + 1) * n_basis] = psi
            h = np.vstack([h, row])
    y = np.concatenate([vp.value for vp in vps])
    noise = np.concatenate([vp.noise_var for vp in vps])
    s = np.asarray(g.cov)
    gram = h @ s @ h.T + np.diag(noise)
    mean_ref = g.mean + s @ h.T @ np.linalg.solve(gram, y - h @ g.mean)
    cov_ref = s - s @ h.T @ np.linalg.solve(gram, h @ s)
    post = model.condition(vps, weights)
    scale = np.abs(mean_ref).max() + 1.0
    np.testing.assert_allclose(post.mean, mean_ref, rtol=1e-8, atol=1e-9 * scale)
    np.testing.assert_allclose(post.cov, cov_ref, rtol=1e-7, atol=1e-9 * np.abs(s).max())
    traj = model.trajectory(post.mean, 17)
    np.testing.assert_allclose(
        traj,
        model.basis_matrix(17) @ post.mean.reshape(n_dims, -1).T,
        rtol=1e-12,
        atol=1e-12 * scale,
    )


def fresh_copy(model):
    """A model with the same state and no kept statistics or caches (through its file state)."""
    return ContextualProMP.from_state(*model.to_state())


class Session:
    """A model and the demonstrations it holds, changed one operation at a time."""

    def __init__(self, rng, n_dims, n_context, n_basis, forgetting):
        self.rng, self.forgetting = rng, forgetting
        self.args = (n_dims, n_context)
        self.kwargs = {"n_basis": n_basis, "forgetting": forgetting}
        self.trajs, self.contexts = demos(rng, 60, n_dims, n_context)
        self.model = ContextualProMP(*self.args, **self.kwargs)
        self.next, self.learned = 0, []
        self.fit(n_context + 3)

    def take(self, k):
        out = [(self.trajs[i], self.contexts[i]) for i in range(self.next, self.next + k)]
        self.next += k
        return out

    def fit(self, k):
        pairs = self.take(k)
        self.model.fit([t for t, _ in pairs], [c for _, c in pairs])
        self.learned = pairs

    def op_fit(self):
        pair = self.take(1)[0]
        self.model.partial_fit(*pair)
        self.learned.append(pair)

    def op_fit_weights(self):
        tau, c = pair = self.take(1)[0]
        self.model.partial_fit_weights(self.model.trajectory_weights(tau), c)
        self.learned.append(pair)

    def op_undo(self):  # learn one and remove it again: exact with forgetting too
        pair = self.take(1)[0]
        self.model.partial_fit(*pair)
        self.model.remove(*pair)

    def op_remove(self):
        if len(self.learned) > self.args[1] + 2 and self.forgetting == 1.0:
            self.model.remove(*self.learned.pop(int(self.rng.integers(len(self.learned)))))

    def op_prior(self):
        strength = float(self.rng.uniform(0.1, 3))
        self.model.set_prior(weight_std=0.5, context_std=0.7, strength=strength)

    def op_no_prior(self):
        self.model.set_prior(strength=0.0)

    def op_merge(self):
        if not self.model.running.has_prior:
            pairs = self.take(2)
            other = ContextualProMP(*self.args, **self.kwargs)
            other.fit([t for t, _ in pairs], [c for _, c in pairs])
            self.model._rg.merge(other._rg)  # the accumulator changed behind the model's back
            self.model.clear_cache()
            self.learned += pairs

    def op_load(self):
        self.model = fresh_copy(self.model)

    def op_copy(self):
        self.model = self.model.copy()

    def op_reset(self):
        self.model.reset()
        self.fit(self.args[1] + 3)


def check_against_fresh(model, c, n_steps):
    """Mean and std equal a fresh model's to 1e-10, and the dense closed form."""
    if not model.is_fitted or model._rg.dof <= 0:
        return
    d = model.predict(c, n_steps)
    ref = fresh_copy(model).predict(c, n_steps)
    scale = np.abs(ref.mean).max() + 1.0
    np.testing.assert_allclose(d.mean, ref.mean, rtol=1e-10, atol=1e-10 * scale)
    np.testing.assert_allclose(d.std, ref.std, rtol=1e-10, atol=1e-10)
    mean, std, _ = closed_form(model, c, n_steps)
    np.testing.assert_allclose(d.mean, mean, rtol=1e-9, atol=1e-9 * scale)
    np.testing.assert_allclose(d.std, std, rtol=1e-7, atol=1e-9)


OPS = [
    *("fit", "fit_weights", "undo", "remove", "prior", "no_prior"),
    *("merge", "load", "copy", "reset"),
]


@SETTINGS
@given(
    seed=st.integers(0, 2**32 - 1),
    n_dims=st.integers(1, 3),
    n_context=st.integers(1, 3),
    n_basis=st.integers(2, 8),
    forgetting=st.sampled_from([1.0, 0.9]),
    n_steps=st.sampled_from([2, 17, 60]),
    ops=st.lists(st.sampled_from([*OPS, "other_steps"]), min_size=1, max_size=8),
)
def test_kept_basis_statistics_follow_every_change(
    seed, n_dims, n_context, n_basis, forgetting, n_steps, ops
):
    """The basis-space statistics partial_fit keeps current (R, V) never go stale.

    After any sequence of updates, removals, prior changes, merges of the accumulator, file
    round trips, copies, resets and predictions at another step count, the prediction (mean
    and std) equals that of a fresh model with the same state (no kept statistics) to 1e-10,
    and the dense closed form.
    """
    rng = np.random.default_rng(seed)
    session = Session(rng, n_dims, n_context, n_basis, forgetting)
    c = rng.uniform(-1, 1, n_context)
    check_against_fresh(session.model, c, n_steps)
    for op in ops:
        if op == "other_steps":
            session.model.predict(c, n_steps + 1).std  # noqa: B018
        else:
            getattr(session, f"op_{op}")()
        check_against_fresh(session.model, c, n_steps)


@SETTINGS
@given(
    seed=st.integers(0, 2**32 - 1),
    rho=st.sampled_from([0.0, 0.9, 0.99999]),
    units=st.sampled_from([1e-3, 1.0, 1e5]),
    prior=st.booleans(),
    teach_by=st.sampled_from(["update", "undo", "copy"]),
)
@example(seed=1, rho=0.99999, units=1e5, prior=True, teach_by="copy")
def test_kept_statistics_stay_exact_for_collinear_and_badly_scaled_contexts(
    seed, rho, units, prior, teach_by
):
    """The kept posterior statistics (``V - r^T A_s^-1 r`` from kept products) lose no accuracy.

    Two context coordinates correlated by ``rho`` (up to 0.99999, where ``A_s^-1`` amplifies
    rounding most) and in units ``units`` apart: after each teaching step (an update, an update
    undone, or an update of a copy, as the teaching session makes it) the prediction with the kept
    statistics equals a fresh model's (no kept statistics: the Cholesky path) to 1e-10.
    """
    rng = np.random.default_rng(seed)
    trajs, contexts = demos(rng, 30, 2, 2)
    contexts[:, 1] = units * (rho * contexts[:, 0] + np.sqrt(1 - rho**2) * contexts[:, 1])
    model = ContextualProMP(2, 2, n_basis=6)
    if prior:
        model.set_prior(weight_std=0.5, context_std=[1.0, units], strength=0.5)
    model.fit(trajs[:10], contexts[:10])
    c = contexts[0] + np.array([0.1, 0.1 * units])
    model.predict(c, 40).std  # noqa: B018 - the kept statistics are made here
    for tau, ctx in zip(trajs[10:], contexts[10:], strict=True):
        if teach_by == "copy":
            model = model.copy()
        model.partial_fit(tau, ctx)
        if teach_by == "undo":
            model.remove(tau, ctx)
            model.partial_fit(tau, ctx)
        assert model._kept_now(40) is not None  # the kept path is what is tested
        check_against_fresh(model, c, 40)
