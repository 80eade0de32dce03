"""Optimizer loop: gradient check, skip on non-finite, resume, interrupt, no recompile."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tuning.gradcheck import gradient_check
from tuning.optimize import TuneConfig, tune
from tuning.parameterization import parameterize, to_raw
from tuning.problem import GradientOptions, StepValue, TuningProblem
from vntsmc_jax import default_uncertainty, get_scenario, load_gains, paper, sample_realizations


class Quadratic:
    """A fake problem: L(θ) = Σ (θ - θ*)², with NaN injected at chosen calls."""

    def __init__(self, nan_calls=(), jump_calls=()):
        self.par = parameterize(paper.GAINS["AVNTSMC"])
        self.target = {k: v + 1.0 for k, v in to_raw(self.par).items()}
        self.calls, self.nan_calls, self.jump_calls = 0, set(nan_calls), set(jump_calls)

        def vg(raw):
            loss = sum(jnp.sum((raw[k] - self.target[k]) ** 2) for k in raw)
            grad = {k: 2 * (raw[k] - self.target[k]) for k in raw}
            return loss, grad

        self._vg = jax.jit(vg)

    def value_and_grad(self, raw):
        self.calls += 1
        loss, grad = self._vg(raw)
        if self.calls in self.nan_calls:
            grad = {k: v * jnp.nan for k, v in grad.items()}
        if self.calls in self.jump_calls:
            loss = 10.0 * loss + 1.0  # a cliff in the training loss only
        return StepValue(loss, {"tracking": loss}, grad, jnp.asarray(1))

    def raw_objective(self, raw):
        v = float(self._vg(raw)[0])
        return v, {"tracking": v}, None


CFG = TuneConfig(steps=10, learning_rate=0.05, schedule="constant", validate_every=2,
                 patience=0, checkpoint_every=2)


def test_skip_non_finite_never_applied():
    ref = tune(Quadratic(), to_raw(Quadratic().par), CFG._replace(steps=3), progress=False)
    prob = Quadratic(nan_calls={2})
    res = tune(prob, to_raw(prob.par), CFG._replace(steps=4), progress=False)
    assert res.skipped == 1 and res.history["skipped"] == [0, 1, 0, 0]
    # 4 iterations with one skipped = 3 applied updates: same θ as the clean 3-step run.
    for k in ref.raw:
        np.testing.assert_allclose(np.asarray(res.raw[k]), np.asarray(ref.raw[k]), rtol=1e-12)
    assert all(np.all(np.isfinite(np.asarray(v))) for v in res.raw.values())


def _interrupt_at(iteration):
    """A tune callback that raises KeyboardInterrupt (Ctrl-C) at ``iteration``."""

    def stop(i, rec):
        del rec
        if i == iteration:
            raise KeyboardInterrupt

    return stop


def test_resume_equals_uninterrupted(tmp_path):
    full = tune(Quadratic(), to_raw(Quadratic().par), CFG, progress=False)
    prob = Quadratic()
    part = tune(prob, to_raw(prob.par), CFG, out=tmp_path, callback=_interrupt_at(6),
                progress=False)
    assert part.interrupted
    ck = json.loads((tmp_path / "checkpoint.json").read_text())
    assert ck["iteration"] == 6
    res = tune(Quadratic(), to_raw(prob.par), CFG, out=tmp_path, resume=True, progress=False)
    assert res.history["iteration"] == list(range(1, 11))
    for k in full.raw:
        np.testing.assert_allclose(np.asarray(res.raw[k]), np.asarray(full.raw[k]), rtol=1e-12)
    assert res.best_validation == pytest.approx(full.best_validation, rel=1e-12)


def test_interrupt_writes_best_gains(tmp_path):
    prob = Quadratic()
    res = tune(prob, to_raw(prob.par), CFG, out=tmp_path, callback=_interrupt_at(3),
               progress=False)
    assert res.interrupted
    g = load_gains(tmp_path / "best_gains.json", n=2)
    best = res.history["val_loss"]
    assert res.best_validation == min(best) and math.isfinite(res.best_validation)
    np.testing.assert_allclose(np.asarray(g.lam), np.exp(np.asarray(res.raw["lam"])), rtol=1e-12)


def test_resume_without_checkpoint_is_clear(tmp_path):
    with pytest.raises(FileNotFoundError, match="checkpoint"):
        tune(Quadratic(), to_raw(Quadratic().par), CFG, out=tmp_path, resume=True,
             progress=False)


@pytest.fixture(scope="module")
def small_problem():
    sc = get_scenario("arm")
    g = sc.gains["AVNTSMC"]._replace(varsigma=jnp.full(2, 0.05))
    par = parameterize(g)
    unc = default_uncertainty(sc)
    tr = sample_realizations(unc, jax.random.key(0), 2, sc)
    va = sample_realizations(unc, jax.random.key(1), 2, sc)
    from tuning.objective import Weights

    return TuningProblem(sc, par, tr, va, weights=Weights(settle_time=0.0),
                         train_horizon=0.04, validate_horizon=0.04,
                         gradient=GradientOptions(truncate=0, grad_eps=0.0, saturation="exact"))


def test_gradient_matches_central_differences(small_problem):
    rows = gradient_check(small_problem, to_raw(small_problem.par), h=1e-5, verbose=False)
    assert len(rows) == 10
    big = [r for r in rows if abs(r["finite_difference"]) > 1e-6]
    assert big, "the check must exercise non-trivial derivatives"
    for r in big:
        assert r["rel_error"] < 1e-4, r


def test_no_recompile_after_first_iteration(small_problem):
    res = tune(small_problem, to_raw(small_problem.par),
               TuneConfig(steps=3, validate_every=1, patience=0), progress=False)
    assert res.compiles == 1
    assert len(res.history["loss"]) == 3


def test_budget_stop_validates_the_last_iterate():
    # Zero budget: one iteration, then stop; that iterate is validated (validate_every=2
    # would otherwise skip it) and, on this convex quadratic, it beats the start.
    res = tune(Quadratic(), to_raw(Quadratic().par), CFG._replace(budget_seconds=0.0),
               progress=False)
    assert res.history["iteration"] == [1]
    assert res.history["val_iteration"] == [0, 1]
    assert res.history["val_loss"][1] < res.history["val_loss"][0]
    assert res.best_validation == res.history["val_loss"][1]


def test_step_after_a_loss_jump_is_undone_and_halved(tmp_path):
    from tuning.parameterization import raw_from_json

    clean = Quadratic()
    cfg = CFG._replace(steps=2, validate_every=1, checkpoint_every=1)
    tune(clean, to_raw(clean.par), cfg._replace(steps=1), out=tmp_path / "a", progress=False)
    tune(Quadratic(), to_raw(clean.par), cfg, out=tmp_path / "b", progress=False)
    raw1 = raw_from_json(clean.par, json.loads((tmp_path / "a/checkpoint.json").read_text())["raw"])
    raw2 = raw_from_json(clean.par, json.loads((tmp_path / "b/checkpoint.json").read_text())["raw"])
    prob = Quadratic(jump_calls={3})
    res = tune(prob, to_raw(prob.par), cfg._replace(steps=3), out=tmp_path / "c", progress=False)
    assert res.history["rejected"] == [0, 0, 1]
    got = raw_from_json(prob.par, json.loads((tmp_path / "c/checkpoint.json").read_text())["raw"])
    # Back to θ_1, then half of the same Adam update θ_2 - θ_1.
    for k in raw1:
        mid = 0.5 * (np.asarray(raw1[k]) + np.asarray(raw2[k]))
        np.testing.assert_allclose(np.asarray(got[k]), mid, rtol=1e-12)
