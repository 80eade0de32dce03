"""Uncertainty model: reproducibility, spreads, payload formula (P1), files, vectorized trig."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vntsmc_jax import get_scenario
from vntsmc_jax._trig import sincos
from vntsmc_jax.plants.arm2dof import PAPER_TRUE_PARAMS, mass_matrix, payload_params
from vntsmc_jax.uncertainty import (
    DisturbanceParams,
    ParamSpread,
    Step,
    Uncertainty,
    UncertaintyError,
    default_uncertainty,
    disturbance_torque,
    load_uncertainty,
    sample_realizations,
    uncertainty_from_dict,
)

SC = get_scenario("arm")


def _leaves(r):
    return [np.asarray(jax.random.key_data(v)) if jnp.issubdtype(v.dtype, jax.dtypes.prng_key)
            else np.asarray(v) for v in jax.tree.leaves(r)]


def test_same_key_bit_identical_and_other_key_differs():
    u = default_uncertainty(SC)
    a = _leaves(sample_realizations(u, jax.random.key(3), 16, SC))
    b = _leaves(sample_realizations(u, jax.random.key(3), 16, SC))
    c = _leaves(sample_realizations(u, jax.random.key(4), 16, SC))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert any(not np.array_equal(x, y) for x, y in zip(a, c, strict=True))


def test_realization_depends_on_key_and_index_alone():
    """Rows 6..9 of a batch of 10 equal a batch of 4 drawn from start=6, bit for bit."""
    u = default_uncertainty(SC)._replace(
        step=Step((1.0, 0.5)), x1_std=(1e-4, 1e-4),
        model_params=(ParamSpread("k4", 0.1, "normal"),))
    whole = _leaves(sample_realizations(u, jax.random.key(5), 10, SC))
    part = _leaves(sample_realizations(u, jax.random.key(5), 4, SC, start=6))
    head = _leaves(sample_realizations(u, jax.random.key(5), 3, SC))
    for w, p, h in zip(whole, part, head, strict=True):
        np.testing.assert_array_equal(w[6:], p)
        np.testing.assert_array_equal(w[:3], h)
    # every row is a different draw
    k4 = np.asarray(sample_realizations(u, jax.random.key(5), 10, SC).true_params.k4)
    assert len(np.unique(k4)) == 10
    with pytest.raises(UncertaintyError, match="indices"):
        sample_realizations(u, jax.random.key(5), 4, SC, start=-1)


def test_blocked_draws_equal_draws_of_the_size_asked_for(monkeypatch):
    """Eager draws are made in blocks (a few batch sizes, so a few compiles) and cut: the
    rows are those of a draw of exactly the size asked for, bit for bit, including the
    stress model's and a draw that ends at the last index (drawn as asked for)."""
    from vntsmc_jax.uncertainty import _sampling, scale_uncertainty

    u = default_uncertainty(SC)
    cases = [(u, 3, 0), (u, 3, 6), (scale_uncertainty(u, 1.5), 3, 2),
             (u, 3, _sampling.MAX_INDEX - 3)]  # one size: one more set of compiles
    blocked = [sample_realizations(v, jax.random.key(9), n, SC, start=s) for v, n, s in cases]
    assert _sampling._block(0, 3) == _sampling.MIN_BLOCK and _sampling._block(0, 100) == 128
    assert _sampling._block(_sampling.MAX_INDEX - 3, 3) == 3
    big = _sampling.MAX_BLOCK + 1  # a study's draw: the size asked for
    assert _sampling._block(0, big) == big and _sampling._block(0, _sampling.MAX_BLOCK) == \
        _sampling.MAX_BLOCK
    monkeypatch.setattr(_sampling, "_block", lambda start, num: num)
    for (v, n, s), b in zip(cases, blocked, strict=True):
        exact = sample_realizations(v, jax.random.key(9), n, SC, start=s)
        for x, y in zip(_leaves(b), _leaves(exact), strict=True):
            assert x.shape == y.shape and x.shape[0] == n
            np.testing.assert_array_equal(x, y)


def test_multiplicative_spreads_stay_in_their_support():
    u = Uncertainty(true_params=(ParamSpread("k4", 0.2), ParamSpread("k1", 0.1, "normal")),
                    x1_spread=(0.1, 0.3))
    r = sample_realizations(u, jax.random.key(0), 4000, SC)
    k4 = np.asarray(r.true_params.k4) / 74.48
    assert k4.min() >= 0.8 and k4.max() <= 1.2 and k4.min() < 0.81 and k4.max() > 1.19
    k1 = np.asarray(r.true_params.k1) / 8.77
    assert np.all(np.abs(k1 - 1) <= 0.3 + 1e-12)
    assert abs(np.std(k1) - 0.1) < 0.01  # truncated at 3σ: std ≈ 0.0986
    np.testing.assert_array_equal(np.asarray(r.true_params.k2), 0.51)  # untouched
    dx = np.asarray(r.x0.x1) - np.asarray(SC.x0.x1)
    assert np.all(np.abs(dx) <= np.asarray([0.1, 0.3]) + 1e-12)
    np.testing.assert_array_equal(np.asarray(r.model_params.k4), 97.0)


def test_payload_matches_point_mass_kinematics():
    """(P1): M gains m JᵀJ of the tip point, g gains m g ∂(height)/∂q."""
    m, l1, l2, g = 0.7, 0.8, 1.3, 9.81
    p = payload_params(PAPER_TRUE_PARAMS, m, l1, l2, g)
    for q in ([0.3, -1.1], [2.0, 0.4]):
        q1, q2 = q
        # tip at (l1 sin q1 + l2 sin(q1+q2), -l1 cos q1 - l2 cos(q1+q2)); J = ∂tip/∂q
        J = np.array([[l1 * np.cos(q1) + l2 * np.cos(q1 + q2), l2 * np.cos(q1 + q2)],
                      [l1 * np.sin(q1) + l2 * np.sin(q1 + q2), l2 * np.sin(q1 + q2)]])
        dM = np.asarray(mass_matrix(p, jnp.asarray(q))) - np.asarray(
            mass_matrix(PAPER_TRUE_PARAMS, jnp.asarray(q)))
        np.testing.assert_allclose(dM, m * J.T @ J, rtol=1e-12, atol=1e-12)
        dg = m * g * J[1]  # ∂(potential m g y)/∂q, y = -l1 cos q1 - l2 cos(q1 + q2)
        k = p
        grav = np.array([k.k4 * np.sin(q1) + k.k5 * np.sin(q1 + q2), k.k5 * np.sin(q1 + q2)])
        k0 = PAPER_TRUE_PARAMS
        grav0 = np.array([k0.k4 * np.sin(q1) + k0.k5 * np.sin(q1 + q2), k0.k5 * np.sin(q1 + q2)])
        np.testing.assert_allclose(grav - grav0, dg, rtol=1e-12)


def test_disturbance_families_against_closed_forms():
    u = uncertainty_from_dict({"disturbance": {
        "sinusoid": {"amplitude": [2.0, 1.0], "frequency": [1.0, 2.0], "components": 2},
        "noise": {"std": [0.5, 0.0], "cutoff": 10.0, "components": 16},
        "step": {"height": [3.0, 0.0], "time": [0.5, 1.0]}}}, SC)
    r = sample_realizations(u, jax.random.key(0), 400, SC)
    d = r.disturbance_params
    assert d.amplitude.shape == (400, 18, 2)
    one = jax.tree.map(lambda v: v[5], d)
    t = 0.77
    a, w, ph = (np.asarray(v) for v in (one.amplitude, one.omega, one.phase))
    want = (a * np.sin(w * t + ph)).sum(0) + np.asarray(one.step_height) * (t >= one.step_time)
    np.testing.assert_allclose(disturbance_torque(one, jnp.asarray(t)), want, rtol=1e-13)
    # noise part: std σ over realizations (random phases), bandwidth <= cutoff
    noise_only = d._replace(amplitude=d.amplitude[:, 2:], omega=d.omega[:, 2:],
                            phase=d.phase[:, 2:], step_height=0 * d.step_height)
    vals = jax.vmap(lambda p: disturbance_torque(p, jnp.asarray(1.3)))(noise_only)
    assert abs(float(jnp.std(vals[:, 0])) - 0.5) < 0.06
    assert float(jnp.max(noise_only.omega)) <= 2 * np.pi * 10.0


def test_files_toml_and_json(tmp_path):
    toml = tmp_path / "u.toml"
    toml.write_text('[true_params]\nk4 = 0.2\nk1 = { spread = 0.05, distribution = "normal" }\n'
                    '[payload]\nmass = 0.3\n[initial_state]\nx1_spread = [0.1, 0.2]\n'
                    '[measurement_noise]\nx2_std = 1e-3\n')
    u = load_uncertainty(toml, SC)
    assert u.payload.mass == 0.3 and u.x1_spread == (0.1, 0.2) and u.has_measurement_noise
    js = tmp_path / "u.json"
    js.write_text(json.dumps({"true_params": {"k4": 0.2, "k1": {"spread": 0.05,
                                                                 "distribution": "normal"}},
                              "payload": {"mass": 0.3}, "initial_state": {"x1_spread": [0.1, 0.2]},
                              "measurement_noise": {"x2_std": 1e-3}}))
    assert load_uncertainty(js, SC) == u


@pytest.mark.parametrize("bad, msg", [
    ({"true_parms": {}}, "unknown keys"),
    ({"true_params": {"k9": 0.1}}, "unknown parameter"),
    ({"true_params": {"k4": -0.1}}, ">= 0"),
    ({"true_params": {"k4": 1.5}}, "non-positive factor"),
    ({"true_params": {"k4": {"spread": 0.1, "distribution": "cauchy"}}}, "distribution"),
    ({"initial_state": {"x1_spread": [0.1, 0.2, 0.3]}}, "list of 2"),
    ({"initial_state": {"x2_spread": -1}}, ">= 0"),
    ({"disturbance": {"sinusoid": {"amplitude": [1, 1], "frequency": [5, 1]}}}, "lo <= hi"),
    ({"disturbance": {"noise": {"std": 1, "cutoff": 0}}}, "> 0"),
    ({"disturbance": {"step": {"height": 1, "when": 2}}}, "unknown keys"),
    ({"payload": {}}, "missing 'mass'"),
])
def test_bad_descriptions_give_clear_errors(bad, msg):
    with pytest.raises(UncertaintyError, match=msg):
        uncertainty_from_dict(bad, SC)


def test_bad_file(tmp_path):
    f = tmp_path / "u.toml"
    f.write_text("[true_params\n")
    with pytest.raises(UncertaintyError, match="cannot parse"):
        load_uncertainty(f, SC)


def test_sincos_matches_numpy_to_ulps_and_has_exact_derivative():
    x = np.concatenate([np.linspace(-20, 20, 20001),
                        np.random.default_rng(0).uniform(-1e5, 1e5, 20000), [0.0, -0.0]])
    s, c = (np.asarray(v) for v in sincos(jnp.asarray(x)))
    np.testing.assert_allclose(s, np.sin(x), rtol=0, atol=3e-16)
    np.testing.assert_allclose(c, np.cos(x), rtol=0, atol=3e-16)
    assert np.all(np.isnan(np.asarray(sincos(jnp.asarray([np.inf, np.nan]))[0])))
    ds = jax.vmap(jax.grad(lambda v: sincos(v)[0]))(jnp.asarray(x[:100]))
    np.testing.assert_allclose(ds, np.cos(x[:100]), atol=3e-16)


def test_disturbance_params_shapes_documented():
    z = jnp.zeros((0, 2))
    p = DisturbanceParams(z, z, z, jnp.asarray([1.0, 2.0]), jnp.asarray(0.5))
    np.testing.assert_array_equal(disturbance_torque(p, jnp.asarray(0.4)), [0.0, 0.0])
    np.testing.assert_array_equal(disturbance_torque(p, jnp.asarray(0.5)), [1.0, 2.0])
