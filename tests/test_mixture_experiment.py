"""`incremp reproduce multimodal`: the single Gaussian against the mixture on the obstacle task.

The criteria are recomputed here from the per-context numbers of results.json (success, contact
and via-point flags of each held-out context, component labels of each taught one), the
experiment's own rates and ``checks`` are compared with them, and broken code (``alpha = 0``, a
model that ignores the context) is shown to fail them.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from incremp.core.mixture import ContextualMixture
from incremp.experiments import multimodal
from mutants import MUTANTS


def test_held_out_grid_is_off_the_boundary_and_balanced():
    c = multimodal.held_out_contexts()
    h = c.mean(axis=1)
    assert c.shape == (60, 2)
    assert np.all(np.abs(h) > 0)
    assert np.sum(h > 0) == np.sum(h < 0) == 30
    assert np.sum(np.abs(h) < multimodal.BOUNDARY_BAND) == 6


def test_models_share_the_prior():
    from incremp.robots.particle import Particle

    robot = Particle()
    single = multimodal.make_model("single", robot)
    mix = multimodal.make_model("mixture", robot)
    c = np.array([2.0, -1.0])
    np.testing.assert_array_equal(mix.predict(c, 50).mean, single.predict(c, 50).mean)
    with pytest.raises(ValueError, match="valid"):
        multimodal.make_model("gp", robot)


def test_every_part_of_a_seed_is_assembled_by_the_suite(monkeypatch):
    """Teaching, the held-out persons and the one-mode control come from ``incremp.suite``."""
    from incremp import suite

    made, load, teacher = [], suite.load, suite.teacher

    def spy_load(name, **kw):
        made.append(("load", name, kw.get("model")))
        return load(name, **kw)

    def spy_teacher(name, rng, **kw):
        made.append(("teacher", name, tuple(rng.bit_generator.seed_seq.entropy)))
        return teacher(name, rng, **kw)

    monkeypatch.setattr(suite, "load", spy_load)
    monkeypatch.setattr(suite, "teacher", spy_teacher)
    monkeypatch.setattr(multimodal, "N_TRAIN", 2)  # a short seed: the parts, not the claims
    monkeypatch.setattr(multimodal, "N_ONE_MODE", 1)
    monkeypatch.setattr(multimodal, "HEIGHTS", np.array([-2.0, 2.0]))
    monkeypatch.setattr(multimodal, "RISES", (0.0,))
    multimodal.run_seed(5)
    loads = [m for m in made if m[0] == "load"]
    assert loads == [("load", "obstacle", None), ("load", "obstacle", "single"),
                     ("load", "obstacle", "mixture")]
    persons = [m[1:] for m in made if m[0] == "teacher"]
    scenario = [("obstacle", (5, 1))]  # the person suite.load assembles (teaches each model)
    held_out = [("obstacle", (5, 2, k)) for k in range(2)]  # one per held-out context
    one_mode = [("particle", (5, 4))] * 2  # the keyboard person, one per model
    assert persons == scenario + scenario + held_out + scenario + held_out + one_mode


def test_the_suites_person_is_the_scenarios():
    """``suite.teacher`` with the scenario's seed is the person ``suite.load`` assembles."""
    from incremp import suite

    for name in ("particle", "obstacle"):
        assembled = suite.load(name, seed=7).teacher
        alone = suite.teacher(name, np.random.default_rng([7, 1]))
        assert type(alone) is type(assembled) and alone.describe() == assembled.describe()
        assert alone.rng.random() == assembled.rng.random()
    with pytest.raises(KeyError, match="ladder"):
        suite.teacher("ladder", np.random.default_rng(0))


#: The claims (beyond the paper, Sec. V; bars from the issue, measured values in
#: docs/mixture.md), recomputed from the per-context numbers of results.json:
#: a held-out context is at the boundary when |h| < 0.5, within the near band when |h| < 1.5,
#: h = (y1 + y2) / 2 the obstacle's height;
AT_BOUNDARY, NEAR_BAND = 0.5, 1.5
#: the single Gaussian averages the two sides: <= 10 % success within the near band (measured 0);
SINGLE_NEAR_MAX = 0.10
#: the mixture: >= 90 % success away from the boundary (measured 100 %), on every seed;
MIXTURE_AWAY_MIN = 0.90
#: one component per side: >= 95 % of the taught contexts in a component of their own side;
PURITY_MIN = 0.95
#: the one-mode control: one component, the single Gaussian's predictions to 1e-9.
ONE_MODE_DIFF = 1e-9


def _purity(labels, sides) -> float:
    labels, sides = np.asarray(labels), np.asarray(sides)
    good = sum(max(np.sum(sides[labels == k] > 0), np.sum(sides[labels == k] < 0))
               for k in np.unique(labels))
    return good / len(labels)


def paper_criteria(results) -> dict[str, bool]:
    """The criteria recomputed from the per-seed, per-context numbers (not from ``checks``)."""
    runs = results["runs"]
    h = np.abs(np.mean(results["held_out_contexts"], axis=1))
    away, near = h >= AT_BOUNDARY, h < NEAR_BAND
    ok = {kind: np.array([r[kind]["success"] for r in runs]) for kind in ("single", "mixture")}
    refine = {kind: np.mean([r[kind]["refinements"] for r in runs]) for kind in ok}
    # the person passes above when the obstacle's centre is below the centre line, else below
    sides = [[-1 if sum(c) > 0 else 1 for c in r["contexts"]] for r in runs]
    one = [r["one_mode"] for r in runs]
    return {
        "single Gaussian: <= 10 % success near the boundary": bool(
            ok["single"][:, near].mean() <= SINGLE_NEAR_MAX
        ),
        "mixture: >= 90 % success away from the boundary (every seed)": bool(
            np.all(ok["mixture"][:, away].mean(axis=1) >= MIXTURE_AWAY_MIN)
        ),
        "mixture: one component per side (purity >= 95 %, every seed)": all(
            _purity(r["mixture"]["labels"], s) >= PURITY_MIN
            for r, s in zip(runs, sides, strict=True)
        ),
        "mixture: fewer held-out refinements than the single Gaussian": bool(
            refine["mixture"] < refine["single"]
        ),
        "one-mode task: one component, the single Gaussian's predictions": all(
            max(o["n_components"]) == 1 and max(o["max_prediction_difference"]) <= ONE_MODE_DIFF
            for o in one
        ),
    }


def reported_numbers_agree(results) -> None:
    """The experiment's flags, rates and checks say what the raw numbers say."""
    runs = results["runs"]
    h = np.abs(np.mean(results["held_out_contexts"], axis=1))
    for r in runs:
        for kind in ("single", "mixture"):
            ok, via, hit = (np.array(r[kind][k]) for k in ("success", "via_met", "collides"))
            np.testing.assert_array_equal(ok, via & ~hit)  # success: via points met, no contact
        sides = [-1 if sum(c) > 0 else 1 for c in r["contexts"]]
        assert r["mixture"]["purity"] == pytest.approx(_purity(r["mixture"]["labels"], sides))
        assert r["mixture"]["n_components"] == len(set(r["mixture"]["labels"]))
    s, m = results["summary"]["single"], results["summary"]["mixture"]
    for kind, summ in (("single", s), ("mixture", m)):
        ok = np.array([r[kind]["success"] for r in runs])
        assert summ["success_within_near_band"] == pytest.approx(ok[:, h < NEAR_BAND].mean())
        assert summ["success_away_from_boundary"] == pytest.approx(ok[:, h >= AT_BOUNDARY].mean())
    crit = paper_criteria(results)
    pooled = np.array([r["mixture"]["success"] for r in runs])[:, h >= AT_BOUNDARY].mean()
    assert results["checks"] == {
        "single Gaussian fails near the boundary: <= 10% success within 1.5 of it":
            crit["single Gaussian: <= 10 % success near the boundary"],
        # pooled over the seeds here; the criterion above asks it of every seed
        "mixture succeeds on >= 90% of held-out contexts away from the boundary (|h| >= 0.5)":
            bool(pooled >= MIXTURE_AWAY_MIN),
        "mixture keeps one component per side (purity >= 95% on every seed)":
            crit["mixture: one component per side (purity >= 95 %, every seed)"],
        "mixture needs fewer held-out refinement iterations than the single Gaussian":
            crit["mixture: fewer held-out refinements than the single Gaussian"],
        "one-mode task: the mixture stays at one component and predicts what the single "
        "Gaussian predicts (max difference <= 1e-9)":
            crit["one-mode task: one component, the single Gaussian's predictions"],
    }


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    """The default seeds on the default executor."""
    out = tmp_path_factory.mktemp("multimodal")
    multimodal.run(out, seed=0, seeds=multimodal.DEFAULT_SEEDS, progress=False)
    return out, json.loads((out / "results.json").read_text())


@pytest.mark.slow
def test_paper_criteria_hold_on_the_default_seeds(reproduced):
    out, res = reproduced
    assert res["seeds"] == list(range(multimodal.DEFAULT_SEEDS)) == [r["seed"] for r in res["runs"]]
    criteria = paper_criteria(res)
    assert all(criteria.values()), criteria
    reported_numbers_agree(res)
    assert res["held_out_contexts"] == multimodal.held_out_contexts().tolist()
    assert (out / "multimodal.png").stat().st_size > 20_000
    mix = ContextualMixture.load(out / "mixture.npz")
    assert mix.n_components_ == 2 and mix.n_samples_ == multimodal.N_TRAIN
    assert mix.labels_.tolist() == res["runs"][0]["mixture"]["labels"]


#: what each broken variant breaks
RED = {
    "alpha=0": "mixture: >= 90 % success away from the boundary (every seed)",
    "model ignores the context": "mixture: >= 90 % success away from the boundary (every seed)",
}


@pytest.mark.slow
@pytest.mark.parametrize("mutant", sorted(MUTANTS))
def test_the_criteria_fail_on_broken_code(mutant, monkeypatch, tmp_path):
    MUTANTS[mutant](monkeypatch)
    res = multimodal.run(tmp_path, seed=0, seeds=1, progress=False, executor="serial")
    criteria = paper_criteria(res)
    assert not criteria[RED[mutant]], criteria
    assert not all(res["checks"].values()), res["checks"]
    reported_numbers_agree(res)


@pytest.mark.slow
def test_cli_reproduce_multimodal_records_into_a_store(tmp_path):
    from incremp.cli import main
    from incremp.store import SkillStore

    store = tmp_path / "skills.db"
    code = main(
        [
            "reproduce",
            "multimodal",
            "--out",
            str(tmp_path / "out"),
            "--no-progress",
            "--seeds",
            "3",
            "--store",
            str(store),
        ]
    )
    assert code == 0
    with SkillStore(store) as s:
        # the first seed only, recorded by this process while the pool ran seeds 1 and 2
        names = {k.name for k in s.skills()}
        assert names == {"multimodal-single-seed0", "multimodal-mixture-seed0"}
        model = s.model("multimodal-mixture-seed0")
        assert isinstance(model, ContextualMixture) and model.n_components_ == 2
        assert len(s.demonstrations("multimodal-mixture-seed0")) == multimodal.N_TRAIN
    saved = ContextualMixture.load(tmp_path / "out" / "mixture.npz")
    for c in multimodal.held_out_contexts()[::7]:
        np.testing.assert_array_equal(model.predict(c, 50).mean, saved.predict(c, 50).mean)
    timings = json.loads((tmp_path / "out" / "timings.json").read_text())
    assert timings["executor"] == "pool"
    assert timings["workers"] == min(2, len(os.sched_getaffinity(0)))
