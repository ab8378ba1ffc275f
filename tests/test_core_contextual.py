"""ContextualProMP: online joint (eqs. 18-20), conditioning (eqs. 11-17), prior, bad input."""

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from incremp.core.contextual import ContextualProMP
from incremp.core.promp import ViaPoint
from incremp.errors import NonFiniteError, NotFittedError, ShapeError

SETTINGS = settings(max_examples=25, deadline=None)


def demos(seed, n, n_dims=2, n_context=2, n_steps=40):
    """Context-dependent trajectories of varying length, plus their contexts."""
    rng = np.random.default_rng(seed)
    trajs, contexts = [], []
    for _ in range(n):
        c = rng.uniform(-1, 1, n_context)
        steps = n_steps + int(rng.integers(0, 20))
        z = np.linspace(0, 1, steps)[:, None]
        amp = 1 + np.arange(n_dims)[None, :]
        tau = c[0] * np.sin(np.pi * z * amp) + c[-1] * z + 0.05 * rng.normal(size=(steps, n_dims))
        trajs.append(tau)
        contexts.append(c)
    return trajs, np.array(contexts)


def stacked(model, trajs, contexts):
    return np.array(
        [np.concatenate([model.promp.weights(t), c]) for t, c in zip(trajs, contexts, strict=True)]
    )


def block_basis(model, n_steps):
    psi = model.promp.basis_matrix(n_steps)
    d, n = model.n_dims, model.n_basis
    out = np.zeros((n_steps * d, d * n))
    for t in range(n_steps):
        for k in range(d):
            out[t * d + k, k * n : (k + 1) * n] = psi[t]
    return out


def snapshot(model):
    header, arrays = model.to_state()
    return header, {k: v.copy() for k, v in arrays.items()}


def assert_unchanged(model, snap):
    header, arrays = model.to_state()
    assert header == snap[0]
    for k, v in arrays.items():
        np.testing.assert_array_equal(v, snap[1][k])


# ------------------------------------------------------------------ learning
@SETTINGS
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(2, 12),
    order_seed=st.integers(0, 999),
    n_dims=st.integers(1, 3),
    n_context=st.integers(1, 3),
)
def test_online_joint_equals_np_cov_in_any_order(seed, n, order_seed, n_dims, n_context):
    model = ContextualProMP(n_dims, n_context, n_basis=6)
    trajs, contexts = demos(seed, n, n_dims, n_context)
    for i in np.random.default_rng(order_seed).permutation(n):
        model.partial_fit(trajs[i], contexts[i])
    x = stacked(model, trajs, contexts)
    assert model.n_samples_ == n
    ref = np.cov(x.T, ddof=1)
    np.testing.assert_allclose(model.mean_, x.mean(axis=0), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(model.cov_, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 10), data=st.data())
def test_remove_inverts_partial_fit(seed, n, data):
    model = ContextualProMP(2, 2, n_basis=5)
    trajs, contexts = demos(seed, n + 1)
    model.fit(trajs[:n], contexts[:n])
    mean, cov = model.mean_, model.cov_
    pred = model.predict(contexts[0], 30).mean.copy()
    model.partial_fit(trajs[n], contexts[n])
    assert not np.allclose(model.predict(contexts[0], 30).mean, pred)
    model.remove(trajs[n], contexts[n])
    assert model.n_samples_ == n
    np.testing.assert_allclose(model.mean_, mean, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(model.cov_, cov, rtol=1e-9, atol=1e-9 * np.abs(cov).max())
    np.testing.assert_allclose(model.predict(contexts[0], 30).mean, pred, atol=1e-8)
    # any earlier demonstration too
    i = data.draw(st.integers(0, n - 1))
    model.remove(trajs[i], contexts[i])
    rest = [j for j in range(n) if j != i]
    x = stacked(model, [trajs[j] for j in rest], contexts[rest])
    np.testing.assert_allclose(model.cov_, np.cov(x.T), rtol=1e-8, atol=1e-8 * np.abs(cov).max())


def test_partial_fit_weights_and_fit_equal_partial_fit():
    trajs, contexts = demos(0, 6)
    a = ContextualProMP(2, 2, n_basis=7)
    for t, c in zip(trajs, contexts, strict=True):
        a.partial_fit(t, c)
    b = ContextualProMP(2, 2, n_basis=7)
    for t, c in zip(trajs, contexts, strict=True):
        b.partial_fit_weights(b.promp.weights(t), c)
    c_ = ContextualProMP(2, 2, n_basis=7).fit(trajs[:2], contexts[:2]).fit(trajs, contexts)
    for m in (b, c_):
        np.testing.assert_array_equal(m.mean_, a.mean_)
        np.testing.assert_array_equal(m.cov_, a.cov_)
    a.remove_weights(a.promp.weights(trajs[-1]), contexts[-1])
    assert a.n_samples_ == 5


def test_fit_keeps_the_prior_and_reset():
    trajs, contexts = demos(1, 4)
    model = ContextualProMP.with_prior(2, 2, n_basis=5, strength=2.0).fit(trajs, contexts)
    assert model.prior_strength == 2.0 and model.n_samples_ == 4
    model.reset()
    assert model.n_samples_ == 0 and model.is_fitted  # the prior stays


# ------------------------------------------------------------------ conditioning
@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(4, 15), jitter=st.sampled_from([0.0, 1e-4]))
def test_predict_equals_closed_form_schur_complement(seed, n, jitter):
    model = ContextualProMP(2, 2, n_basis=5, noise_var=1e-3, context_jitter=jitter)
    trajs, contexts = demos(seed, n)
    model.fit(trajs, contexts)
    nw = model.n_weights
    mean, cov = model.mean_, model.cov_
    s_cc = cov[nw:, nw:] + jitter * np.diag(np.diag(cov[nw:, nw:]))  # per-coordinate jitter
    s_wc = cov[:nw, nw:]
    c = np.random.default_rng(seed).uniform(-1.5, 1.5, 2)
    mu = mean[:nw] + s_wc @ np.linalg.solve(s_cc, c - mean[nw:])
    sigma = cov[:nw, :nw] - s_wc @ np.linalg.solve(s_cc, s_wc.T)
    gw = model.predict_weights(c)
    scale = np.abs(cov[:nw, :nw]).max()
    np.testing.assert_allclose(gw.mean, mu, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(gw.cov, sigma, rtol=1e-7, atol=1e-9 * scale)
    phi = block_basis(model, 30)
    dist = model.predict(c, 30)
    np.testing.assert_allclose(dist.mean.ravel(), phi @ mu, rtol=1e-8, atol=1e-10)
    cov_tau = phi @ sigma @ phi.T + 1e-3 * np.eye(60)
    np.testing.assert_allclose(dist.std.ravel(), np.sqrt(np.diag(cov_tau)), rtol=1e-6)
    np.testing.assert_allclose(dist.cov(), cov_tau, rtol=1e-7, atol=1e-9 * scale)


def test_predict_weights_matches_gmr():
    gmr = pytest.importorskip("gmr")
    model = ContextualProMP(3, 2, n_basis=8, context_jitter=0.0)
    trajs, contexts = demos(2, 30, n_dims=3)
    model.fit(trajs, contexts)
    c = np.array([0.2, -0.4])
    ref = gmr.MVN(mean=model.mean_, covariance=model.cov_).condition(
        np.arange(model.n_weights, model.dim), c
    )
    g = model.predict_weights(c)
    np.testing.assert_allclose(g.mean, ref.mean, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(g.cov, ref.covariance, rtol=1e-6, atol=1e-10)


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 8))
@example(seed=43877, n=2)  # found by hypothesis: the tolerance's reason
def test_returned_covariances_are_symmetric_psd(seed, n):
    # 7 DoF x 10 bases + 2 contexts from n <= 8 demonstrations: a rank-deficient joint
    model = ContextualProMP(7, 2, n_basis=10, noise_var=0.0)
    trajs, contexts = demos(seed, n, n_dims=7)
    model.fit(trajs, contexts)
    c = contexts[0] + 0.3
    g = model.predict_weights(c)
    for cov in (g.cov, model.predict(c, 20).cov()):
        np.testing.assert_array_equal(cov, cov.T)
        vals = np.linalg.eigvalsh(cov)
        # a Schur complement rounds relative to the joint covariance it is taken from (seed
        # 43877: -1.2e-15 under a largest eigenvalue of 1.1e-3, from a joint one of 23)
        scale = max(vals[-1], float(np.linalg.eigvalsh(model.cov_)[-1]), 1e-300)
        assert vals[0] >= -1e-12 * scale
    assert np.all(np.isfinite(model.predict(c, 20).std))


def test_batch_predict_equals_single_predicts():
    model = ContextualProMP(3, 2, n_basis=6).fit(*demos(3, 10, n_dims=3))
    cs = np.random.default_rng(0).uniform(-1, 1, (5, 2))
    batch = model.predict(cs, 25)
    assert batch.mean.shape == (5, 25, 3) and batch.std.shape == (5, 25, 3)
    assert batch.batch_size == 5
    for i in range(5):
        single = model.predict(cs[i], 25)
        np.testing.assert_allclose(batch.mean[i], single.mean, rtol=1e-12, atol=1e-13)
        np.testing.assert_array_equal(batch.std[i], single.std)
        np.testing.assert_allclose(batch.weight_mean[i], single.weight_mean, atol=1e-13)
    out = np.empty((5, 25, 3))
    d = model.predict(cs, 25, out=out)
    assert d.mean is out
    np.testing.assert_allclose(out, batch.mean, rtol=1e-12, atol=1e-13)
    with pytest.raises(ShapeError, match="out"):
        model.predict(cs, 25, out=np.empty((5, 24, 3)))


def test_prediction_mean_is_consistent_with_its_weights():
    model = ContextualProMP(2, 1, n_basis=6).fit(*demos(4, 8, n_context=1))
    d = model.predict([0.3], 33)
    np.testing.assert_allclose(d.mean, model.promp.trajectory(d.weight_mean, 33), atol=1e-12)
    assert isinstance(model.predict(0.3, 33).mean, np.ndarray)  # scalar for one context entry


def test_learned_context_dependence_generalizes():
    # trajectories linear in the context are predicted exactly between the taught contexts
    model = ContextualProMP(2, 1, n_basis=8, context_jitter=1e-8)
    z = np.linspace(0, 1, 50)[:, None]
    shape_a, shape_b = np.sin(np.pi * z) * [1, 2], z * [1, -1]
    for c in (-1.0, 0.0, 1.0, 2.0):
        model.partial_fit(shape_a + c * shape_b, [c])
    expected = model.promp.trajectory(model.promp.weights(shape_a + 0.5 * shape_b), 50)
    np.testing.assert_allclose(model.predict([0.5], 50).mean, expected, atol=1e-6)


def test_cache_is_invalidated_by_every_update():
    trajs, contexts = demos(5, 6)
    model = ContextualProMP(2, 2, n_basis=5).fit(trajs[:5], contexts[:5])
    model.predict(contexts[0], 40)
    model.partial_fit(trajs[5], contexts[5])
    fresh = ContextualProMP(2, 2, n_basis=5).fit(trajs, contexts)
    # the updated model predicts from basis-space statistics it kept current (rank-1, as the
    # scatter): equal to a fresh model's up to rounding
    np.testing.assert_allclose(
        model.predict(contexts[0], 40).mean,
        fresh.predict(contexts[0], 40).mean,
        rtol=1e-10,
        atol=1e-12,
    )
    np.testing.assert_allclose(
        model.predict(contexts[0], 40).std,
        fresh.predict(contexts[0], 40).std,
        rtol=1e-10,
        atol=1e-12,
    )
    old = model.predict(contexts[1], 40)
    old_mean, old_std = old.mean.copy(), old.std.copy()
    model.set_prior(strength=5.0)
    np.testing.assert_array_equal(old.mean, old_mean)  # a returned distribution never changes
    np.testing.assert_array_equal(old.std, old_std)
    assert not np.allclose(model.predict(contexts[1], 40).mean, old_mean)


def test_velocity_via_points_in_predict():
    model = ContextualProMP(2, 1, n_basis=10).fit(*demos(6, 10, n_context=1))
    vps = [
        ViaPoint.position(1.0, [0.5, 0.5], noise_var=1e-10),
        ViaPoint.velocity(0.0, [0.0, 0.0], duration=3.0, noise_var=1e-10),
    ]
    d = model.predict([0.2], 101, via_points=vps)
    np.testing.assert_allclose(d.mean[-1], [0.5, 0.5], atol=1e-6)
    vel = model.promp.velocity(d.weight_mean, 101, duration=3.0)
    np.testing.assert_allclose(vel[0], [0.0, 0.0], atol=1e-5)
    batch = model.predict([[0.2], [0.4]], 101, via_points=vps)
    np.testing.assert_allclose(batch.mean[0], d.mean, atol=1e-10)


# ------------------------------------------------------------------ prior
def test_prior_without_data_predicts_the_prior_trajectory_for_every_context():
    model0 = ContextualProMP(2, 2, n_basis=8)
    w = np.random.default_rng(7).normal(size=16)
    prior_tau = model0.promp.trajectory(w, 60)
    model = ContextualProMP.with_prior(
        2,
        2,
        n_basis=8,
        trajectory=prior_tau,
        weight_std=[0.1, 0.2],
        context_mean=[1.0, -1.0],
        context_std=0.5,
        strength=1.0,
    )
    for c in ([0.0, 0.0], [10.0, -3.0]):
        np.testing.assert_allclose(model.predict(c, 60).mean, prior_tau, atol=1e-8)
    np.testing.assert_allclose(model.mean_[16:], [1.0, -1.0])
    np.testing.assert_allclose(np.diag(model.cov_), [0.01] * 8 + [0.04] * 8 + [0.25] * 2)
    std = model.predict([0.0, 0.0], 60).std
    psi = model.promp.basis_matrix(60)
    expected = np.sqrt(model.noise_var + np.sum(psi**2, axis=1)[:, None] * np.array([0.01, 0.04]))
    np.testing.assert_allclose(std, expected, rtol=1e-10)
    assert model.novelty([1.0, -1.0]) == pytest.approx(0.0, abs=1e-12)
    assert model.novelty([2.0, -1.0]) == pytest.approx(2.0, rel=1e-3)


def test_zero_prior_default_and_one_demonstration():
    model = ContextualProMP.with_prior(2, 1, n_basis=5)
    np.testing.assert_array_equal(model.predict([3.0], 10).mean, np.zeros((10, 2)))
    tau, c = demos(8, 1, n_context=1)
    model.partial_fit(tau[0], c[0])  # well defined after one demonstration
    # one pseudo-observation at (0, 0) and one demonstration: the joint mean is halfway
    np.testing.assert_allclose(model.context_mean_, c[0] / 2)
    d = model.predict(c[0] / 2, 50)
    assert np.all(np.isfinite(d.mean)) and np.all(np.isfinite(d.std))
    half = model.promp.trajectory(model.promp.weights(tau[0]), 50) / 2
    np.testing.assert_allclose(d.mean, half, atol=1e-12)
    # ... and the demonstration's own context leans towards the demonstration
    towards = model.predict(c[0], 50).mean
    assert np.linalg.norm(towards - 2 * half) < np.linalg.norm(d.mean - 2 * half)


def test_one_demonstration_without_prior_is_repeated_for_every_context():
    tau, c = demos(9, 1)
    model = ContextualProMP(2, 2, n_basis=6, noise_var=1e-4).partial_fit(tau[0], c[0])
    expected = model.promp.trajectory(model.promp.weights(tau[0]), 30)
    for ctx in (c[0], [5.0, 5.0]):
        np.testing.assert_allclose(model.predict(ctx, 30).mean, expected, atol=1e-12)
    np.testing.assert_allclose(model.predict(c[0], 30).std, 1e-2)


def test_prior_strength_to_zero_recovers_the_paper():
    trajs, contexts = demos(10, 6)
    plain = ContextualProMP(2, 2, n_basis=5).fit(trajs, contexts)
    weak = ContextualProMP.with_prior(2, 2, n_basis=5, strength=1e-12).fit(trajs, contexts)
    np.testing.assert_allclose(weak.cov_, plain.cov_, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(
        weak.predict(contexts[0]).mean, plain.predict(contexts[0]).mean, atol=1e-6
    )


def test_set_prior_validation():
    model = ContextualProMP(2, 2, n_basis=5)
    with pytest.raises(ShapeError, match="weight_std"):
        model.set_prior(weight_std=[1.0, 2.0, 3.0])
    with pytest.raises(ShapeError, match="context_mean"):
        model.set_prior(context_mean=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="context_std"):
        model.set_prior(context_std=0.0)
    with pytest.raises(ShapeError):
        model.set_prior(trajectory=np.zeros((10, 3)))
    with pytest.raises(NonFiniteError):
        model.set_prior(weight_std=np.nan)
    assert not model.is_fitted


# ------------------------------------------------------------------ forgetting, novelty, copy
def test_forgetting_tracks_a_drifting_task():
    model = ContextualProMP(1, 1, n_basis=4, forgetting=0.5)
    z = np.linspace(0, 1, 20)[:, None]
    for k in range(30):
        model.partial_fit(z * 0 + (0.0 if k < 20 else 1.0), [0.0 if k % 2 else 1.0])
    assert model.n_samples_ == pytest.approx(2.0, rel=1e-6)  # 1 / (1 - lambda)
    np.testing.assert_allclose(model.predict([0.5], 20).mean, 1.0, atol=1e-3)


def test_novelty_is_the_mahalanobis_distance_under_p_c():
    model = ContextualProMP(2, 2, n_basis=5).fit(*demos(11, 20))
    nw = model.n_weights
    mu, s = model.mean_[nw:], model.cov_[nw:, nw:]
    s = s + 1e-4 * np.diag(np.diag(s))  # the per-coordinate jitter
    cs = np.array([[0.0, 0.0], [3.0, -3.0], mu])
    ref = np.sqrt(np.einsum("bi,ij,bj->b", cs - mu, np.linalg.inv(s), cs - mu))
    np.testing.assert_allclose(model.novelty(cs), ref, rtol=1e-9, atol=1e-12)
    assert isinstance(model.novelty(cs[0]), float)
    assert model.novelty([3.0, -3.0]) > 3 * model.novelty([0.1, 0.1])


def test_copy_is_independent():
    trajs, contexts = demos(12, 5)
    model = ContextualProMP(2, 2, n_basis=5).fit(trajs[:4], contexts[:4])
    cp = model.copy()
    cp.partial_fit(trajs[4], contexts[4])
    assert model.n_samples_ == 4 and cp.n_samples_ == 5
    assert cp.promp.width == model.promp.width and cp.context_jitter == model.context_jitter


# ------------------------------------------------------------------ bad input
def test_predicting_with_no_data_and_no_prior_raises_not_fitted():
    model = ContextualProMP(2, 2)
    for call in (
        lambda: model.predict([0.0, 0.0]),
        lambda: model.predict_weights([0.0, 0.0]),
        lambda: model.novelty([0.0, 0.0]),
        lambda: model.mean_,
        lambda: model.cov_,
    ):
        with pytest.raises(NotFittedError, match="partial_fit"):
            call()


def test_bad_inputs_raise_and_leave_the_model_unchanged():
    trajs, contexts = demos(13, 4)
    model = ContextualProMP(2, 2, n_basis=5).fit(trajs, contexts)
    snap = snapshot(model)
    good_tau, good_c = trajs[0], contexts[0]
    nan_tau = good_tau.copy()
    nan_tau[3, 1] = np.nan
    cases = [
        (lambda: model.partial_fit(np.zeros((10, 3)), good_c), ShapeError, r"\(n_steps >= 2, 2\)"),
        (lambda: model.partial_fit(np.zeros(10), good_c), ShapeError, "trajectory"),
        (lambda: model.partial_fit(np.zeros((5, 10, 2)), good_c), ShapeError, "trajectory"),
        (lambda: model.partial_fit(nan_tau, good_c), NonFiniteError, r"trajectory.*\(3, 1\)"),
        (lambda: model.partial_fit(good_tau, [1.0]), ShapeError, r"context.*\(2,\).*\(1,\)"),
        (lambda: model.partial_fit(good_tau, [1.0, np.inf]), NonFiniteError, "context"),
        (lambda: model.partial_fit_weights(np.zeros(9), good_c), ShapeError, r"\(10,\)"),
        (lambda: model.fit(trajs, contexts[:3]), ShapeError, "contexts"),
        (lambda: model.fit(trajs[:3] + [nan_tau], contexts), NonFiniteError, "trajectory"),
        (lambda: model.remove(good_tau, [0.0, 0.0, 0.0]), ShapeError, "context"),
        (lambda: model.predict([1.0, 2.0, 3.0]), ShapeError, r"\(2,\) or \(B, 2\)"),
        (lambda: model.predict([[1.0, 2.0, 3.0]]), ShapeError, "context"),
        (lambda: model.predict([np.nan, 0.0]), NonFiniteError, "context"),
        (lambda: model.predict(good_c, n_steps=1), ShapeError, "n_steps"),
        (lambda: model.novelty([0.0]), ShapeError, "context"),
    ]
    for call, err, match in cases:
        with pytest.raises(err, match=match):
            call()
        assert_unchanged(model, snap)
    with pytest.raises(ValueError):
        ContextualProMP(2, 0)
    with pytest.raises(ValueError, match="context_jitter"):
        ContextualProMP(2, 1, context_jitter=-1.0)


def test_remove_errors_leave_the_model_unchanged():
    model = ContextualProMP(1, 1, n_basis=3)
    tau = np.linspace(0, 1, 10)[:, None]
    with pytest.raises(ValueError, match="count"):
        model.remove(tau, [0.0])
    model.partial_fit(tau, [0.0]).partial_fit(2 * tau, [1.0])
    snap = snapshot(model)
    with pytest.raises(ValueError, match="not one of the 2 samples"):
        model.remove(100 * tau, [-50.0])
    assert_unchanged(model, snap)


def test_callers_arrays_are_not_modified_and_outputs_do_not_alias_state():
    trajs, contexts = demos(14, 5)
    copies = [t.copy() for t in trajs], contexts.copy()
    model = ContextualProMP(2, 2, n_basis=5).fit(trajs, contexts)
    model.remove(trajs[0], contexts[0])
    model.predict(contexts, 20)
    model.novelty(contexts)
    for t, t0 in zip(trajs, copies[0], strict=True):
        np.testing.assert_array_equal(t, t0)
    np.testing.assert_array_equal(contexts, copies[1])
    m = model.mean_
    m[:] = 0
    assert np.any(model.mean_ != 0)
    d = model.predict(contexts[1], 20)
    with pytest.raises(ValueError):
        d.mean[0, 0] = 1.0
    with pytest.raises(ValueError):
        d.std[0, 0] = 1.0


def test_a_prediction_does_not_follow_later_changes_of_the_callers_context():
    model = ContextualProMP(2, 2, n_basis=5).fit(*demos(15, 6))
    for c in (np.array([0.3, -0.2]), np.array([[0.3, -0.2], [0.1, 0.4]])):
        d = model.predict(c, 20)  # the weight mean is computed lazily, after c changed
        c[...] = 100.0
        np.testing.assert_allclose(model.promp.trajectory(d.weight_mean, 20), d.mean, atol=1e-10)


def test_singular_context_covariance_without_jitter_is_a_clear_error():
    from incremp.core.contextual import SingularContextError

    model = ContextualProMP(1, 2, n_basis=3, context_jitter=0.0)
    tau = np.linspace(0, 1, 10)[:, None]
    model.partial_fit(tau, [0.0, 0.0]).partial_fit(2 * tau, [1.0, 1.0])  # rank-1 Sigma_cc
    with pytest.raises(SingularContextError, match="context_jitter"):
        model.predict([0.5, 0.5])
    with pytest.raises(NotFittedError):
        model.novelty([0.5, 0.5])
    jittered = ContextualProMP(1, 2, n_basis=3).fit([tau, 2 * tau], [[0.0, 0.0], [1.0, 1.0]])
    expected = jittered.promp.trajectory(jittered.promp.weights(1.5 * tau), 10)
    np.testing.assert_allclose(jittered.predict([0.5, 0.5], 10).mean, expected, atol=1e-9)


def test_out_for_a_single_context_and_large_context_offsets():
    trajs, contexts = demos(15, 8)
    model = ContextualProMP(2, 2, n_basis=5).fit(trajs, contexts)
    shifted = ContextualProMP(2, 2, n_basis=5).fit(trajs, contexts + 1e6)
    c = contexts[2] + 0.1
    out = np.empty((30, 2))
    assert model.predict(c, 30, out=out).mean is out
    np.testing.assert_allclose(out, model.predict(c, 30).mean, rtol=1e-13, atol=1e-14)
    # the prediction depends on c - mu_c only: a context far from the origin loses no accuracy
    np.testing.assert_allclose(shifted.predict(c + 1e6, 30).mean, out, rtol=0, atol=1e-6)
    with pytest.raises(ShapeError, match="out"):
        model.predict(c, 30, out=np.empty((30, 2), dtype=np.float32))
