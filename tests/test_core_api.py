"""Closed-loop API: validation errors, recompilation, divergence, gradients, formats."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vntsmc_jax import (
    AVNTSMCGains,
    ClosedLoop,
    GainsError,
    avntsmc,
    avntsmc_gains,
    check_plant,
    gains_from_dict,
    gains_to_dict,
    load_gains,
    ntsmc,
    ntsmc_gains,
    paper,
    sampled_disturbance,
)
from vntsmc_jax.plants import two_link_arm

ARM = two_link_arm()
GOOD = dict(p=9, q=5, lam=1.0, varsigma=1e-3, n=2)


@pytest.mark.parametrize(
    "bad,match",
    [
        (dict(p=8), "odd"),
        (dict(q=4), "odd"),
        (dict(p=-9, q=-5), "odd"),
        (dict(p=9.5), "odd"),
        (dict(p=11, q=5), r"\(1, 2\)"),
        (dict(p=5, q=5), r"\(1, 2\)"),
        (dict(lam=0.0), "lam"),
        (dict(lam=-1.0), "lam"),
        (dict(varsigma=0.0), "varsigma"),
        (dict(varsigma=float("nan")), "finite"),
    ],
)
def test_invalid_gains_raise_clear_errors(bad, match):
    with pytest.raises(GainsError, match=match):
        ntsmc_gains(**{**GOOD, **bad}, b1=1, b2=1, b3=1)
    with pytest.raises(GainsError, match=match):
        avntsmc_gains(**{**GOOD, **bad}, d1=1, d2=1, d3=1, b1_0=1, b2_0=1, b3_0=1)


def test_negative_rates_and_bounds_and_shapes_rejected():
    with pytest.raises(GainsError, match="b2"):
        ntsmc_gains(**GOOD, b1=1, b2=-1, b3=1)
    with pytest.raises(GainsError, match="d3"):
        avntsmc_gains(**GOOD, d1=1, d2=1, d3=-0.1, b1_0=1, b2_0=1, b3_0=1)
    with pytest.raises(GainsError, match="shape"):
        avntsmc_gains(9, 5, [1.0, 1.0, 1.0], 1e-3, 1, 1, 1, 1, 1, 1, n=2)
    g3 = avntsmc_gains(9, 5, 1.0, 1e-3, 1, 1, 1, 1, 1, 1, n=3)
    loop = paper.closed_loop("AVNTSMC", horizon=0.01)
    with pytest.raises(GainsError, match="shape"):
        loop(g3, *paper.arguments()[1:])


def test_unsmoothed_requires_explicit_permission():
    from vntsmc_jax import validate_gains

    g = paper.GAINS["NTSMC1"]._replace(varsigma=jnp.zeros(2))
    with pytest.raises(GainsError, match="allow_unsmoothed"):
        validate_gains(g)
    validate_gains(g, allow_unsmoothed=True)


def test_wrong_gains_type_and_bad_state_rejected():
    loop = paper.closed_loop("AVNTSMC", horizon=0.01)
    _, tp, mp, x0 = paper.arguments()
    with pytest.raises(GainsError, match="AVNTSMCGains"):
        loop(paper.GAINS["NTSMC1"], tp, mp, x0)
    with pytest.raises(ValueError, match="not finite"):
        loop(paper.GAINS["AVNTSMC"], tp, mp, (jnp.asarray([jnp.nan, 0.0]), x0.x2))
    with pytest.raises(ValueError, match="shape"):
        loop(paper.GAINS["AVNTSMC"], tp, mp, (jnp.zeros(3), x0.x2))


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(horizon=-1.0), "horizon"),
        (dict(horizon=1.0, num_steps=10), "exactly one"),
        (dict(horizon=0.01, sampling_period=0.0), "sampling_period"),
        (dict(horizon=0.01, integrator="midpoint"), "integrator"),
        (dict(horizon=0.01, substeps=0), "substeps"),
        (dict(horizon=0.01, saturation=-5.0), "saturation"),
        (dict(num_steps=10, record_every=3), "multiple"),
        (dict(horizon=0.01, saturation_gradient="soft"), "saturation_gradient"),
    ],
)
def test_invalid_loop_configuration(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ClosedLoop(ARM, avntsmc(ARM), paper.reference, **kwargs)


def test_invalid_controller_options():
    with pytest.raises(ValueError, match="norm"):
        ntsmc(ARM, norm="inf")
    with pytest.raises(ValueError, match="coriolis_velocity"):
        avntsmc(ARM, coriolis_velocity="reference")
    with pytest.raises(ValueError, match="coriolis"):
        two_link_arm("lagrange")


def test_plant_shape_errors_name_the_function():
    bad = ARM._replace(G=lambda p, x1, x2: jnp.eye(3), name="badarm")
    with pytest.raises(ValueError, match=r"G\(params, x1, x2\) returned shape \(3, 3\)"):
        check_plant(bad, paper.TRUE_PARAMS, jnp.zeros(2), jnp.zeros(2))


def test_no_recompilation_when_gains_params_or_state_change():
    loop = paper.closed_loop("AVNTSMC", horizon=0.02)
    g, tp, mp, x0 = paper.arguments("AVNTSMC")
    loop(g, tp, mp, x0)
    loop(g._replace(lam=g.lam * 1.1, d1=g.d1 * 0.5), tp, mp, x0)
    loop(g, tp._replace(k4=tp.k4 * 1.2), mp._replace(k1=mp.k1 * 0.9), x0)
    loop(g, tp, mp, (x0.x1 + 0.1, x0.x2 - 0.3))
    loop(g._replace(varsigma=jnp.full(2, 0.05)), tp, mp, x0)  # weakly typed leaf
    assert loop.compiled_count == 1


def test_divergence_is_flagged_and_outputs_stay_finite():
    # NTSMC3 without saturation blows up at 0.5 ms (slope 1/ς² sampled too slowly).
    loop = paper.closed_loop("NTSMC3", horizon=1.0, saturation=None)
    tr = loop(*paper.arguments("NTSMC3"))
    assert bool(tr.diverged)
    t_div = float(tr.divergence_time)
    assert 0 < t_div < 1.0
    for leaf in (tr.x1, tr.x2, tr.e, tr.u):
        assert np.all(np.isfinite(np.asarray(leaf)))
    # The state is frozen from the divergence on.
    after = np.asarray(tr.t) >= t_div
    assert np.ptp(np.asarray(tr.x1)[after], axis=0).max() == 0.0
    ok = paper.closed_loop("NTSMC2", horizon=0.1)(*paper.arguments("NTSMC2"))
    assert not bool(ok.diverged) and np.isinf(float(ok.divergence_time))


def test_vmap_over_true_parameters_and_gains():
    loop = paper.closed_loop("AVNTSMC", horizon=0.02)
    g, tp, mp, x0 = paper.arguments("AVNTSMC")
    k4 = jnp.asarray([60.0, 74.48, 90.0])
    tps = tp._replace(k4=k4)
    axes = (None, tp._replace(k1=None, k2=None, k3=None, k4=0, k5=None, damping=None), None, None)
    batched = jax.jit(jax.vmap(loop.rollout, in_axes=axes))(g, tps, mp, x0)
    assert batched.x1.shape == (3, 40, 2)
    single = loop(g, tp._replace(k4=k4[2]), mp, x0)
    np.testing.assert_allclose(np.asarray(batched.x1[2]), np.asarray(single.x1), rtol=0, atol=1e-12)


def test_record_every_keeps_every_kth_sample():
    full = paper.closed_loop("NTSMC2", horizon=0.05)(*paper.arguments("NTSMC2"))
    dec = paper.closed_loop("NTSMC2", horizon=0.05, record_every=5)(*paper.arguments("NTSMC2"))
    np.testing.assert_allclose(np.asarray(dec.x1), np.asarray(full.x1)[::5], rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.asarray(dec.t), np.asarray(full.t)[::5])


def test_disturbance_changes_the_run_and_zero_disturbance_does_not():
    base = paper.closed_loop("NTSMC2", horizon=0.1)(*paper.arguments("NTSMC2"))
    loop = paper.closed_loop("NTSMC2", horizon=0.1, disturbance=sampled_disturbance(0.01))
    zero = loop(*paper.arguments("NTSMC2"), jnp.zeros((11, 2)))
    np.testing.assert_allclose(np.asarray(zero.x1), np.asarray(base.x1), rtol=0, atol=1e-12)
    kick = loop(*paper.arguments("NTSMC2"), jnp.full((11, 2), 20.0))
    assert np.max(np.abs(np.asarray(kick.x1) - np.asarray(base.x1))) > 1e-4


def _loss(loop, g):
    tr = loop.rollout(g, paper.TRUE_PARAMS, paper.MODEL_PARAMS, paper.X0)
    return jnp.mean(tr.e**2) + 1e-6 * jnp.mean(tr.u**2)


@pytest.fixture(scope="module")
def smooth_gradient():
    # A smooth configuration: wide boundary layer, no saturation, short horizon.
    g = paper.GAINS["AVNTSMC"]._replace(varsigma=jnp.asarray([0.5, 0.5]))
    loop = paper.closed_loop(g, horizon=0.05, saturation=None)
    grad = jax.jit(jax.grad(lambda gg: _loss(loop, gg)))(g)
    return g, grad, jax.jit(lambda gg: _loss(loop, gg))


@pytest.mark.parametrize("field", ["lam", "varsigma", "d1", "d2", "d3"])
def test_rollout_gradient_matches_central_differences(smooth_gradient, field):
    g, grad, f = smooth_gradient
    ga = np.asarray(getattr(grad, field))
    assert np.all(np.isfinite(ga))
    assert np.any(ga != 0)
    for i in range(2):
        base = np.asarray(getattr(g, field))
        h = 1e-5 * max(1.0, abs(base[i]))
        up, dn = base.copy(), base.copy()
        up[i] += h
        dn[i] -= h
        fd = (float(f(g._replace(**{field: jnp.asarray(up)})))
              - float(f(g._replace(**{field: jnp.asarray(dn)})))) / (2 * h)
        assert abs(ga[i] - fd) <= 1e-5 * max(abs(fd), 1e-8) + 1e-12, (field, i, ga[i], fd)


def test_gradients_finite_with_paper_gains_and_checkpointing():
    g = paper.GAINS["AVNTSMC"]
    loop = paper.closed_loop(g, horizon=0.05, checkpoint=True)
    grad = jax.jit(jax.grad(lambda gg: _loss(loop, gg)))(g)
    for leaf in jax.tree_util.tree_leaves(grad):
        assert np.all(np.isfinite(np.asarray(leaf)))


def test_gains_json_roundtrip_and_malformed_files(tmp_path):
    for g in paper.GAINS.values():
        d = json.loads(json.dumps(gains_to_dict(g)))
        back = gains_from_dict(d)
        for a, b in zip(back, g, strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    d = gains_to_dict(paper.GAINS["AVNTSMC"])
    assert d["controller"] == "avntsmc" and d["p"] == [9, 9] and d["d1"] == [10.0, 1.8]
    d_n = gains_to_dict(paper.GAINS["NTSMC1"])
    assert d_n["b1"] == 0.8 and "d1" not in d_n
    with pytest.raises(GainsError, match="unknown keys"):
        gains_from_dict({**d, "gamma": [1, 2]})
    with pytest.raises(GainsError, match="missing keys"):
        gains_from_dict({k: v for k, v in d.items() if k != "lam"})
    with pytest.raises(GainsError, match="controller"):
        gains_from_dict({**d, "controller": "pid"})
    with pytest.raises(GainsError, match="odd"):
        gains_from_dict({**d, "p": [8, 9]})
    bad = tmp_path / "g.json"
    bad.write_text("{not json")
    with pytest.raises(GainsError, match="not valid JSON"):
        load_gains(bad)
    assert isinstance(gains_from_dict(d), AVNTSMCGains)


def test_one_vectorized_sincos_call_equals_separate_calls_bit_for_bit():
    """The arm's ``terms`` take sin/cos of three angles from one stacked call: under ``jit``
    and ``vmap`` (the rollout's shape) it gives each angle's values of a call of its own
    exactly, and the mass matrix equals the separate ``mass`` function's exactly."""
    from vntsmc_jax._trig import sincos
    from vntsmc_jax.plants import PAPER_TRUE_PARAMS

    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.normal(size=(4096, 3)) * 3)
    s, c = jax.jit(jax.vmap(sincos))(x)
    apart = jax.jit(jax.vmap(lambda r: [sincos(r[i]) for i in range(3)]))(x)
    for i in range(3):
        np.testing.assert_array_equal(s[:, i], apart[i][0])
        np.testing.assert_array_equal(c[:, i], apart[i][1])
    mech = two_link_arm("paper").mechanical
    q, dq = (jnp.asarray(rng.normal(size=(4096, 2)) * 3) for _ in range(2))
    M = jax.jit(jax.vmap(lambda a, b: mech.terms(PAPER_TRUE_PARAMS, a, b, b)[0]))(q, dq)
    np.testing.assert_array_equal(M, jax.jit(jax.vmap(
        lambda a: mech.mass(PAPER_TRUE_PARAMS, a)))(q))


@pytest.mark.parametrize("form", ["paper", "christoffel"])
def test_arm_fused_terms_equal_the_separate_functions(form):
    """The arm's fused ``terms`` (one trigonometric call instead of four) against the
    separate mass, Coriolis, damping and gravity functions and a NumPy solve."""
    from vntsmc_jax.plants import PAPER_TRUE_PARAMS

    arm = two_link_arm(form)
    mech = arm.mechanical
    assert mech.terms is not None
    rng = np.random.default_rng(3)
    params = PAPER_TRUE_PARAMS._replace(damping=jnp.asarray([0.3, 0.7]))
    for _ in range(5):
        q, dq, v, tau = (jnp.asarray(rng.normal(size=2) * 2) for _ in range(4))
        M, bias = mech.terms(params, q, dq, v)
        C = mech.coriolis(params, q, dq)
        want_bias = C @ v + mech.damping(params) @ v + mech.gravity(params, q)
        np.testing.assert_allclose(M, mech.mass(params, q), rtol=1e-15)
        np.testing.assert_allclose(bias, want_bias, rtol=1e-14, atol=1e-14)
        # the plant's acceleration, through terms and the 2x2 solve, against NumPy
        M_np = np.asarray(mech.mass(params, q))
        rhs = np.asarray(tau - (mech.coriolis(params, q, dq) @ dq + mech.damping(params) @ dq
                                + mech.gravity(params, q)))
        np.testing.assert_allclose(arm.x2_dot(params, q, dq, tau), np.linalg.solve(M_np, rhs),
                                   rtol=1e-13, atol=1e-13)
