"""The worst-case attack (tuning.attack): badness, its gradient against central differences,
the three methods on a case with known failing plants, projection, seeds, bad input.

One target (the arm's NTSMC loop, a 1 s horizon, a quarter of the default box) is compiled
once for the module; the paper's NTSMC2 tracks on it, NTSMC3 (same law, other gains: the
same programs) fails on most of its plants.
"""

import math

import numpy as np
import pytest

from tuning.attack import (
    DIVERGED_BADNESS,
    AttackOptions,
    attack_target,
    badness,
    evaluate,
    run_attack,
    sensitivity,
    value_and_grad,
)
import tuning.attack as attack
from vntsmc_jax import Metrics, get_scenario
from vntsmc_jax.uncertainty import default_uncertainty, scale_uncertainty, uncertainty_box

SC = get_scenario("arm")
TRACKS, FAILS = SC.gains["NTSMC2"], SC.gains["NTSMC3"]
OPT = AttackOptions(chunk=4, starts=2, steps=2, screen=4, grad_cost=3.0)


@pytest.fixture(scope="module")
def target():
    box = uncertainty_box(SC, scale=0.25)
    return attack_target(SC, TRACKS, box, horizon=1.0, settle_time=0.5)


def _metrics(worst, diverged):
    worst = np.asarray(worst, float)
    base = {k: np.zeros((len(worst), 2)) for k in Metrics._fields}
    base["max_error_settled"] = np.stack([worst, 0.5 * worst], axis=1)
    base["diverged"] = np.asarray(diverged)
    return Metrics(**base)


def test_badness_is_log_of_worst_error_over_lost_error_and_never_nan():
    m = _metrics([0.05, 0.5, 2.0, np.nan, 1e3, 0.0], [False, False, False, False, True, False])
    b, bad = badness(m, 0.5)
    b = np.asarray(b)
    np.testing.assert_allclose(b[:3], np.log(np.array([0.05, 0.5, 2.0]) / 0.5), rtol=1e-14)
    assert b[1] == 0.0  # at lost_error exactly: not failed (failures() says the same)
    assert b[3] == b[4] == DIVERGED_BADNESS and list(np.asarray(bad)) == [0, 0, 0, 1, 1, 0]
    assert np.isfinite(b[5]) and b[5] < -20


def test_gradient_matches_central_differences(target):
    """∂b/∂z from one batched backward pass against central differences of the forward
    badness, coordinate by coordinate, wherever the badness is smooth at the point.

    The NTSMC law chatters: along the plant's parameters and initial state its badness is
    rough at the 1e-5 scale (central differences with steps 1e-5 and 1e-6 disagree), and no
    derivative is defined there to compare with.  Along the disturbance's coordinates it is
    smooth at the 1e-6 scale: where central differences with steps 1e-6 and 1e-7 agree, the
    gradient must match them; at least four of the coordinates tried must be smooth.
    """
    box = target.box
    rng = np.random.default_rng(3)
    z0 = rng.uniform(-0.5, 0.5, box.dim)
    b, bad, g = value_and_grad(target, TRACKS, np.stack([z0, z0]))
    assert not bad[0] and b[0] < 0 and np.all(np.isfinite(g))
    names = ["k4", "payload", "x1[0]", "sin.amp[0,0]", "sin.amp[0,1]", "sin.phase[0,0]",
             "noise.freq[3,0]", "noise.freq[7,0]", "noise.phase[0,0]", "noise.phase[3,1]",
             "noise.phase[6,1]", "noise.phase[7,1]"]
    smooth = 0
    for name in names:
        u = np.eye(box.dim)[box.index(name)]
        h1, h2 = 1e-6, 1e-7
        f, _ = evaluate(target, TRACKS, np.stack([z0 + h1 * u, z0 - h1 * u, z0 + h2 * u,
                                                  z0 - h2 * u]))
        fd1, fd2 = (f[0] - f[1]) / (2 * h1), (f[2] - f[3]) / (2 * h2)
        if abs(fd1 - fd2) <= 1e-3 * max(abs(fd1), 1e-3):
            smooth += 1
            assert float(g[0] @ u) == pytest.approx(fd2, rel=1e-3, abs=1e-6), name
    assert smooth >= 4


@pytest.mark.parametrize("method", ["gradient", "random", "cmaes"])
def test_each_method_finds_a_known_failing_plant(target, method):
    """NTSMC3 fails on most plants of the box: falsification stops at the first one."""
    r = run_attack(target, FAILS, method, budget_evals=40, seed=1, falsify=True, options=OPT)
    assert r.failed and r.badness > 0 and r.first_failure is not None
    assert r.first_failure <= r.evals <= 40
    assert np.all(np.abs(r.z) <= 1.0)
    b, _ = evaluate(target, FAILS, np.stack([r.z] * OPT.chunk))
    assert b[0] == pytest.approx(r.badness, rel=1e-12)  # the reported plant is that bad


def test_gradient_ascent_stays_in_the_box_spends_its_budget_and_repeats(target):
    """A huge Adam step would leave the box: the projection keeps every iterate inside
    (the evaluator refuses z outside [-1, 1]); same seed, same search."""
    opt = OPT._replace(learning_rate=5.0)
    runs = [run_attack(target, TRACKS, "gradient", budget_evals=30, seed=4, options=opt)
            for _ in range(2)]
    r = runs[0]
    assert r.gradient_rollouts >= 2 * OPT.starts and r.evals == pytest.approx(30)
    assert np.all(np.abs(r.z) <= 1.0)
    assert runs[1].badness == r.badness and runs[1].curve_best == r.curve_best
    np.testing.assert_array_equal(runs[1].z, r.z)
    assert list(r.curve_best) == sorted(r.curve_best)  # the best so far never drops
    other = run_attack(target, TRACKS, "random", budget_evals=8, seed=5, options=opt)
    again = run_attack(target, TRACKS, "random", budget_evals=8, seed=5, options=opt)
    assert other.curve_best == again.curve_best


def test_the_last_update_is_scored_by_a_forward_batch(target):
    """A budget of the screening, one gradient step and two plants: the step's update
    (Adam's first step is lr · g / (|g| + eps), then the box's projection) is what the
    last two evaluations score, not uniform draws."""
    opt = OPT._replace(learning_rate=0.05)
    budget = opt.screen + opt.starts * opt.grad_cost + opt.starts
    r = run_attack(target, TRACKS, "gradient", budget_evals=budget, seed=6, options=opt)
    assert (r.forward_rollouts, r.gradient_rollouts) == (opt.screen + opt.starts, opt.starts)
    screen = np.random.default_rng(6).uniform(-1.0, 1.0, (opt.screen, target.box.dim))
    b0, _ = evaluate(target, TRACKS, screen)
    z0 = screen[np.argsort(-b0, kind="stable")[:opt.starts]]
    _, _, g = value_and_grad(target, TRACKS, z0)
    z1 = np.clip(z0 + opt.learning_rate * g / (np.abs(g) + 1e-8), -1.0, 1.0)  # optax eps
    b1, _ = evaluate(target, TRACKS, np.concatenate([z1, z1]))
    assert r.badness == pytest.approx(max(b0.max(), b1.max()), rel=1e-9, abs=1e-12)
    assert r.curve_best[-1] == pytest.approx(max(b0.max(), b1.max()), rel=1e-9, abs=1e-12)


def test_every_scale_reuses_one_compiled_program_with_the_values_of_its_own_box(target,
                                                                              monkeypatch):
    """The scale is an argument of the compiled programs: a box of another scale of the same
    model traces nothing new (the map is called only while tracing), and its badness and
    gradient are those of a box built from the scaled model at scale 1 (another family,
    compiled apart)."""
    traces = []

    def counted(box, z, **kw):
        traces.append(box.scale)
        return realization(box, z, **kw)

    realization = attack.realization
    monkeypatch.setattr(attack, "realization", counted)
    rng = np.random.default_rng(8)
    z = rng.uniform(-1, 1, (OPT.chunk, target.box.dim))
    evaluate(target, TRACKS, z)
    value_and_grad(target, TRACKS, z[:2])
    before, programs = len(traces), len(attack._COMPILED)
    other = attack_target(SC, TRACKS, uncertainty_box(SC, scale=0.6), horizon=1.0,
                          settle_time=0.5)
    b, bad = evaluate(other, TRACKS, z)
    vb, _, g = value_and_grad(other, TRACKS, z[:2])
    assert len(traces) == before and len(attack._COMPILED) == programs
    b0, _ = evaluate(target, TRACKS, z)
    assert not np.allclose(b0, b)  # the scale did reach the program
    apart = uncertainty_box(SC, scale_uncertainty(default_uncertainty(SC), 0.6))
    assert apart.family != other.box.family
    alone = attack_target(SC, TRACKS, apart, horizon=1.0, settle_time=0.5)
    b1, bad1 = evaluate(alone, TRACKS, z)
    assert len(traces) == before + 1  # the separate family: one trace of its own
    np.testing.assert_allclose(b, b1, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(bad, bad1)
    # the gradient program (compiled apart from the forward one) gives the same badness, to
    # rounding as the closed loop amplifies it
    np.testing.assert_allclose(vb, b[:2], rtol=1e-8)
    assert np.all(np.isfinite(g)) and np.any(g != 0)


def test_sensitivity_is_the_gradient_at_the_centre(target):
    s = sensitivity(target, TRACKS, batch=OPT.starts)
    assert list(s["gradient"]) == list(target.box.names)
    _, _, g = value_and_grad(target, TRACKS, np.zeros((OPT.starts, target.box.dim)))
    np.testing.assert_array_equal(list(s["gradient"].values()), g[0])
    assert math.isfinite(s["badness"])


def test_fixed_coordinates_and_bad_input(target):
    with pytest.raises(ValueError, match="unknown attack method"):
        run_attack(target, TRACKS, "annealing", budget_evals=10)
    for bad in (float("nan"), -1.0, 0.5, float("inf")):
        with pytest.raises(ValueError, match="budget"):
            run_attack(target, TRACKS, "random", budget_evals=bad)
    with pytest.raises(ValueError, match="unknown uncertainty coordinate 'mass'"):
        attack_target(SC, TRACKS, target.box, fixed={"mass": 1.0})
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        attack_target(SC, TRACKS, target.box, fixed={"payload": 2.0})
    with pytest.raises(ValueError, match="another scenario|not 'arm'"):
        attack_target(SC, TRACKS, uncertainty_box(get_scenario("spacecraft")))
    held = target._replace(fixed=((target.box.index("payload"), 1.0),))
    assert held.apply_fixed(np.zeros(target.box.dim))[target.box.index("payload")] == 1.0


# Two more gradient programs (~35 s on 2 cores) for an option only the benchmark uses: slow.
@pytest.mark.slow
def test_uncheckpointed_gradient_equals_the_checkpointed_one():
    """The gradient program over ``z`` with the streaming scan not checkpointed
    (``run_metrics(..., checkpoint=False)``, a variant ``benchmarks/attack_grad_variants.py``
    times) computes the badness of the shipped program and its gradient; the shipped
    gradient matches central differences along a disturbance and a parameter coordinate.
    A short horizon (0.3 s), the tracking NTSMC2 gains, where the badness is smooth at the
    point."""
    import jax

    g = TRACKS
    tgt = attack_target(SC, g, uncertainty_box(SC, scale=0.25), horizon=0.3, settle_time=0.1)
    s = attack._scale(tgt)
    z0 = np.random.default_rng(5).uniform(-0.5, 0.5, tgt.box.dim)

    def vg(**kw):
        f = jax.jit(jax.value_and_grad(lambda z: attack._one(tgt, g, s, z, **kw)[0]))
        b, grad = f(z0)
        return float(b), np.asarray(grad)

    b_ref, g_ref = vg()
    b_fwd, _ = evaluate(tgt, g, z0[None])
    assert b_ref == pytest.approx(float(b_fwd[0]), rel=1e-12)
    assert np.all(np.isfinite(g_ref)) and np.max(np.abs(g_ref)) > 0
    b, grad = vg(checkpoint=False)
    assert b == pytest.approx(b_ref, rel=1e-12)
    np.testing.assert_allclose(grad, g_ref, rtol=1e-10, atol=1e-12 * np.max(np.abs(g_ref)))
    h = 1e-6
    for name in ("sin.amp[0,0]", "k4"):
        j = tgt.box.index(name)
        zs = np.stack([z0, z0])
        zs[0, j] += h
        zs[1, j] -= h
        f, _ = evaluate(tgt, g, zs)
        assert g_ref[j] == pytest.approx((f[0] - f[1]) / (2 * h), rel=1e-5), name


def test_forward_rows_through_a_tuning_problems_program_are_the_targets_own(target):
    """``Target.forward`` (the tuning job's final attack: a random search's rows run by the
    problem's validation program, the same loop and window): the same badness and flags as
    the target's own program, whose map from ``z`` is fused into the loop."""
    import jax

    from tuning.objective import Weights
    from tuning.parameterization import parameterize
    from tuning.problem import TuningProblem
    from vntsmc_jax import sample_realizations

    unc = default_uncertainty(SC)
    real = sample_realizations(unc, jax.random.key(0), 2, SC)
    pb = TuningProblem(SC, parameterize(FAILS), real, real, weights=Weights(settle_time=0.5),
                       train_horizon=1.0, validate_horizon=1.0,
                       measurement_noise=unc.has_measurement_noise)
    via = target._replace(forward=lambda g, r: pb.metrics(g, r, "validate"))
    z = np.random.default_rng(0).uniform(-1.0, 1.0, (4, target.box.dim))
    b0, d0 = evaluate(target, FAILS, z)
    b1, d1 = evaluate(via, FAILS, z)
    np.testing.assert_array_equal(d1, d0)
    np.testing.assert_allclose(b1, b0, rtol=1e-12, atol=0)
    assert np.ptp(b0) > 0.1  # four different plants
