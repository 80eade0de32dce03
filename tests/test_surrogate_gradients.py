"""Surrogate gradients: exact forward values, smoothed derivatives (``vntsmc_jax._surrogate``).

(a) the closed loop simulates the same trajectories, bit for bit, with and without the
surrogates; (b) each primitive's derivative is the closed form of its smooth stand-in's
and tends to the exact derivative as the width goes to 0; (c) on a short, widened loop the
surrogate gradient of the tuning objective is measured against central differences of
the *exact* objective (the cosines and relative errors are printed: run with ``-s``).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

from tuning.estimators import cosine
from tuning.objective import Weights
from tuning.parameterization import parameterize, to_raw
from tuning.problem import GradientOptions, TuningProblem
from vntsmc_jax import _surrogate as sg
from vntsmc_jax import (
    default_uncertainty,
    get_scenario,
    sample_realizations,
    straight_through,
    study_loop,
    surrogate_saturation,
)

X = jnp.asarray([-2.0, -0.3, -1e-3, 0.0, 1e-3, 0.05, 0.4, 1.7])


def _grad(f, *args):
    """Elementwise derivative of a scalar function (reverse mode), and forward mode."""
    rev = jax.vmap(jax.grad(f))(*args)
    fwd = jax.vmap(jax.jacfwd(f))(*args)
    np.testing.assert_allclose(np.asarray(rev), np.asarray(fwd), rtol=1e-12, atol=0)
    return np.asarray(rev)


# -- (b) the primitives ---------------------------------------------------------------------

def test_straight_through_keeps_the_value_and_takes_the_smooth_derivative():
    f = straight_through(jnp.sign, lambda x: jnp.tanh(x / 0.5))
    np.testing.assert_array_equal(np.asarray(jax.vmap(f)(X)), np.sign(np.asarray(X)))
    np.testing.assert_allclose(_grad(f, X), 2.0 / np.cosh(np.asarray(X) / 0.5) ** 2, rtol=1e-12)


@pytest.mark.parametrize("a", [9 / 5, 4 / 5, 1 / 5, 1.5])
@pytest.mark.parametrize("w", [1e-2, 0.3])
def test_powers_derivative_closed_form(a, w):
    x = np.asarray(X)
    np.testing.assert_array_equal(np.asarray(sg.abs_pow(X, a, w)), np.asarray(sg.abs_pow(X, a)))
    np.testing.assert_array_equal(np.asarray(sg.sig(X, a, w)), np.asarray(sg.sig(X, a)))
    g = _grad(lambda v: sg.abs_pow(v, a, w), X)
    np.testing.assert_allclose(g, a * x * (x * x + w * w) ** (a / 2 - 1), rtol=1e-12)
    g = _grad(lambda v: sg.sig(v, a, w), X)
    np.testing.assert_allclose(g, (x * x + w * w) ** ((a - 3) / 2) * (a * x * x + w * w),
                               rtol=1e-12)
    assert np.all(np.isfinite(g))


@pytest.mark.parametrize("a", [9 / 5, 4 / 5, 1 / 5])
def test_powers_derivative_tends_to_the_exact_one(a):
    x = np.asarray(X)[np.asarray(X) != 0]
    exact_abs = a * np.sign(x) * np.abs(x) ** (a - 1)
    exact_sig = a * np.abs(x) ** (a - 1)
    errs = []
    for w in (1e-2, 1e-4, 1e-6, 1e-8):
        ga = _grad(lambda v, w=w: sg.abs_pow(v, a, w), jnp.asarray(x))
        gs = _grad(lambda v, w=w: sg.sig(v, a, w), jnp.asarray(x))
        errs.append(max(np.max(np.abs(ga / exact_abs - 1)), np.max(np.abs(gs / exact_sig - 1))))
    assert errs == sorted(errs, reverse=True) and errs[-1] < 1e-8, errs
    # at 0 the exact derivative of sig exists for a > 1 (it is 0), and the surrogate's is w^(a-1)
    g0 = [float(jax.grad(lambda v, w=w: sg.sig(v, a, w))(0.0)) for w in (1e-2, 1e-6)]
    np.testing.assert_allclose(g0, [1e-2 ** (a - 1), 1e-6 ** (a - 1)], rtol=1e-12)


@pytest.mark.parametrize("w", [0.1, 1.0])
def test_boundary_layer_derivative_closed_form(w):
    c = 0.05
    y = np.asarray(X) * 0.1
    exact = np.asarray(sg.boundary_layer(jnp.asarray(y), c))
    np.testing.assert_array_equal(np.asarray(sg.boundary_layer(jnp.asarray(y), c, w)), exact)
    np.testing.assert_array_equal(exact, y / (np.abs(y) + c) ** 2)
    R = np.sqrt(y * y + (w * c) ** 2)
    dy = _grad(lambda v: sg.boundary_layer(v, c, w), jnp.asarray(y))
    np.testing.assert_allclose(dy, (R + c - 2 * y * y / R) / (R + c) ** 3, rtol=1e-12)
    assert float(dy[3]) == pytest.approx(1 / ((1 + w) * c) ** 2, rel=1e-14)  # y = 0
    dc = np.asarray(jax.vmap(jax.grad(lambda cc, v: sg.boundary_layer(v, cc, w)),
                             in_axes=(None, 0))(c, jnp.asarray(y)))
    np.testing.assert_allclose(dc, -2 * y * (w * w * c / R + 1) / (R + c) ** 3, rtol=1e-12,
                               atol=1e-300)


def test_boundary_layer_derivative_tends_to_the_exact_one():
    c = 0.05
    y = jnp.asarray(np.asarray(X) * 0.1)
    exact = _grad(lambda v: sg.boundary_layer(v, c), y)
    np.testing.assert_allclose(exact, (c - np.abs(y)) / (np.abs(y) + c) ** 3, rtol=1e-12)
    widths = (0.3, 1e-2, 1e-4, 1e-6)
    errs = [np.max(np.abs(_grad(lambda v, w=w: sg.boundary_layer(v, c, w), y) / exact - 1))
            for w in widths]
    # worst at y = 0, where the layer is (1 + w) times wider: 1 - 1/(1 + w)² ≈ 2w
    assert errs == sorted(errs, reverse=True), errs
    assert errs[-1] <= 2.01 * widths[-1], errs


@pytest.mark.parametrize("w", [0.05, 0.5])
def test_clip_derivative_closed_form_and_limit(w):
    lim = 2.0
    u = jnp.asarray([-5.0, -2.3, -2.0, -1.99, 0.0, 1.0, 1.99, 2.0, 2.01, 2.3, 5.0])
    un = np.asarray(u)
    np.testing.assert_array_equal(np.asarray(sg.clip(u, lim, w)), np.clip(un, -lim, lim))
    g = _grad(lambda v: sg.clip(v, lim, w), u)
    out = np.abs(un) > lim
    want = np.where(out, 1 / np.cosh((np.abs(un) - lim) / (w * lim)) ** 2, 1.0)
    np.testing.assert_allclose(g, want, rtol=1e-12, atol=1e-15)  # 1 - tanh² rounds to 0
    # the exact derivative (1 inside, 0 beyond) is the limit w -> 0 away from the limit
    inside = np.abs(un) < lim
    for small in (1e-2, 1e-4):
        gs = _grad(lambda v, s=small: sg.clip(v, lim, s), u)
        np.testing.assert_array_equal(gs[inside], 1.0)
        assert np.all(gs[out] <= 4 * math.exp(-2 * 0.01 / (small * lim)))


def test_widths_are_checked():
    for bad in (-0.1, math.nan, math.inf, "wide"):
        with pytest.raises(ValueError, match="width"):
            sg.clip(jnp.ones(2), 1.0, bad)
    sc = get_scenario("arm")
    with pytest.raises(ValueError, match="grad_eps"):
        sc.controller("AVNTSMC", grad_eps=1e-3, surrogate_width=0.1)
    with pytest.raises(ValueError, match="surrogate_width > 0"):
        GradientOptions(saturation="surrogate").check()
    with pytest.raises(ValueError, match="grad_eps"):
        GradientOptions(surrogate_width=0.1, grad_eps=1e-3).check()
    with pytest.raises(ValueError, match="saturation must be"):
        GradientOptions(saturation="soft").check()


# -- (a) the forward pass is exact ----------------------------------------------------------

def test_trajectories_are_bit_identical_with_and_without_the_surrogates():
    """Every recorded channel of a saturating, widened 0.05 s rollout, bit for bit."""
    sc = get_scenario("arm")
    g = sc.gains["AVNTSMC"]._replace(varsigma=jnp.full(2, 0.05))
    r = jax.tree.map(lambda v: v[0], sample_realizations(default_uncertainty(sc),
                                                         jax.random.key(0), 1, sc))
    args = (g, r.true_params, r.model_params, tuple(r.x0), r.disturbance_params)
    exact = study_loop(sc, g, horizon=0.05)(*args)
    loop = study_loop(sc, g, horizon=0.05, controller_options={"surrogate_width": 0.3})
    assert surrogate_saturation(loop, 0.3) is loop and loop.saturation_gradient == "surrogate"
    surr = loop(*args)
    assert float(np.max(np.abs(np.asarray(exact.u_raw)) / np.asarray(sc.saturation))) > 1.0
    for name, a, b in zip(exact._fields, exact, surr, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=name)


# -- (c) against central differences of the exact objective ----------------------------------

H_FD = 1e-5
CONFIGS = {  # name: GradientOptions keywords
    "exact": {},
    "w=1e-9, all parts": {"surrogate_width": 1e-9, "saturation": "surrogate"},
    "w=0.1": {"surrogate_width": 0.1},
    "w=1": {"surrogate_width": 1.0},
    "w=0.1, saturation too": {"surrogate_width": 0.1, "saturation": "surrogate"},
}


# Five value_and_grad programs and a finite-difference sweep (about 2 min of compiling on 2
# cores): the tests on this fixture are slow.  The default run checks the exact gradient of
# the tuning objective against central differences in tests/test_tuning_problem.py.
@pytest.fixture(scope="module")
def measured():
    """Widened paper gains (ς = 0.05), 2 realizations, a 0.05 s window in which the
    torque saturates: each configuration's loss and gradient, and central differences
    (step ``H_FD`` in every raw coordinate) of the exact objective."""
    sc = get_scenario("arm")
    g = sc.gains["AVNTSMC"]._replace(varsigma=jnp.full(2, 0.05))
    tr = sample_realizations(default_uncertainty(sc), jax.random.key(0), 2, sc)

    def problem(**gradient):
        return TuningProblem(sc, parameterize(g), tr, tr, weights=Weights(settle_time=0.0),
                             train_horizon=0.05, validate_horizon=0.05,
                             gradient=GradientOptions(**gradient))

    out = {}
    for name, kw in CONFIGS.items():
        pb = problem(**kw)
        raw = to_raw(pb.par)
        sv = pb.value_and_grad(raw)
        out[name] = (float(sv.loss), np.asarray(ravel_pytree(sv.grad)[0]))
        if name == "exact":
            flat, unravel = ravel_pytree(raw)
            d = flat.size
            steps = H_FD * jnp.eye(d)
            pts = jnp.concatenate([flat[None] + steps, flat[None] - steps])
            losses = pb.train_losses(jax.vmap(unravel)(pts))
            fd = (losses[:d] - losses[d:]) / (2 * H_FD)
            sat = pb.metrics(pb.par.template, pb.train, "train").saturated_fraction
    rows = {}
    for name, (_, grad) in out.items():
        rows[name] = {"cos_fd": cosine(grad, fd),
                      "rel_fd": float(np.linalg.norm(grad - fd) / np.linalg.norm(fd)),
                      "rel_exact": float(np.linalg.norm(grad - out["exact"][1])
                                         / np.linalg.norm(out["exact"][1]))}
        print(f"{name:>24}: cos(FD) {rows[name]['cos_fd']:.8f}  |g - FD|/|FD| "
              f"{rows[name]['rel_fd']:.3e}  |g - exact|/|exact| {rows[name]['rel_exact']:.3e}")
    return {"out": out, "rows": rows, "fd": fd, "saturated": np.asarray(sat)}


@pytest.mark.slow
def test_surrogate_losses_are_the_exact_ones(measured):
    assert float(np.mean(np.max(measured["saturated"], axis=-1))) > 0.05  # it saturates
    losses = {name: loss for name, (loss, _) in measured["out"].items()}
    assert len(set(losses.values())) == 1, losses  # forward: bit for bit


@pytest.mark.slow
def test_exact_gradient_matches_central_differences(measured):
    r = measured["rows"]["exact"]
    assert r["cos_fd"] > 1 - 1e-9 and r["rel_fd"] < 1e-5, r


@pytest.mark.slow
def test_vanishing_width_gives_the_exact_pathwise_gradient(measured):
    """The custom derivatives are live (every part, saturation included), at a width far
    below every scale of the loop: the exact gradient to round-off."""
    assert measured["rows"]["w=1e-9, all parts"]["rel_exact"] < 1e-12


@pytest.mark.slow
def test_controller_surrogate_against_central_differences(measured):
    rows = measured["rows"]
    assert rows["w=0.1"]["cos_fd"] > 0.9999 and rows["w=0.1"]["rel_fd"] < 5e-3, rows["w=0.1"]
    assert rows["w=1"]["cos_fd"] > 0.99 and rows["w=1"]["rel_fd"] < 0.2, rows["w=1"]
    # wider: further from the exact objective's gradient
    assert rows["w=1"]["rel_fd"] > rows["w=0.1"]["rel_fd"] > rows["exact"]["rel_fd"]


@pytest.mark.slow
def test_saturation_surrogate_is_another_gradient_where_the_torque_saturates(measured):
    """Saturated samples pass a gradient the exact objective does not have: on this
    saturating loop it is far from central differences at a width where the controller's
    surrogate alone is close to them (why it is a switch of its own)."""
    r = measured["rows"]["w=0.1, saturation too"]
    assert r["rel_fd"] > 1.0 and r["rel_fd"] > 100 * measured["rows"]["w=0.1"]["rel_fd"], r


# -- diagnostics ----------------------------------------------------------------------------

class _QuadraticEvaluator:
    """``L(θ) = ||θ − 1||²`` with a pathwise gradient, for :func:`gradient_diagnostics`."""

    dim = 4

    def __init__(self, gradient: GradientOptions):
        self.problem = type("P", (), {"gradient": gradient})()

    def losses(self, points):
        return np.sum((points - 1.0) ** 2, axis=1)

    def value_and_grad(self, points):
        return self.losses(points), 2 * (points - 1.0)


class _WrongWayEvaluator(_QuadraticEvaluator):
    """The same loss with a pathwise gradient that points uphill."""

    def value_and_grad(self, points):
        return self.losses(points), -2 * (points - 1.0)


def test_gradient_diagnostics_judge_each_estimator_against_an_independent_reference():
    from tuning.compare import gradient_diagnostics

    # On a quadratic the antithetic difference is exactly linear in ε, so the zeroth-order
    # reference averages (∇L·ε)ε → ∇L: with 256 pairs in 4 dimensions it is within a few
    # degrees of the true gradient, and an exact pathwise gradient agrees with it.
    good = gradient_diagnostics(_QuadraticEvaluator(GradientOptions()), np.zeros(4), pairs=8,
                                reference_pairs=256)["vs_reference"]
    assert set(good) == {"pathwise", "first_order", "zeroth", "alpha", "ivw"}
    assert good["pathwise"] > 0.95 and good["first_order"] > 0.95
    assert good["alpha"] > 0.9 and good["ivw"] > 0.9 and good["zeroth"] > 0.5
    halves = gradient_diagnostics(_QuadraticEvaluator(GradientOptions()), np.zeros(4),
                                  pairs=8, reference_pairs=256)["reference_halves"]
    assert 0.9 < halves <= 1.0
    assert gradient_diagnostics(_QuadraticEvaluator(GradientOptions()), np.zeros(4),
                                pairs=2)["loss"] == 4.0  # at θ = 0
    bad = gradient_diagnostics(_WrongWayEvaluator(GradientOptions()), np.zeros(4), pairs=8,
                               reference_pairs=256)["vs_reference"]
    assert bad["pathwise"] < -0.95 and bad["first_order"] < -0.95
    assert bad["zeroth"] == good["zeroth"]  # losses only: the gradient does not enter


def test_gradient_diagnostics_name_the_surrogate():
    from tuning.compare import gradient_diagnostics

    plain = gradient_diagnostics(_QuadraticEvaluator(GradientOptions()), np.zeros(4), pairs=4)
    assert "surrogate_vs_zeroth" not in plain and "surrogate_width" not in plain
    d = gradient_diagnostics(_QuadraticEvaluator(GradientOptions(surrogate_width=0.1)),
                             np.zeros(4), pairs=4)
    assert set(plain) < set(d) and d["surrogate_width"] == 0.1
    assert d["surrogate_vs_zeroth"] == d["pathwise_vs_zeroth"]
    assert {k: d[k] for k in plain} == plain  # the existing keys are unchanged
