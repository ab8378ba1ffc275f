"""Speed of the math core with the process's default BLAS threads and with one, side by side.

Run it as a user runs the library, in a plain ``python`` process WITHOUT ``OPENBLAS_NUM_THREADS``
set: ``PYTHONPATH=src .venv/bin/python benchmarks/core.py`` (``--quick`` for fewer repeats). Each
figure is measured with OpenBLAS at its default thread count (one per core) and, right after,
inside ``threadpoolctl.threadpool_limits(1)``; the row ends with the 1-minute load average when
it was taken. Every timing reports two clocks, as ``median [min-max]`` over ``repeat`` runs
(each the mean of at least ``number`` calls and at least 10 ms), in microseconds:

* ``wall`` (``time.perf_counter``): what a user waits; on a shared machine it also measures the
  other jobs;
* ``cpu`` (``time.thread_time``): CPU time of the calling thread. Not ``time.process_time``:
  OpenBLAS workers woken by a threaded call (a peer's 140 x 140 product, the 10k-context batch)
  spin for up to ~0.1 s after it, and that spin is CPU time of the process, which a figure
  measured next was charged with (the default-threads column doubled). The library's figures
  here make no threaded BLAS call (every product is below OpenBLAS's threading thresholds), so
  their calling-thread CPU is all their CPU; for a threaded peer (movement_primitives' and
  gmr's 140 x 140 products, the 10k batch) it leaves out the workers' share: compare those by
  wall time.

Ratios are paired: the two sides are timed back to back in each of ``3 * repeat`` runs and the
row gives ``median [min-max]`` of the per-run ratios, so that load swings between runs cancel:
``x cold / numpy floor`` (lower is better) and ``x mp / via point`` (higher is better), each by
wall and by CPU time.

For each (n_dims, n_basis, n_context) a ContextualProMP is fitted to 30 demonstrations of 100
steps; then:

* ``predict mean`` / ``mean+std``: ``model.predict(c, 100)`` with the cache warm;
* ``cold mean`` / ``cold predict``: the mean (mean + std) on the first call after an update
  (``clear_cache()``, as every update does; the basis-space statistics ``partial_fit`` and
  ``remove`` keep current stay, as after a real update); ``cold predict, prior``: the same for
  a model with a prior (as every ``incremp.suite`` model has); ``cold, rebuilt``: the same
  after a change that drops them (a merge, prior change or load), which makes them anew;
* ``numpy floor`` / ``(mean)``: the issue's one matmul per cached term on preallocated operands
  (:func:`floor`): ``Psi @ mu_w``, ``Psi @ K`` and for the std the batched ``Psi @ Sigma_dd``;
* ``partial_fit``: one 100-step demonstration (eq. 4, eqs. 18-20 and the update of the kept
  basis-space statistics); ``fit + predict``: it and the next ``predict`` (mean + std), one
  teaching step; ``accept``: ``copy()`` + ``partial_fit`` + ``predict``, as the teaching
  session applies an accepted demonstration to a copy of the model (with a prior);
* ``via point``: ``ProMP.condition([ViaPoint])`` + the conditioned mean trajectory, against
  movement_primitives' ``condition_position`` (which forms the posterior mean and covariance)
  on the same weight distribution; ``via point + cov``: ours plus the posterior weight
  covariance (formed on first access);
* ``10k contexts``: ``predict(C, 100).mean`` for 10,000 contexts (BLAS threads help here; the
  library leaves them on);
* ``gmr condition``: ``gmr.MVN(mean, cov).condition(context_indices, c)`` (weights only).

A second table compares ways of doing the 142 x 142 rank-1 update itself: the serial ``dgemm``
of inner dimension 1 the library uses, BLAS ``dger`` as is, ``dger`` inside the library's
threadpoolctl guard, and a BLAS-free numpy update (``np.multiply.outer`` into a preallocated
buffer). Last, the memory of a fitted (7, 20, 2) model with its caches after
predicting at 9 step counts.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable

import numpy as np
from scipy.linalg import blas
from threadpoolctl import threadpool_info, threadpool_limits

from incremp import ContextualProMP
from incremp.core import threads
from incremp.core.promp import ProMP, ViaPoint
from incremp.core.running import _rank1

CONFIGS = [(7, 20, 2), (30, 20, 2)]
N_STEPS = 100
Stat = tuple[float, float, float]


def calls(fn: Callable[[], object], number: int, span: float = 0.01) -> int:
    """At least ``number`` calls, and enough for a run of about ``span`` seconds."""
    t0 = time.perf_counter()
    for _ in range(3):
        fn()
    per_call = max((time.perf_counter() - t0) / 3, 1e-9)
    return max(number, int(span / per_call) + 1)


def timed(fn: Callable[[], object], number: int) -> tuple[float, float]:
    """``(wall, cpu)`` seconds per call of ``number`` calls; cpu is the calling thread's."""
    w0, c0 = time.perf_counter(), time.thread_time()
    for _ in range(number):
        fn()
    return (time.perf_counter() - w0) / number, (time.thread_time() - c0) / number


def spread(values: list[float]) -> Stat:
    return statistics.median(values), min(values), max(values)


def measure(fn: Callable[[], object], number: int, repeat: int) -> tuple[Stat, Stat]:
    """``(wall, cpu)``, each ``(median, min, max)`` seconds per call over ``repeat`` runs."""
    number = calls(fn, number)  # (also the warm-up)
    runs = [timed(fn, number) for _ in range(repeat)]
    return spread([w for w, _ in runs]), spread([c for _, c in runs])


def paired(
    a: Callable[[], object], b: Callable[[], object], na: int, nb: int, repeat: int
) -> tuple[Stat, Stat]:
    """Per-run ratios ``time(b) / time(a)`` (wall, cpu), ``a`` and ``b`` timed back to back.

    ``na`` / ``nb`` calls a side per run. Pairing cancels most of the load swings that move both.
    """
    na, nb = calls(a, na), calls(b, nb)
    walls, cpus = [], []
    for _ in range(repeat):
        wa, ca = timed(a, na)
        wb, cb = timed(b, nb)
        walls.append(wb / wa)
        cpus.append(cb / ca)
    return spread(walls), spread(cpus)


def demos(n_dims: int, n_context: int, rng: np.random.Generator, n: int = 30):
    z = np.linspace(0, 1, N_STEPS)
    trajs, contexts = [], []
    for _ in range(n):
        c = rng.uniform(-1, 1, n_context)
        freq = 1 + rng.uniform(0, 1, n_dims)
        tau = np.sin(2 * np.pi * np.outer(z, freq)) * c[0] + np.outer(z, np.ones(n_dims)) * c[-1]
        trajs.append(tau + 0.01 * rng.standard_normal(tau.shape))
        contexts.append(c)
    return trajs, np.array(contexts)


def floor(model: ContextualProMP, n_steps: int, *, std: bool = True) -> Callable[[], object]:
    """One matmul per cached term on preallocated operands of the right shapes.

    ``Psi @ mu_w`` (T x N x D), ``Psi @ K`` (T x N x C D) and, for the std, the batched
    ``Psi @ Sigma_dd`` (D x T x N x N) whose row sums with ``Psi`` are the variances.
    """
    psi = model.promp.basis_matrix(n_steps)
    d, n, c = model.n_dims, model.n_basis, model.n_context
    rng = np.random.default_rng(0)
    mw, kt, blocks = rng.random((n, d)), rng.random((n, c * d)), rng.random((d, n, n))
    out1, out2, out3 = np.empty((n_steps, d)), np.empty((n_steps, c * d)), np.empty((d, n_steps, n))

    def run():
        np.matmul(psi, mw, out=out1)
        np.matmul(psi, kt, out=out2)
        if std:
            np.matmul(psi, blocks, out=out3)

    return run


Figure = Callable[[], tuple[Stat, Stat]]


def model_figures(model, trajs, contexts, number: int, repeat: int) -> dict[str, Figure]:
    """The ContextualProMP rows: predictions warm and cold against the numpy floor, updates."""
    c = contexts[3] + 0.01
    few = max(number // 10, 5)

    def both(m=model):
        d = m.predict(c, N_STEPS)
        return d.mean, d.std

    def cold_mean():
        return model.clear_cache().predict(c, N_STEPS).mean

    def cold():
        return both(model.clear_cache())

    def rebuilt():  # what a merge / prior change / load leaves: no kept statistics
        model._kept = None
        return both(model.clear_cache())

    # the same model with a prior, taught the same demonstrations (as incremp.suite makes them)
    with_prior = ContextualProMP(model.n_dims, model.n_context, n_basis=model.n_basis)
    with_prior.set_prior(weight_std=1.0, context_std=1.0, strength=0.5).fit(trajs, contexts)
    with_prior.predict(c, N_STEPS).std  # noqa: B018 - its kept statistics

    def cold_prior():
        return both(with_prior.clear_cache())

    held = [with_prior.copy()]

    def accept():  # TeachingSession: copy-on-accept, one demonstration, the next prediction
        new = held[0].copy().partial_fit(tau, ctx)
        held[0] = new
        return both(new)

    floor_mean, floor_all = floor(model, N_STEPS, std=False), floor(model, N_STEPS)
    learner = model.copy()
    learner.predict(c, N_STEPS).std  # noqa: B018 - the kept statistics, as in the teaching loop
    tau, ctx = trajs[0], contexts[0]
    batch = np.random.default_rng(1).uniform(-1, 1, (10_000, model.n_context))
    runs = 3 * repeat
    return {
        "predict mean": lambda: measure(lambda: model.predict(c, N_STEPS).mean, number, repeat),
        "predict mean+std": lambda: measure(both, number, repeat),
        "cold mean": lambda: measure(cold_mean, few, repeat),
        "numpy floor (mean)": lambda: measure(floor_mean, number, repeat),
        "x cold mean / floor": lambda: paired(floor_mean, cold_mean, few, few, runs),
        "cold predict": lambda: measure(cold, few, repeat),
        "numpy floor": lambda: measure(floor_all, number, repeat),
        "x cold / numpy floor": lambda: paired(floor_all, cold, few, few, runs),
        "cold predict, prior": lambda: measure(cold_prior, few, repeat),
        "x cold prior / floor": lambda: paired(floor_all, cold_prior, few, few, runs),
        "cold, rebuilt": lambda: measure(rebuilt, few, repeat),
        "x rebuilt / numpy floor": lambda: paired(floor_all, rebuilt, few, few, runs),
        "partial_fit": lambda: measure(lambda: learner.partial_fit(tau, ctx), number, repeat),
        "fit + predict": lambda: measure(lambda: both(learner.partial_fit(tau, ctx)), few, repeat),
        "accept, prior": lambda: measure(accept, few, repeat),
        "10k contexts": lambda: measure(lambda: model.predict(batch, N_STEPS).mean, 2, repeat),
    }


def peer_figures(model, trajs, number: int, repeat: int) -> dict[str, Figure]:
    """Via points against movement_primitives, and predict's conditioning against gmr's."""
    import gmr
    from movement_primitives.promp import ProMP as MpProMP

    few = max(number // 10, 5)
    promp = ProMP(model.n_dims, model.n_basis).fit(trajs)
    vp = ViaPoint.position(0.5, trajs[1][50], noise_var=1e-4)
    mp = MpProMP(promp.n_dims, promp.n_basis)
    g = promp.weight_distribution()
    mp.from_weight_distribution(np.array(g.mean), np.array(g.cov))
    y_cov = np.diag(np.asarray(vp.noise_var))

    def theirs():
        return mp.condition_position(vp.value, y_cov=y_cov, t=0.5)

    def ours():
        return promp.trajectory(promp.condition([vp]).mean, N_STEPS)

    def ours_cov():
        return promp.condition([vp]).cov

    theirs_few = max(2, few // 8)  # about as long a run as ours
    mvn = gmr.MVN(mean=model.mean_, covariance=model.cov_)
    idx = np.arange(model.n_weights, model.dim)
    c = np.zeros(model.n_context)
    runs = 3 * repeat
    return {
        "via point": lambda: measure(ours, few, repeat),
        "via point + cov": lambda: measure(ours_cov, few, repeat),
        "mp condition_position": lambda: measure(theirs, theirs_few, repeat),
        "x mp / via point": lambda: paired(ours, theirs, few, theirs_few, runs),
        "x mp / via point + cov": lambda: paired(ours_cov, theirs, few, theirs_few, runs),
        "gmr condition": lambda: measure(lambda: mvn.condition(idx, c), few, repeat),
    }


def run_rows(rows: dict[str, Figure]) -> dict[str, tuple]:
    """Each figure with the default threads, then with one, and the load average; printed."""
    out = {}
    for name, figure in rows.items():
        default = figure()
        with threadpool_limits(1):
            one = figure()
        load = os.getloadavg()[0]
        out[name] = (default, one)
        cells = "".join(fmt(name, v) for v in (*default, *one))
        print(f"  {name:<24}{cells}  {load:5.1f}", flush=True)
    return out


def rank1_table(number: int, repeat: int) -> dict[str, Figure]:
    d = 142
    rng = np.random.default_rng(1)
    s = rng.standard_normal((d, d))
    s = s @ s.T
    v = rng.standard_normal(d)
    tmp = np.empty((d, d))

    def dger():
        blas.dger(1e-9, v, v, a=s.T, overwrite_a=True)

    def guarded():
        with threads.single_threaded():
            blas.dger(1e-9, v, v, a=s.T, overwrite_a=True)

    def numpy_free():
        np.multiply.outer(1e-9 * v, v, out=tmp)
        np.add(s, tmp, out=s)

    def serial_gemm():  # what the library does (incremp.core.running._rank1)
        _rank1(s, 1e-9, v)

    return {
        "dgemm k=1 (library)": lambda: measure(serial_gemm, number, repeat),
        "dger (BLAS as is)": lambda: measure(dger, number, repeat),
        "dger in the guard": lambda: measure(guarded, number, repeat),
        "numpy, BLAS-free": lambda: measure(numpy_free, number, repeat),
    }


def model_bytes(obj, seen=None) -> int:
    """Bytes of every numpy array reachable from ``obj`` (each buffer counted once)."""
    seen = set() if seen is None else seen
    if id(obj) in seen:
        return 0
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        base = obj
        while isinstance(base.base, np.ndarray):
            base = base.base
        if id(base) in seen and base is not obj:
            return 0
        seen.add(id(base))
        return base.nbytes
    if isinstance(obj, dict):
        return sum(model_bytes(v, seen) for v in obj.values())
    if isinstance(obj, list | tuple | set):
        return sum(model_bytes(v, seen) for v in obj)
    total = 0
    for name in getattr(type(obj), "__slots__", ()):
        total += model_bytes(getattr(obj, name, None), seen)
    if hasattr(obj, "__dict__") and not isinstance(obj, type):
        total += model_bytes(vars(obj), seen)
    return total


def fmt(name: str, v: Stat) -> str:
    """``median [min-max]``: microseconds, or a ratio for the ``x ...`` entries (20 wide)."""
    if name.startswith("x "):
        return f"{v[0]:6.1f}x [{v[1]:.1f}-{v[2]:.1f}]".rjust(20)
    lo, mid, hi = (x * 1e6 for x in (v[1], v[0], v[2]))
    digits = 0 if mid >= 1000 else 1
    return f"{mid:.{digits}f} [{lo:.{digits}f}-{hi:.{digits}f}]".rjust(20)


def summary(r: dict[str, tuple], column: int) -> str:
    """The paired ratios of one thread setting (0: default, 1: one thread), wall and CPU."""

    def ratio(name: str) -> str:
        wall, cpu = r[name][column]
        return f"{wall[0]:.1f}x wall / {cpu[0]:.1f}x cpu"

    gmr = r["gmr condition"][column][1][0] / r["predict mean"][column][1][0]
    return (
        f"cold / numpy floor {ratio('x cold / numpy floor')} (mean + std), "
        f"{ratio('x cold prior / floor')} (with a prior), {ratio('x cold mean / floor')} (mean),"
        f" {ratio('x rebuilt / numpy floor')} (rebuilt);"
        f" via point {ratio('x mp / via point')} faster than movement_primitives "
        f"({ratio('x mp / via point + cov')} with the covariance); predict {gmr:.0f}x faster "
        "than gmr (cpu)"
    )


HEAD = (
    f"  {'figure':<24}"
    + "".join(h.rjust(20) for h in ("default wall", "default cpu", "1 thread wall", "1 thread cpu"))
    + "   load"
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats")
    args = parser.parse_args()
    number, repeat = (200, 5) if args.quick else (1000, 7)
    blas_libs = [(i["filepath"].split("/")[-1], i["num_threads"]) for i in threadpool_info()]
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}, "
        f"{os.cpu_count()} cpus; OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}; "
        f"OPENBLAS_CORETYPE={os.environ.get('OPENBLAS_CORETYPE')}; load average at start "
        f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}"
    )
    print(f"BLAS libraries (threads by default): {blas_libs}")
    print(
        f"times: median [min-max] of {repeat} runs, microseconds per call, wall clock and CPU of"
        f" the calling thread (module docstring); x ratios: per-run ratios of {3 * repeat} runs"
        f" with the two sides back to back; load: 1-minute load average after the row;"
        f" n_steps = {N_STEPS}"
    )
    for config in CONFIGS:
        n_dims, n_basis, n_context = config
        rng = np.random.default_rng(0)
        trajs, contexts = demos(n_dims, n_context, rng)
        model = ContextualProMP(n_dims, n_context, n_basis=n_basis).fit(trajs, contexts)
        print(f"\n(n_dims, n_basis, n_context) = {config}")
        print(HEAD)
        r = run_rows(model_figures(model, trajs, contexts, number, repeat))
        r.update(run_rows(peer_figures(model, trajs, number, repeat)))
        for column, label in enumerate(("default", "1 thread")):
            print(f"  {label:>9}: {summary(r, column)}")
    print("\nrank-1 update of a 142 x 142 scatter (eqs. 18-19)")
    print(HEAD)
    run_rows(rank1_table(number, repeat))
    model = ContextualProMP(7, 2, n_basis=20).fit(*demos(7, 2, np.random.default_rng(0)))
    for n_steps in (20, 50, 75, 100, 150, 200, 250, 300, 500):
        d = model.predict(np.zeros(2), n_steps)
        d.mean, d.std  # noqa: B018
    kb = model_bytes(model) / 1e3
    print(f"\nmemory of a fitted (7, 20, 2) model after predicting at 9 step counts: {kb:.0f} kB")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
