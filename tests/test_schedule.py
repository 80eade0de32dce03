"""Gain schedules: basis, evaluation, exactness of the constant case, gradients, JSON format."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from vntsmc_jax._schedule import gains_at_dense

from vntsmc_jax import (
    SCHEDULABLE,
    GainsError,
    ScheduledGains,
    controller_for,
    controller_schedule,
    gains_at,
    gains_from_dict,
    gains_to_dict,
    get_scenario,
    load_gains,
    save_gains,
    schedule_basis,
    scheduled_gains,
)

ARM = get_scenario("arm")
H = 0.05  # s, 100 samples


def _rollout_fields(traj):
    return {k: np.asarray(v) for k, v in traj._asdict().items()}


# -- basis and evaluation against NumPy -----------------------------------------------------------
@pytest.mark.parametrize("knots", [(0.3,), (0.0, 0.5), (-1.0, 0.2, 0.25, 2.0, 5.0)])
def test_basis_is_numpy_interp_of_the_unit_vectors(knots):
    tau = np.concatenate([np.linspace(knots[0] - 2, knots[-1] + 2, 97), knots])
    phi = np.asarray(schedule_basis(knots, jnp.asarray(tau)))
    K = len(knots)
    assert phi.shape == (tau.size, K)
    for k in range(K):  # an independent piecewise-linear interpolation, clamped outside
        np.testing.assert_allclose(phi[:, k], np.interp(tau, knots, np.eye(K)[k]), rtol=0,
                                   atol=1e-15)
    np.testing.assert_allclose(phi.sum(axis=1), 1.0, rtol=0, atol=1e-15)  # partition of unity
    assert np.all(phi >= 0)
    outside = (tau < knots[0]) | (tau > knots[-1])
    ends = np.where(tau[outside, None] < knots[0], np.eye(K)[0], np.eye(K)[-1])
    np.testing.assert_array_equal(phi[outside], ends)  # constant = end value outside
    np.testing.assert_array_equal(np.asarray(schedule_basis(knots, jnp.zeros((2, 3)))).shape,
                                  (2, 3, K))


def _random_weights(base, knots, rng):
    return {k: rng.normal(0, 0.5, (len(knots),) + np.shape(getattr(base, k)))
            for k in SCHEDULABLE[type(base)]}


@pytest.mark.parametrize("name", ["NTSMC1", "AVNTSMC"])
def test_gains_at_matches_numpy(name):
    base = ARM.gains[name]
    knots = (0.0, 0.1, 0.4, 1.0)
    w = _random_weights(base, knots, np.random.default_rng(0))
    sg = scheduled_gains(base, knots, weights=w)
    for tau in (-0.5, 0.0, 0.25, 0.4, 0.7, 3.0, np.asarray([0.05, 0.9]), np.asarray([2.0, -1.0])):
        g = gains_at(sg, jnp.asarray(tau))
        assert type(g) is type(base)
        taus = np.broadcast_to(tau, (2,))
        for k in base._fields:
            g0, got = np.asarray(getattr(base, k)), np.asarray(getattr(g, k))
            if k not in w:
                np.testing.assert_array_equal(got, g0)
            elif g0.ndim == 0:  # scalar bound: follows max_i τ_i
                want = g0 * np.exp(np.interp(np.max(taus), knots, w[k]))
                np.testing.assert_allclose(got, want, rtol=1e-14)
            else:
                want = g0 * np.exp([np.interp(taus[i], knots, w[k][:, i]) for i in range(2)])
                np.testing.assert_allclose(got, want, rtol=1e-14)


def _numpy_hats(knots, t):
    """φ_k(t) of the hat formula, plain NumPy: rising on [κ_{k-1}, κ_k], falling on
    [κ_k, κ_{k+1}], clamped outside the knots."""
    kn = np.asarray(knots, float)
    t = np.clip(np.asarray(t, float), kn[0], kn[-1])
    phi = np.zeros(t.shape + (kn.size,))
    for k in range(kn.size):
        if kn.size == 1:
            phi[..., k] = 1.0
        if k > 0:
            on = (t >= kn[k - 1]) & (t <= kn[k])
            phi[..., k] = np.where(on, (t - kn[k - 1]) / (kn[k] - kn[k - 1]), phi[..., k])
        if k < kn.size - 1:
            on = (t >= kn[k]) & (t <= kn[k + 1])
            phi[..., k] = np.where(on, (kn[k + 1] - t) / (kn[k + 1] - kn[k]), phi[..., k])
    return phi


@pytest.mark.parametrize("name", ["NTSMC1", "AVNTSMC"])
def test_fast_gains_at_is_the_hat_sum_on_the_sample_grid(name):
    """gains_at (two hats: index and interpolation) against g0·exp(Σ_k w_k φ_k(t)) summed
    over all 16 hats in NumPy, at every sample k·Ts of 0.6 s (knots over 0.5 s), and
    against the dense evaluation over the whole basis (per-DOF τ too)."""
    base = ARM.gains[name]
    knots = tuple(np.linspace(0.0, 0.5, 16))
    w = _random_weights(base, knots, np.random.default_rng(3))
    sg = scheduled_gains(base, knots, weights=w)
    t = np.arange(1200) * 5e-4
    fast = jax.vmap(lambda tau: gains_at(sg, tau))(jnp.asarray(t))
    dense = jax.vmap(lambda tau: gains_at_dense(sg, tau))(jnp.asarray(t))
    phi = _numpy_hats(knots, t)  # (N, K)
    for k in w:
        g0 = np.asarray(getattr(base, k))
        want = g0 * np.exp(phi @ np.asarray(w[k]))  # (N,) or (N, n)
        np.testing.assert_allclose(np.asarray(getattr(fast, k)), want, rtol=1e-13, err_msg=k)
        np.testing.assert_allclose(np.asarray(getattr(fast, k)),
                                   np.asarray(getattr(dense, k)), rtol=1e-15, err_msg=k)
    taus = np.random.default_rng(4).uniform(-0.2, 0.7, (50, 2))  # one τ per DOF
    fast = jax.vmap(lambda tau: gains_at(sg, tau))(jnp.asarray(taus))
    for k in w:
        g0, wk = np.asarray(getattr(base, k)), np.asarray(w[k])
        if g0.ndim == 0:  # a scalar bound follows max_i τ_i
            want = g0 * np.exp(_numpy_hats(knots, taus.max(1)) @ wk)
        else:
            want = g0 * np.exp(np.stack([_numpy_hats(knots, taus[:, i]) @ wk[:, i]
                                         for i in range(2)], axis=1))
        np.testing.assert_allclose(np.asarray(getattr(fast, k)), want, rtol=1e-13, err_msg=k)


def test_the_loops_sample_index_is_the_schedules_count():
    """The loop hands a time schedule its sample index k (shared by a batch); the law's own
    count gives the same rollout, bit for bit."""
    loop, sg = _soft_loop_and_gains("time")
    args = ARM.arguments(sg)[1:]
    fast = _rollout_fields(loop.rollout(sg, *args))
    loop._scheduled = False  # the law counts the samples itself
    counted = _rollout_fields(loop.rollout(sg, *args))
    for k, v in counted.items():
        np.testing.assert_array_equal(fast[k], v, err_msg=k)


# -- the constant case is today's law, bit for bit ----------------------------------------------
@pytest.mark.parametrize("variable", ["time", "error"])
@pytest.mark.parametrize("name", ["NTSMC2", "AVNTSMC"])
def test_one_knot_zero_weight_is_the_constant_rollout_bit_for_bit(name, variable):
    base = ARM.gains[name]
    sg = scheduled_gains(base, [0.0], variable=variable)  # K = 1, every gain, w = 0
    const = ARM.closed_loop(base, horizon=H)(*ARM.arguments(base))
    sched_loop = ARM.closed_loop(sg, horizon=H)
    assert controller_schedule(sched_loop.controller) == sg.schedule
    got = _rollout_fields(sched_loop(*ARM.arguments(sg)))
    for k, v in _rollout_fields(const).items():
        np.testing.assert_array_equal(got[k], v, err_msg=k)


def test_constant_gains_keep_the_plain_law():
    for g in ARM.gains.values():
        assert controller_schedule(controller_for(g, ARM.plant)) is None


# -- gradients, vmap, jit ---------------------------------------------------------------------
def _soft_loop_and_gains(variable):
    base = ARM.gains["AVNTSMC"]._replace(varsigma=jnp.asarray([0.05, 0.05]))
    knots = (0.0, 0.02, 0.05) if variable == "time" else (0.2, 0.6, 1.0)
    w = _random_weights(base, knots, np.random.default_rng(1))
    sg = scheduled_gains(base, knots, variable=variable,
                         weights={k: 0.3 * v for k, v in w.items()})
    return ARM.closed_loop(sg, horizon=H), sg


# The error-scheduled law's gradient check compiles its own programs (25 s on 2 cores): slow;
# the time-scheduled one runs by default.
@pytest.mark.parametrize("variable", ["time", pytest.param("error", marks=pytest.mark.slow)])
def test_gradient_wrt_weights_matches_central_differences(variable):
    loop, sg = _soft_loop_and_gains(variable)
    _, tp, mp, x0 = ARM.arguments(sg)

    def loss(weights):
        tr = loop.rollout(ScheduledGains(sg.base, weights, sg.schedule), tp, mp, x0)
        return jnp.mean(tr.e**2) + 1e-6 * jnp.mean(tr.u**2)

    grad = jax.jit(jax.grad(loss))(sg.weights)
    rng = np.random.default_rng(2)
    direction = {k: jnp.asarray(rng.normal(size=v.shape)) for k, v in sg.weights.items()}
    h = 1e-5
    shifted = lambda s: {k: sg.weights[k] + s * direction[k] for k in sg.weights}  # noqa: E731
    f = jax.jit(loss)
    fd = (f(shifted(h)) - f(shifted(-h))) / (2 * h)
    ad = sum(jnp.sum(grad[k] * direction[k]) for k in grad)
    assert float(jnp.abs(ad)) > 1e-8
    np.testing.assert_allclose(float(ad), float(fd), rtol=1e-5)


def test_jit_vmap_and_no_recompile_when_weights_change():
    loop, sg = _soft_loop_and_gains("time")
    args = ARM.arguments(sg)[1:]
    first = loop(sg, *args)
    other = ScheduledGains(sg.base, {k: 0.5 * v for k, v in sg.weights.items()}, sg.schedule)
    second = loop(other, *args)
    assert loop.compiled_count == 1
    assert not np.array_equal(np.asarray(first.u), np.asarray(second.u))
    batch = jax.tree.map(lambda a, b: jnp.stack([a, b]), sg, other)
    assert isinstance(batch, ScheduledGains) and batch.schedule == sg.schedule
    tr = jax.jit(jax.vmap(lambda g: loop.rollout(g, *args)))(batch)
    np.testing.assert_allclose(np.asarray(tr.u[0]), np.asarray(first.u), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(np.asarray(tr.u[1]), np.asarray(second.u), rtol=1e-12, atol=1e-9)


# -- inputs the loop refuses ------------------------------------------------------------------
def test_loop_refuses_gains_of_the_wrong_form():
    base = ARM.gains["AVNTSMC"]
    sg = scheduled_gains(base, [0.0, 0.5], ["lam"])
    with pytest.raises(GainsError, match="constant gains, got ScheduledGains"):
        ARM.closed_loop(base, horizon=H).check_inputs(sg, ARM.x0)
    sched_loop = ARM.closed_loop(sg, horizon=H)
    with pytest.raises(GainsError, match="needs ScheduledGains of AVNTSMCGains, got AVNTSMCGains"):
        sched_loop.check_inputs(base, ARM.x0)
    with pytest.raises(GainsError, match="follows Schedule"):
        sched_loop.check_inputs(scheduled_gains(base, [0.0, 1.0], ["lam"]), ARM.x0)
    with pytest.raises(GainsError, match="ScheduledGains of AVNTSMCGains, got ScheduledGains of"):
        sched_loop.check_inputs(scheduled_gains(ARM.gains["NTSMC1"], [0.0, 0.5], ["lam"]),
                                ARM.x0)


# -- the public JSON format ---------------------------------------------------------------------
def _sched_dict():
    sg = scheduled_gains(ARM.gains["AVNTSMC"], [0.0, 0.25, 0.5], ["lam", "d1"],
                         weights={"lam": [[0.7, 0.7], [0.3, 0.2], [0.0, 0.0]]})
    return gains_to_dict(sg)


@pytest.mark.parametrize("name", ["NTSMC1", "AVNTSMC"])
@pytest.mark.parametrize("variable", ["time", "error"])
def test_json_round_trip(tmp_path, name, variable):
    base = ARM.gains[name]
    knots = (0.0, 0.3, 1.0)
    sg = scheduled_gains(base, knots, variable=variable,
                         weights=_random_weights(base, knots, np.random.default_rng(3)))
    path = tmp_path / "g.json"
    save_gains(sg, path)
    d = json.loads(path.read_text())
    assert d["schedule"]["variable"] == variable and d["schedule"]["knots"] == list(knots)
    back = load_gains(path, n=2)
    assert isinstance(back, ScheduledGains) and back.schedule == sg.schedule
    for a, b in zip(jax.tree.leaves(sg), jax.tree.leaves(back), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert gains_to_dict(back) == d


def test_file_without_schedule_is_todays_format(tmp_path):
    g = ARM.gains["AVNTSMC"]
    d = gains_to_dict(g)
    assert set(d) == {"controller", *g._fields}
    path = tmp_path / "g.json"
    save_gains(g, path)
    assert type(load_gains(path)) is type(g)


@pytest.mark.parametrize("edit,match", [
    (lambda s: s.update(knots=[0.0, 0.5, 0.5]), "strictly increasing"),
    (lambda s: s.update(knots=[0.0, float("nan"), 1.0]), "finite"),
    (lambda s: s.update(knots=[]), "non-empty list"),
    (lambda s: s.update(variable="speed"), "variable must be one of"),
    (lambda s: s.update(extra=1), "unknown keys \\['extra'\\]"),
    (lambda s: s.pop("weights"), "missing 'weights'"),
    (lambda s: s["weights"].update(p=[[0, 0]] * 3), "cannot schedule \\['p'\\]"),
    (lambda s: s["weights"].update(lam=[0.1, 0.2, 0.3]), "expected \\(3, 2\\)"),
    (lambda s: s["weights"].update(lam=[[0.1, 0.2]] * 2), "expected \\(3, 2\\)"),
    (lambda s: s["weights"].update(lam=[[0.1, float("inf")]] * 3), "not finite"),
    (lambda s: s["weights"].update(lam=[[800.0, 0.0]] * 3), "finite and positive"),
    (lambda s: s["weights"].update(lam="fast"), "lists of numbers"),
])
def test_validation_errors(edit, match):
    d = _sched_dict()
    edit(d["schedule"])
    with pytest.raises(GainsError, match=match):
        gains_from_dict(d, n=2)


# -- the command line reads scheduled gains files ---------------------------------------------
@pytest.fixture
def sched_file(tmp_path):
    path = tmp_path / "sched.json"
    path.write_text(json.dumps(_sched_dict()))
    return path


def test_study_reads_a_scheduled_gains_file(tmp_path, sched_file):
    from vntsmc_cli import main

    out = tmp_path / "study"
    rc = main(["study", "--gains", str(sched_file), "--realizations", "4", "--horizon", "0.05",
               "--bands", "0", "--out", str(out)])  # the bands: test_study_input.py
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["controllers"]["sched"]["realizations"] == 4


@pytest.mark.slow  # the default run's time on a fresh machine: study's reading of the file is
# tested above
def test_reproduce_reads_a_scheduled_gains_file(tmp_path, sched_file):
    from vntsmc_cli import main

    out = tmp_path / "rep"
    rc = main(["reproduce", "--gains", str(sched_file), "--horizon", "0.05", "--no-variants",
               "--out", str(out)])
    assert rc == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["gains"]["SCHED"]["schedule"] == _sched_dict()["schedule"]


@pytest.mark.parametrize("variable", ["time", pytest.param("error", marks=pytest.mark.slow)])
def test_shared_gains_batch_metrics_equal_the_broadcast_ones(variable):
    """``batch_metrics(..., shared_gains=True)`` (the forward-only path of studies and the
    bench: a time schedule evaluated once per sample for the whole batch) gives the
    default's metrics, realization by realization, on a short non-chaotic window."""
    from vntsmc_jax import MetricsConfig, batch_metrics, study_loop
    from vntsmc_jax.uncertainty import default_uncertainty, sample_realizations

    _, sg = _soft_loop_and_gains(variable)
    real = sample_realizations(default_uncertainty(ARM), jax.random.key(2), 3, ARM)
    cfg = MetricsConfig(settle_time=0.01)
    for gains in (sg,):  # constant gains take the same two paths, without a schedule
        loop = study_loop(ARM, gains, horizon=H)
        f = jax.jit(batch_metrics, static_argnames=("loop", "config", "shared_gains"))
        a = f(loop, gains, real, cfg)
        b = f(loop, gains, real, cfg, shared_gains=True)
        for k, x, y in zip(a._fields, a, b, strict=True):
            np.testing.assert_allclose(np.asarray(y), np.asarray(x), rtol=1e-12, atol=1e-14,
                                       err_msg=k)
