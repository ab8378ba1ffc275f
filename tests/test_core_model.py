"""Properties every ContextualModel has, run over both implementations (issues 12, 15, 16)."""

import json
import os
import subprocess
import sys
import textwrap
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from incremp.core.contextual import NOVELTY_WARN, ContextualProMP, SingularContextError
from incremp.core.mixture import ContextualMixture
from incremp.core.model import ContextualModel, check_model
from incremp.core.promp import ViaPoint
from incremp.errors import ExtrapolationWarning, NonFiniteError

Z = np.linspace(0, 1, 60)


def demo(c):
    """Two DoFs, linear in the context (one mode)."""
    return np.column_stack([c[0] * np.sin(np.pi * Z) + c[1] * Z, 0.3 * c[1] * Z**2 - c[0] * Z])


def taught(kind, n=12, seed=0, *, prior=True):
    rng = np.random.default_rng(seed)
    cs = rng.uniform(-1, 1, (n, 2))
    trajs = [demo(c) + 0.01 * rng.normal(size=(Z.size, 2)) for c in cs]
    cls = ContextualProMP if kind == "promp" else ContextualMixture
    kwargs = {"n_basis": 8}
    if kind == "mixture":
        kwargs["mode_distance"] = 0.5
    if prior:
        model = cls.with_prior(2, 2, weight_std=2.0, strength=0.1, **kwargs)
    else:
        model = cls(2, 2, **kwargs)
    return model.fit(trajs, cs), trajs, cs


KINDS = ["promp", "mixture"]


@pytest.mark.parametrize("kind", KINDS)
def test_both_models_pass_check_model(kind):
    model, _, cs = taught(kind)
    assert isinstance(model, ContextualModel)
    check_model(model, cs[0] + 0.05)
    check_model(taught(kind, n=0)[0], np.zeros(2))  # the prior alone


def test_trajectory_prior_is_the_weight_marginal_of_the_taught_demonstrations():
    """p(tau) (eqs. 7-9) without a prior: mean Phi mean(w_i), cov Phi cov(w_i) Phi^T + sigma^2."""
    model, trajs, _ = taught("promp", prior=False)
    w = np.array([model.promp.weights(t) for t in trajs])
    dist = model.trajectory_prior(Z.size)
    np.testing.assert_allclose(
        dist.mean, model.promp.trajectory(w.mean(axis=0), Z.size), rtol=1e-9, atol=1e-12
    )
    var = np.array([np.var([model.promp.trajectory(wi, Z.size) for wi in w], axis=0, ddof=1)])
    np.testing.assert_allclose(dist.std**2, var[0] + model.noise_var, rtol=1e-7, atol=1e-12)


def test_a_mixtures_trajectory_prior_has_one_part_per_component():
    tau = np.column_stack([Z, Z])
    mix = ContextualMixture(2, 2, n_basis=8, mode_distance=0.2).fit(  # not affine in c
        [tau, tau + 0.01, tau + 0.02, -tau, -tau],
        [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [0.5, 0.5], [1.5, 1.5]],
    )
    assert mix.n_components_ == 2
    dist = mix.trajectory_prior(Z.size)
    np.testing.assert_allclose(dist.posteriors, mix.priors_)
    big = int(np.argmax(mix.priors_))
    single = mix.component(big).trajectory_prior(Z.size)
    np.testing.assert_allclose(dist.mean, single.mean)
    np.testing.assert_allclose(dist.mean, tau + 0.01, atol=0.02)  # the three-demo mode
    fresh = ContextualMixture.with_prior(2, 2, n_basis=8, weight_std=1.0)
    assert fresh.trajectory_prior(Z.size).n_components == 1  # the prior alone


@pytest.mark.parametrize("kind", KINDS)
def test_via_points_are_met_by_both(kind):
    model, _, cs = taught(kind)
    c = cs[1]
    target = np.array([0.7, -0.4])
    vp = ViaPoint.position(0.5, target, noise_var=1e-8)
    dist = model.predict(c, 61, via_points=[vp])
    np.testing.assert_allclose(dist.mean[30], target, atol=1e-4)
    free = model.predict(c, 61)
    assert np.abs(free.mean[30] - target).max() > 1e-2  # the via point moved the prediction


@pytest.mark.parametrize("kind", KINDS)
def test_copy_save_load_and_remove_are_exact_for_both(kind, tmp_path):
    model, trajs, cs = taught(kind)
    loaded = type(model).load(model.save(tmp_path / "m.npz"))
    c = np.array([0.2, -0.3])
    np.testing.assert_array_equal(loaded.predict(c, 40).mean, model.predict(c, 40).mean)
    before = model.predict(c, 40).mean
    other = model.copy().partial_fit(trajs[0] * 1.5, cs[0] * 0.5)
    np.testing.assert_array_equal(model.predict(c, 40).mean, before)
    other.remove(trajs[0] * 1.5, cs[0] * 0.5)
    np.testing.assert_allclose(other.predict(c, 40).mean, before, atol=1e-9)


@pytest.mark.parametrize("kind", KINDS)
def test_both_refuse_a_demonstration_they_do_not_hold(kind):
    model, trajs, cs = taught(kind)
    header, arrays = model.to_state()
    for tau, c in ((trajs[0] + 0.01, cs[0]), (trajs[0], cs[0] + 1e-6), (trajs[1] * 2, cs[2])):
        with pytest.raises(ValueError, match="not"):
            model.remove(tau, c)
    h2, a2 = model.to_state()
    assert json.dumps(h2, sort_keys=True) == json.dumps(header, sort_keys=True)
    for k, v in arrays.items():
        np.testing.assert_array_equal(a2[k], v)


@pytest.mark.parametrize("kind", KINDS)
def test_both_refuse_inputs_that_would_overflow(kind):
    model, trajs, cs = taught(kind)
    header, arrays = model.to_state()
    with pytest.raises(NonFiniteError, match="bound"):
        model.partial_fit_weights(np.full(model.n_weights, 1e160), cs[0])
    with pytest.raises(NonFiniteError, match="bound"):
        model.partial_fit(trajs[0] * 1e150, cs[0])
    for c in ([1.7e308, 1.7e308], [1e101, 0.0]):
        with pytest.raises(NonFiniteError, match="bound"):
            model.predict(c)
    with pytest.raises(NonFiniteError, match="bound"):
        model.predict(np.array([[0.0, 0.0], [1e200, 0.0]]))
    _, a2 = model.to_state()
    for k, v in arrays.items():
        np.testing.assert_array_equal(a2[k], v)
    with pytest.warns(ExtrapolationWarning):  # inside the bound: finite, and far
        assert np.all(np.isfinite(model.predict([1e99, -1e99]).mean))


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    log_factor=st.floats(-6, 6),
    coord=st.integers(0, 1),
    kind=st.sampled_from(KINDS),
)
def test_predictions_do_not_depend_on_the_units_of_a_context(seed, log_factor, coord, kind):
    # issue 16: with one context in millimetres and one in radians, the jitter relative to the
    # mean variance erased the radian context's effect; per coordinate it is scale-free
    factor = 10.0**log_factor
    model, trajs, cs = taught(kind, seed=seed, prior=False)
    scaled_cs = cs.copy()
    scaled_cs[:, coord] *= factor
    scaled = type(model)(
        2, 2, n_basis=8, **({"mode_distance": 0.5} if kind == "mixture" else {})
    ).fit(trajs, scaled_cs)
    query = np.random.default_rng(seed).uniform(-1.5, 1.5, 2)
    q2 = query.copy()
    q2[coord] *= factor
    a, b = model.predict(query, 30), scaled.predict(q2, 30)
    scale = max(1.0, float(np.abs(a.mean).max()))
    np.testing.assert_allclose(b.mean, a.mean, rtol=0, atol=1e-8 * scale)
    np.testing.assert_allclose(b.std, a.std, rtol=1e-7, atol=1e-10)
    assert model.novelty(query) == pytest.approx(scaled.novelty(q2), rel=1e-7)


def test_mixed_units_keep_both_contexts_effects():
    rng = np.random.default_rng(3)
    cs = np.column_stack([rng.uniform(-150, 150, 20), rng.uniform(-0.05, 0.05, 20)])  # mm, rad
    trajs = [demo([c[0] / 150, c[1] / 0.05]) for c in cs]
    model = ContextualProMP(2, 2, n_basis=8).fit(trajs, cs)
    low, high = model.predict([0.0, -0.05], 60).mean, model.predict([0.0, 0.05], 60).mean
    p = model.promp
    expected = p.trajectory(p.weights(demo([0, 1])) - p.weights(demo([0, -1])), 60)
    np.testing.assert_allclose(high - low, expected, atol=1e-3)  # the radian context's effect


def test_near_singular_contexts_without_a_prior_raise_with_the_fix():
    # issue 15: contexts 1e-9 apart predicted 1.6e6 at a context 0.1 away, silently
    tau = np.column_stack([Z, Z**2])
    model = ContextualProMP(2, 1, n_basis=6)
    model.partial_fit(tau, [1.0]).partial_fit(tau + 1.0, [1.0 + 1e-9])
    with pytest.raises(SingularContextError, match="prior"):
        model.predict([1.1])
    model.set_prior(np.zeros_like(tau), weight_std=1.0, context_mean=1.0, context_std=0.5)
    assert np.abs(model.predict([1.1], 60).mean).max() < 10.0
    # a coordinate that never varied is harmless (no regression on it)
    same = ContextualProMP(2, 1, n_basis=6).partial_fit(tau, [1.0]).partial_fit(tau + 1, [1.0])
    expected = same.promp.trajectory(same.promp.weights(tau + 0.5), 60)
    np.testing.assert_allclose(same.predict([5.0], 60).mean, expected, atol=1e-9)


@pytest.mark.parametrize("scale", [1.0, 1e-9, 1e6])
def test_a_context_far_beyond_the_taught_ones_warns_scale_free(scale):
    # issue 15: contexts 1e-9 apart around 0 (not numerically singular: nothing to refuse) and
    # a query 0.1 away is an extrapolation by 8e7 standard deviations (predicted mean 1e7)
    tau = np.column_stack([Z, Z**2])
    model = ContextualProMP(2, 1, n_basis=6)
    for k in range(4):
        model.partial_fit(tau + k, [k * 1e-9 * scale])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a query like the taught ones stays silent
        model.predict([1.5e-9 * scale])
        model.predict([[0.0], [3e-9 * scale]])
    far = [1e-1 * scale]
    assert model.novelty(far) > NOVELTY_WARN
    with pytest.warns(ExtrapolationWarning, match=r"7\.7\de\+07 standard deviations.*prior"):
        model.predict(far)
    with pytest.warns(ExtrapolationWarning):
        model.predict([[0.0], far])  # a batch
    with pytest.warns(ExtrapolationWarning):
        model.predict(far, via_points=[ViaPoint.position(0.5, [0.0, 0.0])])
    model.set_prior(np.zeros_like(tau), weight_std=1.0, context_mean=0.0, context_std=0.5 * scale)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a prior in the context's units: 0.2 sigma, no warning
        model.predict(far)


def test_mixture_without_jitter_or_prior_is_a_clear_error():
    mix = ContextualMixture(2, 2, n_basis=5, context_jitter=0.0)
    with pytest.raises(SingularContextError, match="context_jitter=0"):
        mix.partial_fit(demo([0.1, 0.2]), [0.1, 0.2])
    assert mix.n_samples_ == 0
    with_prior = ContextualMixture.with_prior(2, 2, n_basis=5, context_jitter=0.0, strength=0.1)
    with_prior.fit(
        [demo(c) for c in ([0.1, 0.2], [0.5, -0.5], [-0.3, 0.9])],
        [[0.1, 0.2], [0.5, -0.5], [-0.3, 0.9]],
    )
    assert np.all(np.isfinite(with_prior.predict([0.0, 0.0]).mean))


def model_bytes(obj, seen=None) -> int:
    """Bytes of every numpy array reachable from ``obj`` (each buffer once)."""
    seen = set() if seen is None else seen
    if id(obj) in seen or obj is None or isinstance(obj, type):
        return 0
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        base = obj
        while isinstance(base.base, np.ndarray):
            base = base.base
        if base is not obj and id(base) in seen:
            return 0
        seen.add(id(base))
        return base.nbytes
    if isinstance(obj, dict):
        return sum(model_bytes(v, seen) for v in obj.values())
    if isinstance(obj, list | tuple | set):
        return sum(model_bytes(v, seen) for v in obj)
    total = sum(
        model_bytes(getattr(obj, n, None), seen) for n in getattr(type(obj), "__slots__", ())
    )
    if hasattr(obj, "__dict__"):
        total += model_bytes(vars(obj), seen)
    return total


def test_a_fitted_7_dof_model_with_its_caches_stays_under_1_mb():
    rng = np.random.default_rng(0)
    z = np.linspace(0, 1, 100)[:, None]
    model = ContextualProMP(7, 2, n_basis=20)
    for _ in range(30):
        c = rng.uniform(-1, 1, 2)
        model.partial_fit(np.sin(3 * z + c[0]) * c[1] + 0.01 * rng.normal(size=(100, 7)), c)
    empty = model_bytes(model)
    for n_steps in (20, 50, 75, 100, 150, 200, 250, 300, 500):
        d = model.predict(np.zeros(2), n_steps, via_points=[ViaPoint.position(0.5, np.zeros(7))])
        d.mean, d.weight_cov  # noqa: B018
        d = model.predict(np.zeros(2), n_steps)
        d.mean, d.std  # noqa: B018
    model.promp.weights(np.zeros((100, 7)))
    full = model_bytes(model)
    assert empty < 200_000  # the state: mean, scatter, fingerprints
    assert full <= 1_000_000, f"{full} bytes with caches"


def test_default_blas_threads_path_and_thread_counts_are_restored():
    # runs the core as a user's plain python process does, with OpenBLAS at its default threads
    # (whatever OPENBLAS_NUM_THREADS the suite was started with)
    code = textwrap.dedent(
        """
        import numpy as np
        from threadpoolctl import threadpool_info
        from incremp.core import threads
        from incremp.core.contextual import ContextualProMP
        from incremp.core.promp import ViaPoint
        before = threads.blas_threads()
        rng = np.random.default_rng(0)
        m = ContextualProMP(7, 2, n_basis=20)
        for _ in range(20):
            m.partial_fit(rng.normal(size=(100, 7)), rng.normal(size=2))
        d = m.predict([0.1, 0.2], 100, via_points=[ViaPoint.position(0.5, np.zeros(7))])
        d.mean, d.weight_cov
        with threads.single_threaded():
            inside = threads.blas_threads()
        top = max(i["num_threads"] for i in threadpool_info())
        print(before, inside, threads.blas_threads(), top)
        """
    )
    env = {
        k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")
    }
    env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
    out = subprocess.run(
        [sys.executable, "-c", code],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    ).stdout.split("]")
    before, inside, after = (json.loads(s.strip() + "]") for s in out[:3])
    assert before == after  # the user's thread counts are untouched
    assert set(inside) == {1}
    if (os.cpu_count() or 1) > 1:
        assert max(before) > 1  # the default-thread path really was exercised
