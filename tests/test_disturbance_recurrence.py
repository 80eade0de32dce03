"""Disturbances advanced by rotation on the sample grid equal the direct evaluation.

The default arm disturbance (a sinusoid and 8 band-limited harmonics per channel) is
evaluated at every RK4 stage time of 8000 samples (4 s at 0.5 ms) both ways, in float64
and float32, and both are compared with an extended-precision (``np.longdouble``)
evaluation.  Measured on a 2-core CPU (``python tests/test_disturbance_recurrence.py``
prints the table): the worst absolute error against it, in N·m, over 16 realizations ×
8000 samples × 3 stages × 2 channels (the amplitudes sum to ``Σ_j |a_j| <= 4`` N·m: a
sinusoid up to 2 and 8 harmonics of 0.5·√(2/8) on the first joint):

=========  ==================  ==================  =====================  ==============
dtype      rotation, M = 64    direct              |rotation − direct|    no re-anchoring
=========  ==================  ==================  =====================  ==============
float64    4.4e-14             4.3e-14             8.0e-14                7.5e-13
float32    2.6e-05             2.7e-05             4.1e-05                4.7e-04
=========  ==================  ==================  =====================  ==============

(``M = REANCHOR_EVERY``; the last column re-anchors never, to show the drift re-anchoring
removes).  Both evaluations are limited by the rounding of the argument ``ω t`` (about
``|ω t|`` ulp, growing with ``t``), so the rotation is as accurate as the direct evaluation.
The closed loop itself is chaotic at round-off level past a few tenths of a second (see
``tests/test_bench_cli.py``), so whole loops are compared on a linear plant (any horizon)
and on the arm inside its deterministic window.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import vntsmc_jax as vj
import vntsmc_jax._disturbance as dist
from vntsmc_jax import MetricsConfig, batch_metrics, get_scenario, study_loop
from vntsmc_jax.uncertainty import (
    Uncertainty,
    default_uncertainty,
    disturbance_torque,
    sample_realizations,
)

if __name__ == "__main__":  # as tests/conftest.py, before any array is created
    jax.config.update("jax_enable_x64", True)

SC = get_scenario("arm")
DT = 5e-4
N = 8000  # 4 s
F64_ROT_DIRECT = 2e-13  # |rotation - direct|, float64 (measured 8.0e-14)
F32_ROT_DIRECT = 1e-4  # float32 (measured 4.1e-5)


def _realizations(num=16, key=0):
    return sample_realizations(default_uncertainty(SC), jax.random.key(key), num, SC)


def _stage_values(params, dtype, num_steps=N):
    """Both evaluations at every stage time ``t_k + τ``, ``τ ∈ {0, Ts/2, Ts}``, of one
    realization, the recurrence driven as ``ClosedLoop.step`` drives it."""
    d = disturbance_torque
    offsets = dist.stage_offsets(d, DT, "rk4", 1)
    p = jax.tree.map(lambda v: v.astype(dtype), params)

    def body(ph, k):
        t = k * DT
        rot, ph = d.sample(p, ph, k, t, offsets)
        direct = jnp.stack([d.direct(p, t if tau == 0.0 else t + tau) for tau in (0.0,) + offsets])
        return ph, (rot, direct)

    ph0 = d.phasors(p, jnp.zeros((), dtype), offsets)
    return jax.lax.scan(body, ph0, jnp.arange(num_steps))[1]


def _both(params, dtype):
    f = jax.jit(jax.vmap(_stage_values, in_axes=(0, None)), static_argnums=1)
    rot, direct = f(params, dtype)
    return np.asarray(rot, np.float64), np.asarray(direct, np.float64)


def _reference(params):
    """Extended-precision values at the same stage times: (B, N, 3, n)."""
    L = np.longdouble
    a, w, phi = (np.asarray(v, np.float64).astype(L)
                 for v in (params.amplitude, params.omega, params.phase))
    k = np.arange(N).astype(L)
    out = []
    for tau in (0.0, DT / 2, DT):
        arg = w[:, None] * (k * L(DT) + L(tau))[None, :, None, None] + phi[:, None]
        out.append((a[:, None] * np.sin(arg)).sum(axis=2))
    return np.stack(out, axis=2).astype(np.float64)


EXTENDED = np.finfo(np.longdouble).eps < 1e-18


def test_stage_offsets_follow_the_integrator():
    d = disturbance_torque
    assert dist.stage_offsets(d, DT, "rk4", 1) == (DT / 2, DT)
    assert dist.stage_offsets(d, DT, "euler", 1) == (DT,)
    assert dist.stage_offsets(d, DT, "rk4", 2) is None  # traced stage times: direct
    assert dist.stage_offsets(disturbance_torque.direct, DT, "rk4", 1) is None
    assert dist.stage_offsets(None, DT, "rk4", 1) is None


@pytest.mark.parametrize("dtype,tol", [(jnp.float64, F64_ROT_DIRECT),
                                       (jnp.float32, F32_ROT_DIRECT)])
def test_rotation_equals_direct_over_4s(dtype, tol):
    params = _realizations().disturbance_params
    rot, direct = _both(params, dtype)
    assert rot.shape == (16, N, 3, 2)
    assert np.abs(rot - direct).max() <= tol
    if EXTENDED:  # no less accurate than the direct evaluation
        ref = _reference(params)
        assert np.abs(rot - ref).max() <= 1.5 * np.abs(direct - ref).max()


@pytest.mark.skipif(not EXTENDED, reason="needs an extended-precision np.longdouble")
def test_reanchoring_removes_the_drift(monkeypatch):
    params = _realizations(4).disturbance_params
    ref = _reference(params)
    anchored, direct = _both(params, jnp.float32)
    monkeypatch.setattr(dist, "REANCHOR_EVERY", 10**9)
    drifting, _ = _both(params, jnp.float32)
    err = lambda v: np.abs(v - ref).max()  # noqa: E731
    assert err(anchored) <= 1.5 * err(direct) and err(drifting) > 4 * err(direct)


class _Damped(NamedTuple):
    stiffness: jax.Array
    damping: jax.Array


def _linear_loop(disturbance, **config):
    """A damped oscillator per channel, ``x2' = -k x1 - c x2 + u + d``, with the torque
    saturated at 1e-12: the state is a linear filter of the disturbance (no chaos)."""
    plant = vj.Plant(
        n=2, f1=lambda p, x1, x2: x2,
        f2=lambda p, x1, x2: -p.stiffness * x1 - p.damping * x2,
        G=lambda p, x1, x2: jnp.eye(2), name="oscillator")
    ref = vj.sinusoid_reference(jnp.ones(2), jnp.pi * jnp.ones(2))
    params = _Damped(jnp.asarray([40.0, 90.0]), jnp.asarray([1.0, 2.0]))
    loop = vj.ClosedLoop(plant, vj.ntsmc(plant), ref, sampling_period=DT, saturation=1e-12,
                         disturbance=disturbance, **config)
    return loop, params


@pytest.mark.parametrize("integrator", ["rk4", pytest.param("euler", marks=pytest.mark.slow)])
def test_loop_with_rotation_equals_direct_on_a_linear_plant(integrator):
    real = jax.tree.map(lambda v: v[3], _realizations())
    gains = SC.gains["NTSMC2"]
    x0 = vj.PlantState(jnp.zeros(2), jnp.zeros(2))
    out = {}
    for name, d in (("rotation", disturbance_torque), ("direct", disturbance_torque.direct)):
        loop, params = _linear_loop(d, horizon=4.0, record_every=10, integrator=integrator)
        carry = loop.init(gains, x0, real.disturbance_params)
        assert (carry.disturbance is not None) == (name == "rotation")
        out[name] = loop(gains, params, params, x0, real.disturbance_params)
    for field in ("x1", "x2"):
        a = np.asarray(getattr(out["rotation"], field))
        b = np.asarray(getattr(out["direct"], field))
        assert np.abs(b).max() > 1e-3  # the disturbance moves the state
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.abs(b).max(), err_msg=field)


def test_arm_study_equals_direct_in_the_deterministic_window():
    """0.2 s (400 samples, re-anchored 7 times) of the default arm study, both ways."""
    r = _realizations(4, key=3)
    g = SC.gains["AVNTSMC"]
    cfg = MetricsConfig(settle_time=0.05)
    rot = batch_metrics(study_loop(SC, g, horizon=0.2), g, r, cfg)
    direct = batch_metrics(study_loop(SC, g, horizon=0.2, disturbance=disturbance_torque.direct),
                           g, r, cfg)
    for name in rot._fields:
        np.testing.assert_allclose(np.asarray(getattr(rot, name)),
                                   np.asarray(getattr(direct, name)), rtol=1e-9, atol=1e-12,
                                   err_msg=name)


@pytest.mark.slow  # ~30 s of compilation on 2 cores
def test_gradients_through_the_rotation():
    """Gains (what tuning differentiates) and the disturbance's own params."""
    r = _realizations(1, key=1)
    g = SC.gains["NTSMC2"]
    cfg = MetricsConfig(settle_time=0.02)
    grads = {}
    for name, d in (("rotation", disturbance_torque), ("direct", disturbance_torque.direct)):
        loop = study_loop(SC, g, horizon=0.04, disturbance=d)  # 80 samples: re-anchored twice

        def loss(gains, dp, loop=loop):
            m = batch_metrics(loop, gains, r._replace(disturbance_params=dp), cfg)
            return jnp.mean(m.rms_error) + jnp.mean(m.effort)

        grads[name] = jax.jit(jax.grad(loss, argnums=(0, 1)))(g, r.disturbance_params)
    gr, dr = grads["rotation"], grads["direct"]
    for a, b in zip(jax.tree.leaves(gr[0]), jax.tree.leaves(dr[0]), strict=True):
        assert np.all(np.isfinite(a))
        np.testing.assert_allclose(a, b, rtol=1e-7, atol=1e-12)
    for field in ("amplitude", "omega", "phase"):
        a, b = np.asarray(getattr(gr[1], field)), np.asarray(getattr(dr[1], field))
        assert np.all(np.isfinite(a)) and np.abs(a).max() > 0
        np.testing.assert_allclose(a, b, rtol=1e-7, atol=1e-12 * np.abs(b).max(), err_msg=field)


@pytest.mark.slow  # the default run's time on a fresh machine: the float32 loop's
# rotation is checked against the direct disturbance over 4 s above
def test_float32_loop_and_no_harmonics():
    g = jax.tree.map(lambda v: jnp.asarray(v, jnp.float32), SC.gains["AVNTSMC"])
    r = jax.tree.map(lambda v: v.astype(jnp.float32)
                     if jnp.issubdtype(v.dtype, jnp.floating) else v, _realizations(2))
    loop = study_loop(SC, g, horizon=0.05)
    carry = loop.init(g, jax.tree.map(lambda v: v[0], r.x0),
                      jax.tree.map(lambda v: v[0], r.disturbance_params))
    assert carry.disturbance.sin.dtype == jnp.float32
    cfg = MetricsConfig(settle_time=0.02)
    rot = batch_metrics(loop, g, r, cfg)
    direct = batch_metrics(study_loop(SC, g, horizon=0.05, disturbance=disturbance_torque.direct),
                           g, r, cfg)
    assert rot.rms_error.dtype == jnp.float32
    np.testing.assert_allclose(rot.rms_error, direct.rms_error, rtol=1e-4)
    # no harmonics (the bench's uncertainty): the loop evaluates the disturbance directly
    free = sample_realizations(Uncertainty(x1_spread=(0.1, 0.1)), jax.random.key(0), 1, SC)
    one = jax.tree.map(lambda v: v[0], free)
    assert study_loop(SC, "AVNTSMC", horizon=0.01).init(
        SC.gains["AVNTSMC"], one.x0, one.disturbance_params).disturbance is None


def _table():
    params = _realizations().disturbance_params
    ref = _reference(params) if EXTENDED else None
    rows = []
    for dtype in (jnp.float64, jnp.float32):
        rot, direct = _both(params, dtype)
        saved = dist.REANCHOR_EVERY
        dist.REANCHOR_EVERY = 10**9
        try:
            drifting, _ = _both(params, dtype)
        finally:
            dist.REANCHOR_EVERY = saved
        err = (lambda v: np.abs(v - ref).max()) if EXTENDED else (lambda v: float("nan"))
        rows.append(f"{dtype.__name__}: rotation (M = {saved}) {err(rot):.1e}, direct "
                    f"{err(direct):.1e}, |rotation - direct| {np.abs(rot - direct).max():.1e}, "
                    f"no re-anchoring {err(drifting):.1e}")
    return rows


if __name__ == "__main__":  # the table of the module docs
    print("\n".join(_table()))
