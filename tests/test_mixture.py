"""ContextualMixture: the mixture of joint Gaussians over [weights; context] (paper Sec. V).

Properties checked: a one-mode skill stays one component and predicts exactly what the single
Gaussian (ContextualProMP) predicts; a skill whose movement jumps at a context boundary gets one
component per side, and the executed mean is one component's mean, never the average; every
demonstration lies within ``mode_distance`` of its component's affine fit; conditioning matches
gmr's GMM.condition for the same parameters; remove / save / load / copy are exact.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from incremp.core.contextual import ContextualProMP
from incremp.core.mixture import (
    ContextualMixture,
    MixturePrediction,
    affine_fit,
    affine_residuals,
    step_gains,
    trajectory_deviations,
)
from incremp.errors import ModelFileError, NonFiniteError, NotFittedError, ShapeError

Z = np.linspace(0.0, 1.0, 101)
BUMP = np.exp(-(((Z - 0.5) / 0.12) ** 2))
PRIOR = {"weight_std": 3.0, "context_mean": 0.0, "context_std": 1.0, "strength": 0.1}
MODE_DISTANCE = 0.4  # the jump below is 2 units at its peak, the noise 0.02


def side(c) -> int:
    """The mode of a context: which side of the boundary c0 + c1 = 0 it lies on."""
    return 1 if c[0] + c[1] > 0 else -1


def demo(rng, c, *, jump: bool = True, noise: float = 0.02) -> np.ndarray:
    """A 2-DoF trajectory linear in the context, plus +-1 bump that flips at the boundary."""
    q0 = c[0] * np.sin(np.pi * Z) + c[1] * Z
    q1 = 0.5 * c[1] * Z**2 - 0.3 * c[0] * Z
    if jump:
        q1 = q1 + side(c) * BUMP
    tau = np.column_stack([q0, q1])
    if noise:
        phase = rng.uniform(0, 2 * np.pi, 2)
        tau = tau + noise * np.sin(2 * np.pi * Z[:, None] + phase)
    return tau


def contexts(rng, n: int) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, size=(n, 2))


def mixture(**kwargs) -> ContextualMixture:
    kwargs.setdefault("mode_distance", MODE_DISTANCE)
    return ContextualMixture.with_prior(2, 2, **PRIOR, **kwargs)


def single(**kwargs) -> ContextualProMP:
    return ContextualProMP.with_prior(2, 2, **PRIOR, **kwargs)


def taught(seed: int = 0, n: int = 30, *, jump: bool = True):
    rng = np.random.default_rng(seed)
    cs = contexts(rng, n)
    trajs = [demo(rng, c, jump=jump) for c in cs]
    return trajs, cs


# ----------------------------------------------------------------------------- one mode
def test_one_mode_stays_one_component_and_equals_contextual_promp():
    trajs, cs = taught(1, 40, jump=False)
    mix, one = mixture(), single()
    for tau, c in zip(trajs, cs, strict=True):
        mix.partial_fit(tau, c)
        one.partial_fit(tau, c)
        assert mix.n_components_ == 1
    rng = np.random.default_rng(7)
    for c in contexts(rng, 5):
        pm, ps = mix.predict(c, n_steps=60), one.predict(c, n_steps=60)
        assert pm.posteriors.tolist() == [1.0]
        # the one component is accumulated exactly like the single Gaussian: same arrays
        np.testing.assert_array_equal(pm.mean, ps.mean)
        np.testing.assert_array_equal(pm.std, ps.std)
        np.testing.assert_array_equal(mix.predict_weights(c).cov, one.predict_weights(c).cov)
        assert mix.novelty(c) == one.novelty(c)
    np.testing.assert_array_equal(mix.means_[0], one.mean_)
    np.testing.assert_array_equal(mix.covariances_[0], one.cov_)
    assert mix.n_samples_ == one.n_samples_ == 40


def test_one_mode_remove_matches_contextual_promp():
    trajs, cs = taught(2, 12, jump=False)
    mix, one = mixture(), single()
    for tau, c in zip(trajs, cs, strict=True):
        mix.partial_fit(tau, c)
        one.partial_fit(tau, c)
    mix.remove(trajs[4], cs[4])
    one.remove(trajs[4], cs[4])
    assert mix.n_samples_ == 11 and mix.n_components_ == 1
    c = np.array([0.3, -0.2])
    np.testing.assert_allclose(mix.predict(c).mean, one.predict(c).mean, atol=1e-10)


# ----------------------------------------------------------------------------- two modes
def test_two_modes_get_one_component_per_side():
    trajs, cs = taught(3, 40)
    mix = mixture().fit(trajs, cs)
    assert mix.n_components_ == 2
    sides = np.array([side(c) for c in cs])
    labels = mix.labels_
    # the partition is the sides' partition (up to naming the components)
    assert len({(lab, s) for lab, s in zip(labels, sides, strict=True)}) == 2
    assert np.all(mix.deviations() <= MODE_DISTANCE)
    assert mix.priors_.sum() == pytest.approx(1.0)


def test_prediction_executes_the_most_probable_component_never_the_average():
    trajs, cs = taught(4, 40)
    mix = mixture().fit(trajs, cs)
    for c in ([0.6, 0.5], [-0.4, -0.7], [0.02, -0.01]):
        pred = mix.predict(np.array(c), n_steps=101)
        assert isinstance(pred, MixturePrediction)
        assert pred.n_components == 2
        assert pred.posteriors.sum() == pytest.approx(1.0)
        k = int(np.argmax(pred.posteriors))
        assert pred.best == k
        np.testing.assert_array_equal(pred.mean, pred.components[k].mean)
        np.testing.assert_array_equal(pred.std, pred.components[k].std)
        # the other mode differs by the jump (2 at its peak; measured 1.95)
        assert np.abs(pred.mean - pred.components[1 - k].mean).max() > 1.5
    # on the boundary both modes are about equally probable (measured 0.51 / 0.49): the average
    # of the two would be half a jump (measured 0.95) from either; it is not what is executed
    pred = mix.predict(np.array([0.02, -0.01]), n_steps=101)
    assert 0.3 < pred.posteriors.min() <= 0.5
    assert np.abs(pred.mean - pred.mixture_mean()).max() > 0.8


def test_mixture_follows_the_jump_where_the_single_gaussian_averages():
    trajs, cs = taught(5, 40)
    mix, one = mixture().fit(trajs, cs), single().fit(trajs, cs)
    rng = np.random.default_rng(11)
    held = contexts(rng, 200)
    margin = np.abs(held.sum(axis=1))  # distance to the boundary (x sqrt 2)
    away = held[margin > 0.3]
    err_mix = [np.abs(mix.predict(c, 101).mean - demo(rng, c, noise=0)).max() for c in away]
    err_one = [np.abs(one.predict(c, 101).mean - demo(rng, c, noise=0)).max() for c in away]
    near = held[margin < 0.2]
    err_one_near = [np.abs(one.predict(c, 101).mean - demo(rng, c, noise=0)).max() for c in near]
    # measured (seed 5, 143 contexts away from the boundary): mixture median max-error 0.026,
    # 98.6 % within 0.25; single Gaussian median 0.34, and 0.87 on the 43 contexts near it
    assert np.median(err_mix) < 0.1
    assert np.mean(np.array(err_mix) < 0.25) >= 0.95
    assert np.median(err_one) > 0.25
    assert np.median(err_one_near) > 0.7  # it averages the two sides: about half the jump


def test_early_mistakes_are_undone_whatever_the_order():
    trajs, cs = taught(6, 36)
    sides = np.array([side(c) for c in cs])
    rng = np.random.default_rng(0)
    for _ in range(3):
        order = rng.permutation(len(cs))
        mix = mixture()
        for i in order:
            mix.partial_fit(trajs[i], cs[i])
        assert mix.n_components_ == 2
        labels = mix.labels_
        assert len({(lab, s) for lab, s in zip(labels, sides[order], strict=True)}) == 2


@pytest.mark.parametrize("seed", range(4))
def test_every_demonstration_within_mode_distance_of_its_component(seed):
    rng = np.random.default_rng(100 + seed)
    mix = mixture(mode_distance=0.25)
    for c in contexts(rng, 25):
        mix.partial_fit(demo(rng, c, noise=0.08), c)
        assert np.all(mix.deviations() <= 0.25 + 1e-12)
        assert sorted(set(mix.labels_.tolist())) == list(range(mix.n_components_))
    assert mix.n_components_ >= 2


# ----------------------------------------------------------------------------- criterion
def test_affine_fit_reproduces_affine_data_and_small_sets_exactly():
    rng = np.random.default_rng(0)
    c = rng.normal(size=(9, 2))
    w = 1.5 + c @ rng.normal(size=(2, 6))
    x = np.hstack([w, c])
    w0, c0, b_t = affine_fit(x, 6)
    np.testing.assert_allclose(w0 + (c - c0) @ b_t, w, atol=1e-7)
    # n_context + 1 = 3 points: any weights are fitted exactly
    x3 = np.hstack([rng.normal(size=(3, 6)), c[:3]])
    assert np.abs(affine_residuals(x3, 6)).max() < 1e-6
    # one point: residual zero
    assert np.abs(affine_residuals(x3[:1], 6)).max() == 0.0


def test_trajectory_deviations_are_in_trajectory_units():
    mix = mixture()
    r = np.zeros((1, mix.n_weights))
    r[0, mix.n_basis :] = 0.7  # DoF 1 offset by 0.7 everywhere (normalized basis: rows sum to 1)
    dev, msq = trajectory_deviations(r, mix.promp.basis_matrix(50), 2)
    assert dev[0] == pytest.approx(0.7)
    assert msq[0] == pytest.approx(0.49)


# ----------------------------------------------------------------------------- references
def test_conditioning_matches_gmr_for_fixed_parameters():
    gmr = pytest.importorskip("gmr")
    trajs, cs = taught(8, 30)
    mix = mixture(context_jitter=0.0).fit(trajs, cs)
    assert mix.n_components_ == 2
    gmm = gmr.GMM(
        n_components=mix.n_components_,
        priors=mix.priors_,
        means=mix.means_,
        covariances=mix.covariances_,
    )
    ctx = np.arange(mix.n_weights, mix.dim)
    for c in ([0.3, 0.2], [-0.1, 0.05], [0.9, -0.95]):
        c = np.array(c)
        ref = gmm.condition(ctx, c)
        post, gaussians = mix.condition(c)
        np.testing.assert_allclose(post, ref.priors, rtol=1e-8, atol=1e-12)
        for k in range(mix.n_components_):
            np.testing.assert_allclose(gaussians[k].mean, ref.means[k], rtol=1e-8, atol=1e-10)
            np.testing.assert_allclose(gaussians[k].cov, ref.covariances[k], rtol=1e-6, atol=1e-9)


def _held_out_errors(predict_w, promp, seed=12, n=100):
    rng = np.random.default_rng(seed)
    errors = []
    for c in contexts(rng, n):
        truth = promp.weights(demo(rng, c, noise=0))
        errors.append(np.abs(promp.trajectory(predict_w(c) - truth, 101)).max())
    return np.array(errors)


def test_fit_quality_against_batch_em():
    """Same data, batch EM (scikit-learn, full covariances, 10 restarts) as the reference."""
    sklearn_mixture = pytest.importorskip("sklearn.mixture")
    gmr = pytest.importorskip("gmr")
    trajs, cs = taught(9, 40)
    weak = ContextualMixture.with_prior(
        2, 2, **{**PRIOR, "strength": 1e-6}, mode_distance=MODE_DISTANCE
    ).fit(trajs, cs)
    x = weak.samples_
    em = sklearn_mixture.GaussianMixture(
        n_components=2, covariance_type="full", reg_covar=1e-6, n_init=10, random_state=0
    ).fit(x)
    # the same partition (up to naming the components)
    em_labels = em.predict(x)
    assert len({(a, b) for a, b in zip(weak.labels_, em_labels, strict=True)}) == 2

    gmm = gmr.GMM(2, priors=em.weights_, means=em.means_, covariances=em.covariances_)
    ctx = np.arange(weak.n_weights, weak.dim)

    def em_predict(c):
        cond = gmm.condition(ctx, c)
        return cond.means[int(np.argmax(cond.priors))]

    err_em = _held_out_errors(em_predict, weak.promp)
    err_weak = _held_out_errors(lambda c: weak.predict_weights(c).mean, weak.promp)
    # measured (seed 9): median max-error 0.011 for both; 84 % of contexts within 0.25 for both
    # (the rest lie at the boundary, where either mode can be picked)
    assert np.median(err_weak) <= 1.1 * np.median(err_em)
    assert abs(np.mean(err_weak < 0.25) - np.mean(err_em < 0.25)) <= 0.02
    # with the default weak prior (strength 0.1) each component is pulled slightly towards the
    # prior's zero trajectory: measured median 0.020
    mix = mixture().fit(trajs, cs)
    err_mix = _held_out_errors(lambda c: mix.predict_weights(c).mean, mix.promp)
    assert np.median(err_mix) < 0.03


# ----------------------------------------------------------------------------- priors
def test_a_component_born_from_one_demonstration_is_well_defined():
    mix = mixture()
    c = np.array([0.4, -0.2])
    mix.partial_fit(demo(np.random.default_rng(0), c), c)
    cov = mix.covariances_[0]
    assert np.linalg.eigvalsh(cov).min() > 0.0
    pred = mix.predict(np.array([-0.5, 0.5]), n_steps=40)
    assert np.all(np.isfinite(pred.mean)) and np.all(pred.std > 0)


def test_before_any_demonstration_the_prior_is_predicted():
    mix = mixture()
    pred = mix.predict(np.array([0.5, 0.5]), n_steps=30)
    assert pred.n_components == 1 and pred.posteriors.tolist() == [1.0]
    np.testing.assert_allclose(pred.mean, 0.0, atol=1e-12)  # the zero prior trajectory
    with pytest.raises(NotFittedError):
        ContextualMixture(2, 2).predict(np.zeros(2))


def test_set_prior_rebuilds_components():
    trajs, cs = taught(10, 10, jump=False)
    mix = mixture().fit(trajs, cs)
    before = mix.predict(np.array([0.1, 0.1])).mean
    mix.set_prior(weight_std=3.0, context_std=1.0, strength=5.0)
    after = mix.predict(np.array([0.1, 0.1])).mean
    ref = ContextualProMP.with_prior(2, 2, weight_std=3.0, context_std=1.0, strength=5.0)
    ref.fit(trajs, cs)
    np.testing.assert_array_equal(after, ref.predict(np.array([0.1, 0.1])).mean)
    assert np.abs(after - before).max() > 1e-6


# ----------------------------------------------------------------------------- API
def test_batch_predict_equals_single_predictions():
    trajs, cs = taught(13, 30)
    mix = mixture().fit(trajs, cs)
    batch = np.array([[0.5, 0.4], [-0.3, -0.6], [0.1, -0.05]])
    pred = mix.predict(batch, n_steps=50)
    assert pred.batch_size == 3 and pred.mean.shape == (3, 50, 2)
    for b, c in enumerate(batch):
        one = mix.predict(c, n_steps=50)
        np.testing.assert_allclose(pred.posteriors[b], one.posteriors, rtol=1e-12)
        np.testing.assert_allclose(pred.mean[b], one.mean, atol=1e-12)
        np.testing.assert_allclose(pred.std[b], one.std, atol=1e-12)
    np.testing.assert_allclose(mix.novelty(batch), [mix.novelty(c) for c in batch])


def test_fit_equals_the_sequence_of_partial_fits():
    trajs, cs = taught(14, 20)
    a = mixture().fit(trajs, cs)
    b = mixture()
    for tau, c in zip(trajs, cs, strict=True):
        b.partial_fit(tau, c)
    np.testing.assert_array_equal(a.labels_, b.labels_)
    np.testing.assert_array_equal(a.covariances_, b.covariances_)


def test_bad_inputs_are_named():
    mix = mixture()
    with pytest.raises(ShapeError, match="context"):
        mix.partial_fit(np.zeros((20, 2)), np.zeros(3))
    with pytest.raises(NonFiniteError):
        mix.partial_fit(np.zeros((20, 2)), np.array([0.0, np.nan]))
    with pytest.raises(ShapeError, match="weights"):
        mix.partial_fit_weights(np.zeros(5), np.zeros(2))
    with pytest.raises(ValueError, match="mode_distance"):
        ContextualMixture(2, 2, mode_distance=0.0)
    with pytest.raises(ValueError, match="eval_steps"):
        ContextualMixture(2, 2, eval_steps=1)


# ------------------------------------------------------------------ remove, copies, files
def test_remove_unknown_demonstration_raises_and_leaves_the_model():
    trajs, cs = taught(15, 10)
    mix = mixture().fit(trajs, cs)
    labels = mix.labels_
    with pytest.raises(ValueError, match="not learned"):
        mix.remove(trajs[0] + 0.1, cs[0])
    np.testing.assert_array_equal(mix.labels_, labels)
    assert mix.n_samples_ == 10


def test_removing_one_side_leaves_the_other_sides_single_gaussian():
    trajs, cs = taught(16, 30)
    mix = mixture().fit(trajs, cs)
    assert mix.n_components_ == 2
    keep = [i for i, c in enumerate(cs) if side(c) > 0]
    for i in reversed(range(len(cs))):
        if side(cs[i]) < 0:
            mix.remove(trajs[i], cs[i])
    assert mix.n_components_ == 1 and mix.n_samples_ == len(keep)
    ref = single().fit([trajs[i] for i in keep], cs[keep])
    c = np.array([0.5, 0.2])
    np.testing.assert_array_equal(mix.predict(c).mean, ref.predict(c).mean)


def test_copy_is_independent():
    trajs, cs = taught(17, 12)
    mix = mixture().fit(trajs, cs)
    twin = mix.copy()
    twin.partial_fit(trajs[0] + 0.5, cs[0])
    assert twin.n_samples_ == 13 and mix.n_samples_ == 12
    np.testing.assert_array_equal(mix.copy().covariances_, mix.covariances_)


def test_save_load_is_exact_and_learning_resumes(tmp_path):
    trajs, cs = taught(18, 30)
    mix = mixture().fit(trajs[:25], cs[:25])
    path = mix.save(tmp_path / "mixture.npz")
    back = ContextualMixture.load(path)
    assert back.mode_distance == mix.mode_distance
    np.testing.assert_array_equal(back.labels_, mix.labels_)
    np.testing.assert_array_equal(back.means_, mix.means_)
    np.testing.assert_array_equal(back.covariances_, mix.covariances_)
    for tau, c in zip(trajs[25:], cs[25:], strict=True):
        mix.partial_fit(tau, c)
        back.partial_fit(tau, c)
    np.testing.assert_array_equal(back.labels_, mix.labels_)
    np.testing.assert_array_equal(back.predict(cs[0]).mean, mix.predict(cs[0]).mean)
    with np.load(path, allow_pickle=False) as data:  # plain arrays and a JSON header
        assert "header" in data.files and "samples" in data.files


def test_load_refuses_foreign_truncated_and_newer_files(tmp_path):
    trajs, cs = taught(19, 6)
    mix = mixture().fit(trajs, cs)
    single().save(tmp_path / "single.npz")
    with pytest.raises(ModelFileError, match="ContextualMixture"):
        ContextualMixture.load(tmp_path / "single.npz")
    path = mix.save(tmp_path / "m.npz")
    (tmp_path / "cut.npz").write_bytes(path.read_bytes()[:200])
    with pytest.raises(ModelFileError):
        ContextualMixture.load(tmp_path / "cut.npz")
    header, arrays = mix.to_state()
    with pytest.raises(ModelFileError, match="newer"):
        ContextualMixture.from_state({**header, "schema_version": 99}, arrays)
    bad = dict(arrays, labels=arrays["labels"] + 5)
    with pytest.raises(ModelFileError, match="labels"):
        ContextualMixture.from_state(header, bad)
    samples = arrays["samples"].copy()
    samples[0, 0] = np.nan
    with pytest.raises(ModelFileError, match="NaN"):
        ContextualMixture.from_state(header, dict(arrays, samples=samples))
    with pytest.raises(FileNotFoundError):
        ContextualMixture.load(tmp_path / "missing.npz")


def test_the_skill_store_can_hold_a_mixture():
    from incremp.store import models

    trajs, cs = taught(20, 8)
    mix = mixture().fit(trajs, cs)
    name = models.class_name(mix)
    back = models.from_state(name, *models.state_of(mix))
    assert models.state_difference(models.state_of(back), models.state_of(mix)) == 0.0


# ----------------------------------------------------------------------------- teaching loop
def test_the_teaching_session_takes_a_mixture():
    from incremp.robots.particle import Particle
    from incremp.teachers.keyboard import KeyboardTeacher
    from incremp.teaching.session import TeachingSession

    robot = Particle()
    zero = np.column_stack([robot.x(), np.zeros(robot.n_steps)])
    mix = ContextualMixture.with_prior(
        2,
        2,
        trajectory=zero,
        weight_std=np.array([1e-3, 5.0]),
        context_std=1.0,
        strength=0.1,
        mode_distance=0.75,
        noise_var=1e-4,
    )
    session = TeachingSession(
        mix,
        robot,
        KeyboardTeacher(np.random.default_rng(0)),
        n_steps=robot.n_steps,
        max_iterations=6,
    )
    for c in ([3.0, 2.0], [-2.0, 1.0], [1.0, -3.0]):
        record = session.teach(np.array(c))
        assert record.n_samples == session.model.n_samples_
    taught = session.model  # copy-on-accept: the mixture handed in stays untaught
    assert taught.n_samples_ == 3 and taught.n_components_ == 1 and mix.n_samples_ == 0


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    m=st.integers(3, 40),
    n_context=st.integers(1, 3),
    ties=st.booleans(),
)
@example(seed=3964186, m=3, n_context=1, ties=False)  # found by hypothesis: the tolerance's reason
def test_step_gains_equal_the_explicit_indicator_regression(seed, m, n_context, ties):
    """The O(m C) suffix-sum gains of the jump split == the (m, m) indicator-matrix formula."""
    rng = np.random.default_rng(seed)
    c = rng.uniform(-1, 1, (m, n_context))
    if ties:  # repeated contexts: cuts only between distinct projections
        c = np.round(c * 2) / 2
    design = np.column_stack([np.ones(m), c - c.mean(axis=0)])
    q, _ = np.linalg.qr(design)
    score = rng.standard_normal(m) + 3.0 * (c[:, 0] > 0)
    s_res = score - q @ (q.T @ score)
    proj = c @ rng.standard_normal(n_context)
    order = np.argsort(proj, kind="stable")
    start, gain = step_gains(order, proj[order], q, s_res)
    # reference: regress s_res on every step indicator after projecting out the design
    ps = proj[order]
    cuts = np.flatnonzero(np.diff(ps) > 1e-12 * (1.0 + np.abs(ps[:-1])))
    rank = np.empty(m, dtype=np.intp)
    rank[order] = np.arange(m)
    ind = (rank[:, None] > cuts[None, :]).astype(float)
    ind_res = ind - q @ (q.T @ ind)
    norm = np.einsum("mj,mj->j", ind_res, ind_res)
    ref = np.where(norm > 1e-12, (ind_res.T @ s_res) ** 2 / np.maximum(norm, 1e-300), 0.0)
    np.testing.assert_array_equal(start, cuts + 1)
    # a gain divides by its step's residual norm: its rounding error grows as eps * m / norm
    # (a step almost inside the design's span, norm 1e-7 at m = 3, seed 3964186, is good to 4e-9)
    rtol = 1e-9 + 16 * np.finfo(float).eps * m / np.maximum(norm, 1e-300)
    atol = 1e-9 * (1.0 + float(s_res @ s_res))
    assert np.all(np.abs(gain - ref) <= rtol * np.abs(ref) + atol), (gain, ref, norm)
    for j, first in enumerate(start):  # start[j]: the first sorted member above cut j
        assert set(order[first:].tolist()) == set(np.flatnonzero(ind[:, j] > 0.5).tolist())


def _explicit_step_gains(order, ps, q, s_res):
    """The jump split's step gains from the explicit (m, m) indicator matrix (the old search)."""
    m = order.shape[0]
    cuts = np.flatnonzero(np.diff(ps) > 1e-12 * (1.0 + np.abs(ps[:-1])))
    rank = np.empty(m, dtype=np.intp)
    rank[order] = np.arange(m)
    ind = (rank[:, None] > cuts[None, :]).astype(float)
    ind_res = ind - q @ (q.T @ ind)
    norm = np.einsum("mj,mj->j", ind_res, ind_res)
    gain = np.where(norm > 1e-12, (ind_res.T @ s_res) ** 2 / np.maximum(norm, 1e-300), 0.0)
    return cuts + 1, gain


@pytest.mark.slow
@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(8, 40), noise=st.sampled_from([0.02, 0.1]))
def test_fast_jump_split_learns_the_same_partition_as_the_explicit_search(seed, n, noise):
    """Random teaching sequences: the suffix-sum search and the explicit one agree exactly."""
    import incremp.core.mixture as mixture_module

    rng = np.random.default_rng(seed)
    cs = contexts(rng, n)
    trajs = [demo(rng, c, noise=noise) for c in cs]
    fast = mixture()
    for tau, c in zip(trajs, cs, strict=True):
        fast.partial_fit(tau, c)
    fast_gains = mixture_module.step_gains
    mixture_module.step_gains = _explicit_step_gains
    try:
        ref = mixture()
        for tau, c in zip(trajs, cs, strict=True):
            ref.partial_fit(tau, c)
    finally:
        mixture_module.step_gains = fast_gains
    np.testing.assert_array_equal(fast.labels_, ref.labels_)
    np.testing.assert_allclose(fast.means_, ref.means_, rtol=0, atol=1e-12)


def _explicit_consistent(self, resid, msq):
    """The consistency test from every trajectory (no bounds): the reference search."""
    dev, _ = trajectory_deviations(resid, self._psi, self.n_dims)
    return bool(np.all(dev <= self.mode_distance))


def _explicit_log_posteriors(self, c):
    import scipy.special

    mu, inv, const = self._gates()
    r = np.einsum("kij,...kj->...ki", inv, c[..., None, :] - mu)
    logp = const - 0.5 * np.einsum("...ki,...ki->...k", r, r)
    return logp - scipy.special.logsumexp(logp, axis=-1, keepdims=True)


@pytest.mark.slow
@settings(max_examples=8, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(8, 40),
    noise=st.sampled_from([0.02, 0.1]),
    mode_distance=st.sampled_from([0.15, 0.4, 1.0]),
)
def test_bounded_and_factored_search_learns_the_same_partition_as_the_explicit_one(
    seed, n, noise, mode_distance
):
    """The bounds, the QR factor and numpy's log-sum-exp change no partition.

    The reference evaluates every demonstration's trajectory for the consistency test, computes
    mean squares and the jump split's Gram matrix from the (m, D, T) trajectories
    (``trajectory_factor`` patched to ``Psi^T``) and normalizes with scipy's logsumexp.
    """
    import incremp.core.mixture as mixture_module

    rng = np.random.default_rng(seed)
    cs = contexts(rng, n)
    trajs = [demo(rng, c, noise=noise) for c in cs]
    fast = mixture(mode_distance=mode_distance)
    for tau, c in zip(trajs, cs, strict=True):
        fast.partial_fit(tau, c)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(mixture_module, "trajectory_factor", lambda psi: psi.T.copy())
        patch.setattr(ContextualMixture, "_consistent", _explicit_consistent)
        patch.setattr(ContextualMixture, "_log_posteriors", _explicit_log_posteriors)
        ref = mixture(mode_distance=mode_distance)
        for tau, c in zip(trajs, cs, strict=True):
            ref.partial_fit(tau, c)
    np.testing.assert_array_equal(fast.labels_, ref.labels_)
    np.testing.assert_allclose(fast.means_, ref.means_, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.deviations(), ref.deviations(), rtol=1e-12, atol=1e-14)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(1, 12), scale=st.floats(1e-3, 10.0))
def test_mean_squares_and_the_consistency_bounds_equal_the_trajectories(seed, m, scale):
    from incremp.core.mixture import mean_squares, trajectory_factor

    rng = np.random.default_rng(seed)
    mix = mixture(mode_distance=float(rng.uniform(0.05, 2.0)))
    resid = scale * rng.standard_normal((m, mix.n_weights))
    dev, msq = trajectory_deviations(resid, mix._psi, mix.n_dims)
    fast = mean_squares(resid, trajectory_factor(mix._psi), mix.n_dims, mix.eval_steps)
    np.testing.assert_allclose(fast, msq, rtol=1e-12, atol=1e-300)
    assert mix._consistent(resid, fast) == bool(np.all(dev <= mix.mode_distance))


@pytest.mark.parametrize("ratio", [1.0 + 1e-6, 1.0 - 1e-6])
def test_the_consistency_bounds_at_the_boundary(ratio):
    """Constant residual trajectories: max = mean = the peak bound, so both bounds are tight."""
    from incremp.core.mixture import mean_squares, trajectory_factor

    mix = mixture()
    levels = np.array([[0.3, -0.2], [0.1, 0.25]])  # (m, D): each DoF's constant residual
    resid = np.repeat(levels, mix.n_basis, axis=1)
    dev = np.sqrt((levels**2).sum(axis=1))
    np.testing.assert_allclose(trajectory_deviations(resid, mix._psi, mix.n_dims)[0], dev)
    mix.mode_distance = float(dev.max()) * ratio
    msq = mean_squares(resid, trajectory_factor(mix._psi), mix.n_dims, mix.eval_steps)
    assert mix._consistent(resid, msq) == (ratio > 1.0)


def test_rows_between_the_bounds_are_decided_by_their_trajectories():
    """A residual whose deviation lies above its mean but below the peak bound."""
    from incremp.core.mixture import mean_squares, trajectory_factor

    mix = mixture()
    n = mix.n_basis
    resid = np.zeros((1, mix.n_weights))
    resid[0, :n] = 0.3  # DoF 0: a constant 0.3 (max = mean = peak)
    resid[0, n + n // 2] = 0.1  # DoF 1: one basis function, peaked in time
    dev, msq = trajectory_deviations(resid, mix._psi, mix.n_dims)
    peak = 0.3**2 + 0.1**2
    assert msq[0] < dev[0] ** 2 < peak  # neither bound decides at a distance in between
    for md2, expected in (((msq[0] + dev[0] ** 2) / 2, False), ((dev[0] ** 2 + peak) / 2, True)):
        mix.mode_distance = float(np.sqrt(md2))
        fast = mean_squares(resid, trajectory_factor(mix._psi), mix.n_dims, mix.eval_steps)
        assert mix._consistent(resid, fast) is expected
