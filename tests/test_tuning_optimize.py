"""Optimizer loop: gradient check, non-finite skip, resume, interrupt, recompiles, line search."""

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
    """A fake problem: L(θ) = Σ (θ - θ*)², with NaN injected at chosen calls.

    ``cliff``: the forward losses (``train_losses``, what a line search sees) jump by 100
    once θ has moved more than ``cliff`` from the start; the gradient never sees it, as
    the pathwise gradient of the closed loop does not see a regime change ahead.
    """

    def __init__(self, nan_calls=(), jump_calls=(), cliff=None):
        self.par = parameterize(paper.GAINS["AVNTSMC"])
        self.start = to_raw(self.par)
        self.target = {k: v + 1.0 for k, v in self.start.items()}
        self.calls, self.nan_calls, self.jump_calls = 0, set(nan_calls), set(jump_calls)
        self.cliff, self.forward_calls = cliff, 0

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

    def distance(self, raw):
        return float(np.sqrt(sum(np.sum((np.asarray(raw[k]) - np.asarray(self.start[k])) ** 2)
                                 for k in raw)))

    def train_losses(self, raws):
        self.forward_calls += 1
        K = next(iter(raws.values())).shape[0]
        out = []
        for j in range(K):
            r = {k: v[j] for k, v in raws.items()}
            f = float(self._vg(r)[0])
            if self.cliff is not None and self.distance(r) > self.cliff:
                f += 100.0
            out.append(f)
        return np.asarray(out)


# Plain Adam steps (no line search): the tests of the step rule itself.
CFG = TuneConfig(steps=10, learning_rate=0.05, schedule="constant", validate_every=2,
                 patience=0, checkpoint_every=2, line_search=0)
LS = CFG._replace(line_search=6)


@pytest.mark.parametrize("cfg", [CFG, LS], ids=["adam", "line_search"])
def test_skip_non_finite_never_applied(cfg):
    ref = tune(Quadratic(), to_raw(Quadratic().par), cfg._replace(steps=3), progress=False)
    prob = Quadratic(nan_calls={2})
    res = tune(prob, to_raw(prob.par), cfg._replace(steps=4), progress=False)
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


@pytest.mark.parametrize("cfg", [CFG, LS], ids=["adam", "line_search"])
def test_resume_equals_uninterrupted(tmp_path, cfg):
    full = tune(Quadratic(), to_raw(Quadratic().par), cfg, progress=False)
    prob = Quadratic()
    part = tune(prob, to_raw(prob.par), cfg, out=tmp_path, callback=_interrupt_at(6),
                progress=False)
    assert part.interrupted
    ck = json.loads((tmp_path / "checkpoint.json").read_text())
    assert ck["iteration"] == 6
    res = tune(Quadratic(), to_raw(prob.par), cfg, out=tmp_path, resume=True, progress=False)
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


def test_line_search_descends_to_the_minimum():
    prob = Quadratic()
    res = tune(prob, to_raw(prob.par), LS._replace(steps=60, validate_every=5), progress=False)
    loss = res.history["loss"]
    assert all(b <= a for a, b in zip(loss, loss[1:], strict=False)), "never accepts a worse θ"
    assert loss[0] == pytest.approx(10.0)  # 10 free scalars, each 1 from its optimum
    assert res.best_validation < 1e-3
    # The trial radius follows the longest accepted length: trials up to 2r = 0.6 first,
    # then, the longest taken, up to 2 · (2 · 0.6) = 2.4.
    acc = [r for r in res.history["radius"] if r > 0]
    assert acc[:2] == pytest.approx([0.6, 2.4])


def test_line_search_stops_at_a_cliff_the_gradient_cannot_see():
    prob = Quadratic(cliff=0.5)
    res = tune(prob, to_raw(prob.par), LS._replace(steps=40), progress=False)
    assert prob.distance(res.raw) <= 0.5  # never steps over the cliff
    assert res.history["stop"].startswith("line search")
    loss = res.history["loss"]
    assert all(b <= a for a, b in zip(loss, loss[1:], strict=False))
    # The best point short of the cliff: ||θ - θ0|| close to 0.5 along the descent direction.
    assert prob.distance(res.raw) > 0.4


def test_failed_line_search_reuses_the_gradient_and_resets_adam():
    prob = Quadratic(cliff=0.0)  # every trial step is worse: θ cannot move
    raw0 = to_raw(prob.par)
    res = tune(prob, raw0, LS._replace(steps=10), progress=False)
    # Radius 0.3 -> 0.3/16/2 -> below min_radius: two iterations, one gradient evaluation.
    assert res.history["rejected"] == [1, 1]
    assert prob.calls == 1 and prob.forward_calls == 2
    assert res.history["stop"].startswith("line search")
    for k in raw0:
        np.testing.assert_array_equal(np.asarray(res.raw[k]), np.asarray(raw0[k]))


def test_line_search_config_is_checked():
    with pytest.raises(ValueError, match="line_search"):
        tune(Quadratic(), to_raw(Quadratic().par), LS._replace(line_search=1), progress=False)
    with pytest.raises(ValueError, match="min_radius"):
        tune(Quadratic(), to_raw(Quadratic().par), LS._replace(min_radius=1.0), progress=False)


def test_resume_refuses_a_checkpoint_of_the_other_step_rule(tmp_path):
    tune(Quadratic(), to_raw(Quadratic().par), CFG._replace(steps=2), out=tmp_path,
         progress=False)
    with pytest.raises(ValueError, match="line_search"):
        tune(Quadratic(), to_raw(Quadratic().par), LS, out=tmp_path, resume=True, progress=False)


def test_random_search_scores_the_start_and_only_accepts_improvements():
    from tuning.baseline import random_search

    prob = Quadratic()
    res = random_search(prob, to_raw(prob.par), 0.5, population=4, seed=3, progress=False)
    h = res["train"], res["history"]["train"]
    assert h[1][0] == pytest.approx(10.0)  # the start itself, scored in the first round
    assert all(b < a for a, b in zip(h[1], h[1][1:], strict=False))
    assert h[0] == h[1][-1] and res["evaluations"] % 4 == 0
    assert res["validation"] == pytest.approx(float(prob._vg(res["raw"])[0]))
    with pytest.raises(ValueError, match="population"):
        random_search(prob, to_raw(prob.par), 0.1, population=0, progress=False)


@pytest.fixture(scope="module")
def saturated_problem():
    """Widened paper gains (ς × 243) on a 0.05 s window in which joint 1 saturates."""
    sc = get_scenario("arm")
    g = sc.gains["AVNTSMC"]._replace(varsigma=jnp.full(2, 0.243))
    unc = default_uncertainty(sc)
    tr = sample_realizations(unc, jax.random.key(0), 1, sc)
    from tuning.objective import Weights

    def make(**gradient):
        return TuningProblem(sc, parameterize(g), tr, tr, weights=Weights(settle_time=0.0),
                             train_horizon=0.05, validate_horizon=0.05,
                             gradient=GradientOptions(**gradient))

    return make


def test_default_gradient_is_exact_where_the_torque_saturates(saturated_problem):
    pb = saturated_problem()  # the defaults: exact saturation gradient, grad_eps = 0
    raw = to_raw(pb.par)
    sat = pb.metrics(pb.par.template, pb.train, "train").saturated_fraction
    assert float(np.mean(np.max(sat, axis=-1))) > 0.05  # joint 1 saturates
    rows = gradient_check(pb, raw, h=1e-5, verbose=False)
    big = [r for r in rows if abs(r["finite_difference"]) > 1e-4]
    assert len(big) >= 5
    assert max(r["rel_error"] for r in big) < 1e-3
    # The straight-through surrogate is an option, not the default, for this reason:
    st = saturated_problem(saturation="straight_through")
    g_st = st.value_and_grad(raw).grad
    err = [abs(float(np.asarray(g_st[r["name"]])[tuple(r["index"])]) - r["finite_difference"])
           / abs(r["finite_difference"]) for r in big]
    assert max(err) > 0.1
