"""Streaming batched metrics vs an independent NumPy loop, divergence, gradients, sharding."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from chaos import MIN_SAMPLES, realization_arguments, reference_window
from reference_numpy import PAPER_GAINS

from vntsmc_jax import MetricsConfig, batch_metrics, get_scenario, study_loop, summarize
from vntsmc_jax.uncertainty import Uncertainty, default_uncertainty, sample_realizations

SC = get_scenario("arm")
H = 0.3
CFG = MetricsConfig(settle_time=0.1, tolerance=0.05)


def _numpy_metrics(e, tau, u_raw_sat, dt, late_from, tol):
    n_steps = e.shape[0]
    t_next = (np.arange(n_steps) + 1) * dt
    out = {
        "rms_error": np.sqrt(np.mean(e**2, 0)),
        "max_error": np.abs(e).max(0),
        "rms_error_settled": np.sqrt(np.mean(e[late_from:] ** 2, 0)),
        "max_error_settled": np.abs(e[late_from:]).max(0),
        "peak_torque": np.abs(tau).max(0),
        "rms_torque": np.sqrt(np.mean(tau**2, 0)),
        "saturated_fraction": u_raw_sat.mean(0),
        "torque_variation": np.abs(np.diff(tau, axis=0)).sum(0) / (n_steps * dt),
        "overshoot": max(0.0, float(np.max(-np.sign(e[0, 0]) * e[:, 0]))),
    }
    st = []
    for i in range(e.shape[1]):
        out_idx = np.nonzero(np.abs(e[:, i]) > tol)[0]
        st.append(t_next[out_idx[-1]] if out_idx.size else 0.0)
    out["settle_time"] = np.asarray(st)
    return out


def test_metrics_match_independent_numpy_loop_over_realizations():
    u = Uncertainty(true_params=default_uncertainty(SC).true_params, x1_spread=(0.1, 0.1),
                    x2_spread=(0.2, 0.2))
    r = sample_realizations(u, jax.random.key(7), 3, SC)
    # Chattering amplifies round-off: the metrics are compared over a horizon inside every
    # realization's deterministic window, measured on the NumPy loop (up to h_max; at least
    # MIN_SAMPLES of it past the settling time).
    for name, h_max, cfg in (("NTSMC2", H, CFG), ("AVNTSMC", 0.1, MetricsConfig(0.02, 0.05))):
        kind = "avntsmc" if name == "AVNTSMC" else "ntsmc"
        minimum = int(round(cfg.settle_time / 5e-4)) + MIN_SAMPLES
        runs = [reference_window(kind, PAPER_GAINS[name], h_max, minimum=minimum,
                                 **realization_arguments(r, b)) for b in range(3)]
        steps = min(window for _, window in runs)
        loop = study_loop(SC, name, horizon=steps * 5e-4)
        assert loop.num_steps == steps
        m = batch_metrics(loop, SC.gains[name], r, cfg)
        for b, (ref, _) in enumerate(runs):
            ref = {k: v[:steps] for k, v in ref.items()}
            # the law's raw output is saturated iff the applied torque sits on the limit
            sat = np.abs(ref["tau"]) >= 80.0
            late = int(round(cfg.settle_time / 5e-4))
            want = _numpy_metrics(ref["e"], ref["tau"], sat, 5e-4, late, cfg.tolerance)
            for key, v in want.items():
                # chattering torque sums amplify round-off (different but equal-to-ulp sin)
                rtol = 1e-3 if "torque" in key else 1e-6
                np.testing.assert_allclose(np.asarray(getattr(m, key)[b]), v, rtol=rtol,
                                           atol=1e-7, err_msg=f"{name} {key} realization {b}")
        assert not np.any(np.asarray(m.diverged))


def test_divergence_is_flagged_and_summary_stays_finite():
    r = sample_realizations(Uncertainty(x2_spread=(3.0, 3.0)), jax.random.key(0), 8, SC)
    loop = study_loop(SC, "NTSMC3", horizon=H, divergence_bound=4.0)
    m = batch_metrics(loop, SC.gains["NTSMC3"], r, CFG)
    div = np.asarray(m.diverged)
    assert div.any() and (~div).any()
    assert np.all(np.isfinite(np.asarray(m.divergence_time)[div]))
    assert np.all(np.isinf(np.asarray(m.divergence_time)[~div]))
    for k, v in m._asdict().items():
        if k != "divergence_time":
            assert np.all(np.isfinite(np.asarray(v))), k
    s = summarize(m)
    assert s["diverged"] == int(div.sum())
    kept = np.asarray(m.rms_error)[~div].mean(0)
    np.testing.assert_allclose(s["metrics"]["rms_error"]["mean"], kept)


@pytest.mark.slow
def test_gradient_matches_central_differences_and_no_recompile():
    sc_r = sample_realizations(default_uncertainty(SC), jax.random.key(1), 4, SC)
    loop = study_loop(SC, "AVNTSMC", horizon=0.02)
    g0 = SC.gains["AVNTSMC"]._replace(varsigma=jnp.asarray([0.5, 0.5]))
    cfg = MetricsConfig(settle_time=0.01)

    def loss(lam):
        m = batch_metrics(loop, g0._replace(lam=lam), sc_r, cfg)
        return jnp.mean(m.rms_error ** 2)

    traces = []

    def traced_loss(lam):  # the Python body runs once per trace (= per compilation)
        traces.append(lam.shape)
        return loss(lam)

    f = jax.jit(jax.value_and_grad(traced_loss))
    lam = jnp.asarray([1.0, 1.2])
    _, grad = f(lam)
    h = 1e-5
    for i in range(2):
        e = jnp.zeros(2).at[i].set(h)
        fd = (loss(lam + e) - loss(lam - e)) / (2 * h)
        np.testing.assert_allclose(grad[i], fd, rtol=1e-4)
    f(lam * 1.1)
    assert len(traces) == 1  # new gains, same shapes: no retrace, no recompilation


# The sharded batch against the plain one on two host devices: tests/test_two_host_devices.py
# (one child process with the split evaluation of the tuning problem).
