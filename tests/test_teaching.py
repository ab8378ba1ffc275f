"""The refinement loop (Fig. 2, eq. 1) and the particle robot, without the experiment."""

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from incremp.errors import NonFiniteError, ShapeError
from incremp.robots.particle import Particle
from incremp.tasks.particle import mse, via_point_errors
from incremp.teachers.keyboard import KeyboardTeacher
from incremp.teaching import RefinementLoop, Trajectory, refine
from incremp.teaching.protocols import Robot, Teacher

finite = st.floats(-1e3, 1e3, allow_nan=False)


@given(
    arrays(float, (7, 2), elements=finite),
    arrays(float, (7, 2), elements=finite),
    arrays(float, (7, 2), elements=finite),
    st.floats(0, 1),
)
def test_refine_is_eq_1(d, r, h, alpha):
    new = refine(d, r, h, alpha)
    np.testing.assert_allclose(new, d + alpha * (h - r), rtol=1e-12, atol=1e-9)


def test_refine_does_not_mutate_and_checks():
    d, r, h = np.zeros((3, 1)), np.ones((3, 1)), 2 * np.ones((3, 1))
    before = d.copy()
    refine(d, r, h, 0.5)
    np.testing.assert_array_equal(d, before)
    with pytest.raises(ValueError, match=r"alpha must lie in \[0, 1\].*1.5"):
        refine(d, r, h, 1.5)
    with pytest.raises(ShapeError, match="one shape"):
        refine(d, r, np.ones((4, 1)), 1.0)
    h[1, 0] = np.nan
    with pytest.raises(NonFiniteError, match="tau_HR"):
        refine(d, r, h, 1.0)


def zero_plan(p: Particle) -> Trajectory:
    return Trajectory(np.column_stack([p.x(), np.zeros(p.n_steps)]), p.dt)


def ramp_plan(p: Particle, height=5.0) -> Trajectory:
    s = np.linspace(0, 1, p.n_steps)
    return Trajectory(np.column_stack([p.x(), height * s**3 * (10 - 15 * s + 6 * s**2)]), p.dt)


class Idle:
    """A teacher who watches and never touches anything, and is never satisfied."""

    def watch(self, context, tau_desired, tracked):
        pass

    def satisfied(self, context, execution):
        return False

    def disturbance(self, observation):
        return np.zeros(1)


class Push:
    """A constant up-push of ``a`` units/s^2 after t0, satisfied after ``n`` replays."""

    def __init__(self, a=5.0, t0=1.0, n=1):
        self.a, self.t0, self.n, self.count = a, t0, n, 0

    def watch(self, context, tau_desired, tracked):
        pass

    def satisfied(self, context, execution):
        return self.count >= self.n

    def disturbance(self, observation):
        if observation.step == 0:
            self.count += 1
        return np.array([self.a if observation.t >= self.t0 else 0.0])


class NaNTeacher(Idle):
    def disturbance(self, observation):
        return np.array([np.nan])


def test_protocols_are_implemented():
    assert isinstance(Particle(), Robot)
    assert isinstance(KeyboardTeacher(np.random.default_rng(0)), Teacher)


def test_particle_tracking_is_imperfect_and_replay_reproduces_it():
    p = Particle()
    plan = ramp_plan(p)
    tracked = p.track(plan)
    err = np.abs(tracked.trajectory.positions[:, 1] - plan.positions[:, 1]).max()
    assert 0.01 < err < 1.0  # tau_R differs from tau_D, but tracking works
    replayed = p.replay(tracked.commands)
    np.testing.assert_allclose(
        replayed.trajectory.positions, tracked.trajectory.positions, atol=1e-12
    )
    assert not replayed.disturbed


def test_iteration_without_disturbance_leaves_tau_D_unchanged():
    p = Particle()
    plan = ramp_plan(p)
    res = RefinementLoop(p, Idle(), max_iterations=2).run([1.0, 2.0], plan)
    assert res.stopped_by == "max_iterations"
    assert res.n_refinements == 0
    for it in res.iterations:
        np.testing.assert_array_equal(it.tau_desired_next.positions, plan.positions)


@pytest.mark.parametrize("alpha", [1.0, 0.5, 0.0])
def test_disturbance_moves_tau_D_by_alpha_times_the_difference(alpha):
    p = Particle()
    plan = ramp_plan(p)
    res = RefinementLoop(p, Push(), alpha=alpha, max_iterations=3).run([1.0, 2.0], plan)
    it = res.iterations[0]
    assert it.replayed is not None and it.updated
    expected = plan.positions + alpha * (
        it.replayed.trajectory.positions - it.tracked.trajectory.positions
    )
    np.testing.assert_allclose(it.tau_desired_next.positions, expected, atol=1e-12)
    # the push moved the particle up after t0, so tau_D moved up there (x column untouched)
    diff = it.tau_desired_next.positions - plan.positions
    np.testing.assert_array_equal(diff[:, 0], 0.0)
    assert (alpha == 0) or diff[-1, 1] > 0.5
    assert res.stopped_by == "teacher" and len(res.iterations) == 2


def test_nan_from_a_teacher_is_a_clear_error():
    p = Particle()
    with pytest.raises(NonFiniteError, match="disturbance at step 0"):
        RefinementLoop(p, NaNTeacher(), max_iterations=1).run([0.0, 0.0], zero_plan(p))


def test_mse_is_eq_21():
    p = Particle()
    tau = zero_plan(p).positions
    assert mse(tau, [10.0, 10.0]) == pytest.approx(100.0)
    assert mse(tau, [3.0, 4.0]) == pytest.approx(12.5)
    np.testing.assert_allclose(via_point_errors(tau, [1.0, -2.0]), [-1.0, 2.0])
    with pytest.raises(ShapeError, match=r"\(2,\)"):
        mse(tau, [1.0, 2.0, 3.0])


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_keyboard_teacher_reaches_reachable_via_points(seed):
    p = Particle()
    ctx = np.random.default_rng(seed).uniform(-6, 6, size=2)
    teacher = KeyboardTeacher(np.random.default_rng(seed))
    res = RefinementLoop(p, teacher, max_iterations=6).run(ctx, zero_plan(p))
    assert res.stopped_by == "teacher"
    final = res.iterations[-1].tracked.trajectory.positions
    assert np.all(np.abs(via_point_errors(final, ctx)) <= teacher.params.tolerance + 0.2)


def test_keyboard_teacher_is_reproducible_from_its_seed():
    p = Particle()
    runs = []
    for _ in range(2):
        t = KeyboardTeacher(np.random.default_rng(7))
        runs.append(RefinementLoop(p, t, max_iterations=3).run([4.0, -3.0], zero_plan(p)))
    a, b = (r.tau_desired.positions for r in runs)
    np.testing.assert_array_equal(a, b)


def test_keyboard_teacher_holds_keys_and_reacts_late():
    p = Particle()
    t = KeyboardTeacher(np.random.default_rng(0))
    tracked = p.track(zero_plan(p))
    t.watch(np.array([5.0, 5.0]), zero_plan(p), tracked)
    rep = p.replay(tracked.commands, t)
    d = rep.disturbance[:, 0]
    assert set(np.unique(d)) <= {-20.0, 0.0, 20.0}
    first = np.argmax(d != 0)
    assert first * p.dt >= t.params.reaction_delay - 1e-9
    # every key state lasts at least min_hold (the last one may be cut by the end of the run)
    changes = np.flatnonzero(np.diff(d) != 0) + 1
    runs = np.diff(changes)
    assert len(runs) > 3 and runs.min() * p.dt >= t.params.min_hold - 1e-9


def test_teacher_requires_a_generator():
    with pytest.raises(TypeError, match="Generator"):
        KeyboardTeacher(42)


def test_session_starts_from_a_given_tau_D_on_an_untaught_model():
    """Algorithm 1's "initialize with a few demonstrations": no prior, no data, no novelty."""
    from incremp.core.contextual import ContextualProMP
    from incremp.teaching.session import TeachingSession

    p = Particle()
    model = ContextualProMP(2, 2)
    session = TeachingSession(model, p, Push(), n_steps=p.n_steps, max_iterations=2)
    context = np.array([1.0, 2.0])
    record = session.teach(context, tau_desired=ramp_plan(p))
    assert np.isnan(record.novelty) and session.model.n_samples_ == 1
    assert model.n_samples_ == 0  # copy-on-accept: the model handed in is never changed
    context[0] = 99.0  # the record keeps its own copy of the context
    np.testing.assert_array_equal(record.context, [1.0, 2.0])


def test_a_listener_that_fails_to_record_the_update_leaves_the_model_as_it_was():
    from incremp.core.contextual import ContextualProMP
    from incremp.teaching.session import TeachingSession

    class Broken:
        def on_context_start(self, context, tau_inferred):
            pass

        def on_iteration(self, context, iteration):
            pass

        def on_update(self, context, weights, model):
            raise OSError("disk full")

    p = Particle()
    model = ContextualProMP.with_prior(2, 2, n_basis=8, trajectory=zero_plan(p).positions)
    mean, cov = model.mean_, model.cov_
    session = TeachingSession(
        model, p, Push(), n_steps=p.n_steps, max_iterations=1, listener=Broken()
    )
    with pytest.raises(OSError, match="disk full"):
        session.teach([1.0, 2.0])
    assert model.n_samples_ == 0
    np.testing.assert_allclose(model.mean_, mean, atol=1e-12)
    np.testing.assert_allclose(model.cov_, cov, atol=1e-12)


class Log:
    """A listener that keeps what it heard and what the session's model was at each update."""

    def __init__(self, session_ref):
        self.session_ref = session_ref
        self.calls = []
        self.at_update = None

    def on_context_start(self, context, tau_inferred):
        self.calls.append(("start", tau_inferred))

    def on_context_resume(self, context, resume):
        self.calls.append(("resume", resume))

    def on_iteration(self, context, iteration):
        self.calls.append(("iteration", iteration.index))

    def on_update(self, context, weights, model):
        session = self.session_ref[0]
        self.at_update = (session.model, session.model.n_samples_, model, model.n_samples_)
        self.calls.append(("update", None))


def _prior_model(p):
    from incremp.core.contextual import ContextualProMP

    return ContextualProMP.with_prior(2, 2, n_basis=8, trajectory=zero_plan(p).positions)


def test_the_update_goes_to_a_copy_that_replaces_the_model_only_after_the_commit():
    from incremp.teaching.session import TeachingSession

    p = Particle()
    model = _prior_model(p)
    ref = []
    log = Log(ref)
    session = TeachingSession(model, p, Push(), n_steps=p.n_steps, max_iterations=1, listener=log)
    ref.append(session)
    record = session.teach([1.0, 2.0])
    in_use, n_in_use, committed, n_committed = log.at_update
    assert in_use is model and n_in_use == 0  # while committing, the old model is still in use
    assert committed is not model and n_committed == 1  # the listener commits an updated copy
    assert session.model is committed and record.n_samples == 1
    assert model.n_samples_ == 0


def test_a_context_resumes_from_its_last_tau_D_and_counts_iterations_on():
    from incremp.teaching.session import ResumePoint, TeachingSession

    p = Particle()
    ref = []
    log = Log(ref)
    session = TeachingSession(
        _prior_model(p), p, Push(n=1), n_steps=p.n_steps, max_iterations=6, listener=log
    )
    ref.append(session)
    resume = ResumePoint(7, np.array([1.0, 2.0]), ramp_plan(p, 3.0), next_index=4, last=None)
    record = session.teach([1.0, 2.0], resume=resume)
    kinds = [k for k, _ in log.calls]
    assert kinds[0] == "resume" and "start" not in kinds and kinds[-1] == "update"
    assert [v for k, v in log.calls if k == "iteration"] == [4, 5]
    assert [it.index for it in record.refinement.iterations] == [4, 5]
    np.testing.assert_array_equal(
        record.refinement.iterations[0].tau_desired.positions, ramp_plan(p, 3.0).positions
    )
    assert record.resumed and session.model.n_samples_ == 1


@pytest.mark.parametrize("next_index", [0, 1, 2, 3, 5])
def test_a_resumed_context_counts_its_taught_iterations_against_max_iterations(next_index):
    """An interrupted context ends where an uninterrupted one would: resumed at iteration k
    it has max_iterations - k replays left (none once they are used up: tau_D is tracked
    once more and the loop ends at the limit)."""
    from incremp.teaching.session import ResumePoint, TeachingSession

    p = Particle()
    teacher = Push(n=100)  # never satisfied: only the budget ends the loop
    session = TeachingSession(_prior_model(p), p, teacher, n_steps=p.n_steps, max_iterations=3)
    resume = ResumePoint(1, np.array([1.0, 2.0]), ramp_plan(p, 3.0), next_index, last=None)
    record = session.teach([1.0, 2.0], resume=resume)
    indices = [it.index for it in record.refinement.iterations]
    assert indices == list(range(next_index, max(3, next_index) + 1))
    assert record.refinement.stopped_by == "max_iterations"
    assert teacher.count == max(0, 3 - next_index) == session.replays_left(next_index)
    assert record.refinement.iterations[-1].replayed is None


def test_contexts_outside_the_tasks_bounds_are_refused_with_the_bounds_named():
    from incremp.errors import ContextOutOfBoundsError
    from incremp.tasks.particle import ParticleTask
    from incremp.teaching.session import TeachingSession

    p = Particle()
    model = _prior_model(p)
    session = TeachingSession(model, p, Push(), n_steps=p.n_steps, task=ParticleTask())
    with pytest.raises(ContextOutOfBoundsError, match=r"y1=1\.7e\+308.*y1 in \[-10, 10\] units"):
        session.teach([1.7e308, 0.0])
    with pytest.raises(ContextOutOfBoundsError, match=r"y2=-11 is outside"):
        session.teach([0.0, -11.0])
    assert session.model is model and model.n_samples_ == 0


# -- tau_D kept inside the robot's joint position limits (after eq. 1) --------------------------

from incremp.teaching.limits import project_into_limits  # noqa: E402


@st.composite
def plans_and_limits(draw):
    n = draw(st.integers(2, 60))
    d = draw(st.integers(1, 3))
    q = draw(arrays(float, (n, d), elements=st.floats(-5, 5, allow_nan=False)))
    lo = draw(arrays(float, (d,), elements=st.floats(-3, 0.5, allow_nan=False)))
    width = draw(arrays(float, (d,), elements=st.floats(0.01, 4, allow_nan=False)))
    lim = np.column_stack([lo, lo + width])
    unlimited = draw(arrays(bool, (d, 2)))  # a side without a limit (an unlimited joint)
    lim[unlimited[:, 0], 0] = -np.inf
    lim[unlimited[:, 1], 1] = np.inf
    return q, lim


@settings(max_examples=200, deadline=None)
@given(plans_and_limits(), st.sampled_from([0.0, 0.01, 0.05, 0.2]))
# a denormal excess, whose smoothed cover rounds to 0 (it was left outside: found by hypothesis)
@example((np.array([[-5e-324], [0.0]]), np.array([[0.0, 1.0]])), 0.01)
def test_the_projection_lies_inside_the_limits(case, smoothing):
    q, lim = case
    out, report = project_into_limits(q, lim, dt=0.01, smoothing_time=smoothing)
    assert np.all(out >= lim[:, 0]) and np.all(out <= lim[:, 1])
    outside = (q < lim[:, 0]) | (q > lim[:, 1])
    assert (report is None) == (not outside.any())
    if report is not None:
        excess = np.maximum(q - lim[:, 1], lim[:, 0] - q).max(axis=0)
        assert report.max_excess == pytest.approx(excess.max())
        assert report.joints == tuple(np.flatnonzero(outside.any(axis=0)))
        assert report.steps == tuple(np.flatnonzero(outside.any(axis=1)))
        assert report.max_change >= report.max_excess - 1e-12
        # a joint that never left its limits is untouched, bit for bit
        inside = ~outside.any(axis=0)
        np.testing.assert_array_equal(out[:, inside], q[:, inside])


@settings(max_examples=100, deadline=None)
@given(plans_and_limits())
def test_a_plan_inside_the_limits_is_unchanged_bit_for_bit(case):
    q, lim = case
    q = np.clip(q, lim[:, 0], lim[:, 1])
    q[q == 0.0] = -0.0  # signed zeros must survive too
    out, report = project_into_limits(q, lim, dt=0.01)
    assert report is None and out.tobytes() == q.tobytes()


def test_the_projection_is_smooth_where_a_clip_has_a_kink():
    """A plan 12 mrad past the limit: a clip's acceleration grows as 1/dt (a kink), the smooth
    projection's stays bounded (about 1 rad/s^2 here, the plan's own is 0.34)."""

    def accel(dt, smoothing):
        t = np.arange(int(round(3 / dt))) * dt
        q = (1.5 + 0.312 * np.sin(np.pi * t / 3))[:, None]  # peaks at 1.812 above 1.8
        out, report = project_into_limits(q, [[-2.0, 1.8]], dt=dt, smoothing_time=smoothing)
        assert report.max_excess == pytest.approx(0.012, abs=1e-5) and report.joints == (0,)
        assert out.max() <= 1.8 and np.all(out <= q)  # only ever moved inward
        if smoothing == 0:
            np.testing.assert_array_equal(out, np.minimum(q, 1.8))  # 0 is a hard clip
        return np.abs(np.diff(out[:, 0], 2)).max() / dt**2

    clip_coarse, clip_fine = accel(0.01, 0.0), accel(0.001, 0.0)
    smooth_coarse, smooth_fine = accel(0.01, 0.1), accel(0.001, 0.1)
    assert clip_fine > 8 * clip_coarse  # a kink: its second difference does not shrink with dt
    assert smooth_fine == pytest.approx(smooth_coarse, rel=0.2)  # a bounded acceleration
    assert clip_fine > 30 * smooth_fine and smooth_fine < 2.0


class LimitedParticle(Particle):
    """A particle whose y is limited: the capability a robot opts into."""

    position_limits = np.array([[-np.inf, np.inf], [-1.0, 1.0]])


def test_the_loop_keeps_tau_D_inside_and_records_what_was_projected():
    p = LimitedParticle()
    plan = ramp_plan(p, height=0.9)
    loop = RefinementLoop(p, Push(a=5.0), max_iterations=2)
    res = loop.run([1.0, 2.0], plan)
    first = res.iterations[0]
    raw = refine(plan.positions, first.tracked.trajectory.positions,
                 first.replayed.trajectory.positions)
    assert raw[:, 1].max() > 1.5  # eq. 1 alone goes far past the limit ...
    assert first.tau_desired_next.positions[:, 1].max() <= 1.0  # ... the next track does not
    proj = first.projection
    assert proj.joints == (1,) and proj.max_excess == pytest.approx(raw[:, 1].max() - 1.0)
    assert proj.steps[0] == int(np.argmax(raw[:, 1] > 1.0))
    assert "joint 1 limit" in proj.describe() and "y limit" in proj.describe(["x", "y"])
    assert res.iterations[1].tau_desired is first.tau_desired_next  # what was tracked next
    assert first.start_projection is None  # the start lay inside
    # the plain particle has no limits: eq. 1 unchanged
    free = RefinementLoop(Particle(), Push(a=5.0), max_iterations=2).run([1.0, 2.0], plan)
    np.testing.assert_array_equal(free.iterations[0].tau_desired_next.positions, raw)
    assert free.iterations[0].projection is None


def test_a_start_outside_the_limits_is_projected_before_the_first_track():
    p = LimitedParticle()
    res = RefinementLoop(p, Idle(), max_iterations=0).run([0.0, 0.0], ramp_plan(p, height=1.2))
    it = res.iterations[0]
    assert it.start_projection is not None and it.start_projection.max_excess == pytest.approx(0.2)
    assert it.tau_desired.positions[:, 1].max() <= 1.0


class FoldingPush:
    """Pushes the biorob hand down 15 N from 1.0 to 1.6 s: folds the elbow past its stop."""

    def __init__(self):
        self.replays = 0

    def watch(self, context, tau_desired, tracked):
        pass

    def satisfied(self, context, execution):
        return self.replays >= 1

    def disturbance(self, observation):
        if observation.step == 0:
            self.replays += 1
        return np.array([0.0, 0.0, -15.0]) if 1.0 <= observation.t <= 1.6 else np.zeros(3)


def test_a_push_past_the_elbow_limit_no_longer_raises_and_the_next_track_runs():
    pytest.importorskip("mujoco")
    from incremp.errors import SafetyError
    from incremp.robots import biorob
    from incremp.teachers.hand import min_jerk

    robot = biorob.biorob("ladder")
    n = 321
    s = min_jerk(np.arange(n) * robot.dt / 2.5)[:, None]
    q0 = robot.hold_positions
    plan = Trajectory(q0 + s * (np.array([0.381, 0.890, 1.70]) - q0), robot.dt)
    res = RefinementLoop(robot, FoldingPush(), max_iterations=3).run([0.0], plan)
    first, second = res.iterations[:2]
    raw = refine(plan.positions, first.tracked.trajectory.positions,
                 first.replayed.trajectory.positions)
    elbow_hi = robot.joint_limits[2, 1]
    assert raw[:, 2].max() > elbow_hi + 0.01  # eq. 1 alone folds the elbow past its limit
    with pytest.raises(SafetyError, match="elbow"):
        robot.track(plan.with_positions(raw))  # which the robot refuses to track
    kept = first.tau_desired_next.positions
    lim = robot.position_limits
    assert np.all(kept >= lim[:, 0]) and np.all(kept <= lim[:, 1])
    assert lim[2, 1] == pytest.approx(elbow_hi - 0.01)  # the robot's margin
    assert first.projection.joints == (2,)
    assert first.projection.max_excess == pytest.approx(raw[:, 2].max() - lim[2, 1])
    assert "elbow limit" in first.projection.describe(robot.joints)
    assert second.tau_desired is first.tau_desired_next and second.tracked is not None
    assert res.stopped_by == "teacher"


def test_the_frankas_position_limits_are_its_safety_limits_margin_included():
    from incremp.robots.franka import JOINT_MARGIN, FrankaRobot, fr3_limits

    robot = FrankaRobot("127.0.0.1")  # nothing connects before the first motion
    lim = fr3_limits()
    np.testing.assert_array_equal(
        robot.position_limits, np.column_stack([lim.position_lower, lim.position_upper])
    )
    wide = fr3_limits(margin=0.0)
    np.testing.assert_allclose(robot.position_limits[:, 1], wide.position_upper - JOINT_MARGIN)
    assert FrankaRobot("127.0.0.1", limits=lim.replace(position_lower=None)).position_limits is None
    assert not robot.connected


@pytest.mark.parametrize(
    ("names", "count"), [(("distance",), "1 number"), (("x", "y"), "2 numbers")]
)
def test_a_context_of_the_wrong_length_is_named_in_the_singular_or_plural(names, count):
    from incremp.teaching.protocols import check_context_bounds

    bounds = [[0.0, 1.0]] * len(names)
    with pytest.raises(ShapeError, match=rf"a context is {count} \[") as err:
        check_context_bounds([0.5] * (len(names) + 1), bounds, names)
    assert str(list(names)) in str(err.value)
