"""Throughput benchmark of the batched study (``vntsmc bench``).

For each batch size: compile time (``jit(...).lower(...).compile()``), then the
forward time of :func:`~vntsmc_jax.batch_metrics` (best of ``repeats``, after
compilation), realization-steps per second, the same study by a plain NumPy loop (one
realization at a time, :func:`numpy_rollout`) and the ratio, and ``value_and_grad`` of a
batched loss (mean settled RMS error) w.r.t. the gains: its time, its ratio to the
forward time and its peak memory (XLA's buffer assignment: arguments + outputs +
temporaries; the two-level checkpoint of :mod:`vntsmc_jax._batch` keeps it
``O(B·(N/m + m))`` carries).

The batch is sharded over ``jax.devices()`` (:func:`~vntsmc_jax.shard_batch`); on a
CPU host ``vntsmc bench`` asks XLA for one host device per core
(``--xla_force_host_platform_device_count``, set for the bench process only), so the
scan runs on every core, while the NumPy loop runs on one.  ``devices`` in the result
says how many were used.

Realizations: the paper's arm, AVNTSMC, ``true_params`` of the default uncertainty
model and its initial-state spread (no disturbance, no measurement noise, so the NumPy
loop computes exactly the same thing).

>>> r = run_benchmark(batches=(2,), horizon=0.01, numpy_steps=10, grad=False)
>>> sorted(r[0])[:3]
['batch', 'compile_s', 'dtype']
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from vntsmc_jax import (
    MetricsConfig,
    Uncertainty,
    batch_metrics,
    default_uncertainty,
    get_scenario,
    sample_realizations,
    shard_batch,
    study_loop,
)

__all__ = ["numpy_rollout", "run_benchmark"]


def numpy_rollout(gains: dict, k_true, k_model, q0, dq0, num_steps: int, dt: float = 5e-4,
                  saturation: float = 80.0) -> np.ndarray:
    """AVNTSMC on the paper's arm, a plain NumPy loop (RK4, ZOH); returns e (N, 2).

    ``gains``: ``{name: (2,) array}`` of :class:`~vntsmc_jax.AVNTSMCGains` fields.
    """
    p, q, lam, vs = (np.asarray(gains[k], float) for k in ("p", "q", "lam", "varsigma"))
    d = np.stack([np.asarray(gains[k], float) for k in ("d1", "d2", "d3")])
    b = np.stack([np.asarray(gains[k], float) for k in ("b1_0", "b2_0", "b3_0")])
    r = p / q
    kt, km = np.asarray(k_true, float), np.asarray(k_model, float)

    def mass(k, x):
        c2 = np.cos(x[1])
        return np.array([[k[0] + 2 * k[1] * c2, k[2] + k[1] * c2], [k[2] + k[1] * c2, k[2]]])

    def bias(k, x, v):
        h = k[1] * np.sin(x[1])
        s12 = np.sin(x[0] + x[1])
        return np.array([-h * v[1] * v[0] - h * v[1] * v[1] + k[3] * np.sin(x[0]) + k[4] * s12,
                         h * v[0] * v[0] + k[4] * s12])

    def accel(x, v, tau):
        return np.linalg.solve(mass(kt, x), tau - bias(kt, x, v))

    x, v = np.asarray(q0, float).copy(), np.asarray(dq0, float).copy()
    errors = np.empty((num_steps, 2))
    for k in range(num_steps):
        t = k * dt
        xd = np.sin(np.pi * t) * np.ones(2)
        dxd = np.pi * np.cos(np.pi * t) * np.ones(2)
        ddxd = -np.pi**2 * np.sin(np.pi * t) * np.ones(2)
        e, de = x - xd, v - dxd
        errors[k] = e
        ade = np.abs(de)
        s = e + lam * np.sign(de) * ade**r
        xi = ade ** (r - 1)
        psi = s * xi / (np.abs(s * xi) + vs) ** 2
        ns, n1, n2 = np.linalg.norm(s), np.linalg.norm(x), np.linalg.norm(v)
        common = ns * np.max(xi)
        gamma = b[0] + b[1] * n1 + b[2] * n2**2
        w = psi * gamma * common + np.sign(de) * ade ** (2 - r) / (r * lam) - ddxd
        tau = np.clip(-mass(km, x) @ w + bias(km, x, v), -saturation, saturation)
        b = b + dt * d * (r * lam * common) * np.array([[1.0], [n1], [n2**2]])
        k1x, k1v = v, accel(x, v, tau)
        k2x, k2v = v + dt / 2 * k1v, accel(x + dt / 2 * k1x, v + dt / 2 * k1v, tau)
        k3x, k3v = v + dt / 2 * k2v, accel(x + dt / 2 * k2x, v + dt / 2 * k2v, tau)
        k4x, k4v = v + dt * k3v, accel(x + dt * k3x, v + dt * k3v, tau)
        x = x + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        v = v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return errors


def _peak_bytes(compiled) -> int | None:
    try:
        ma = compiled.memory_analysis()
        return int(ma.argument_size_in_bytes + ma.output_size_in_bytes + ma.temp_size_in_bytes)
    except Exception:  # noqa: BLE001 - not every backend reports it
        return None


def _best(fn, repeats):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t)
    return min(times)


def run_benchmark(batches=(1, 64, 1024), horizon: float = 4.0, dtype: str = "float64",
                  repeats: int = 2, numpy_steps: int = 2000, grad: bool = True,
                  progress=None) -> list[dict]:
    """One result dict per batch size (see module docs); key ``forward_realization_steps_per_s``."""
    if dtype not in ("float32", "float64"):
        raise ValueError(f"dtype must be float32 or float64, got {dtype!r}")
    say = progress or (lambda s: None)
    sc = get_scenario("arm")
    base = default_uncertainty(sc)
    unc = Uncertainty(true_params=base.true_params, x1_spread=base.x1_spread,
                      x2_spread=base.x2_spread)
    gains = sc.gains["AVNTSMC"]
    loop = study_loop(sc, gains, horizon=horizon)
    settle = min(1.5, 0.5 * horizon)
    config = MetricsConfig(settle_time=settle)
    cast = (lambda t: jax.tree.map(  # noqa: E731
        lambda v: v.astype(jnp.float32) if jnp.issubdtype(v.dtype, jnp.floating) else v, t)
        ) if dtype == "float32" else (lambda t: t)
    g = cast(gains)
    steps = loop.num_steps

    # The NumPy loop: one realization, numpy_steps samples (its rate does not depend on B).
    r1 = sample_realizations(unc, jax.random.key(0), 1, sc)
    kt = [float(np.asarray(getattr(r1.true_params, f))[0]) for f in ("k1", "k2", "k3", "k4", "k5")]
    km = [float(np.asarray(getattr(sc.model_params, f))) for f in ("k1", "k2", "k3", "k4", "k5")]
    gd = {k: np.asarray(v) for k, v in gains._asdict().items()}
    n_np = min(numpy_steps, steps)
    t = time.perf_counter()
    numpy_rollout(gd, kt, km, np.asarray(r1.x0.x1[0]), np.asarray(r1.x0.x2[0]), n_np)
    numpy_rate = n_np / (time.perf_counter() - t)
    say(f"numpy loop: {numpy_rate:,.0f} steps/s")

    fwd = jax.jit(lambda g, r: batch_metrics(loop, g, r, config))

    def loss(g, r):
        m = batch_metrics(loop, g, r, config)
        w = (~m.diverged).astype(m.rms_error.dtype)
        return jnp.sum(w * jnp.sum(m.rms_error_settled, axis=-1)) / jnp.maximum(jnp.sum(w), 1.0)

    vg = jax.jit(jax.value_and_grad(loss))
    out = []
    for batch in batches:
        real, _ = shard_batch(cast(sample_realizations(unc, jax.random.key(1), batch, sc)))
        t = time.perf_counter()
        compiled = fwd.lower(g, real).compile()
        compile_s = time.perf_counter() - t
        forward_s = _best(lambda c=compiled, r=real: c(g, r), repeats)
        rate = batch * steps / forward_s
        res = {"batch": batch, "steps": steps, "dtype": dtype, "devices": len(jax.devices()),
               "compile_s": compile_s, "forward_s": forward_s,
               "forward_realization_steps_per_s": rate,
               "numpy_realization_steps_per_s": numpy_rate,
               "speedup_vs_numpy": rate / numpy_rate,
               "forward_peak_bytes": _peak_bytes(compiled)}
        # Changing realizations and gains must not recompile.
        # (``lower().compile()`` bypasses the jit cache: one call fills it for this shape.)
        real2, _ = shard_batch(cast(sample_realizations(unc, jax.random.key(2), batch, sc)))
        jax.block_until_ready(fwd(g, real))
        before = fwd._cache_size()
        jax.block_until_ready(fwd(g, real2))
        jax.block_until_ready(fwd(jax.tree.map(lambda v: v * 1.01, g), real2))
        res["recompiled"] = fwd._cache_size() > before
        if grad:
            t = time.perf_counter()
            cg = vg.lower(g, real).compile()
            res["grad_compile_s"] = time.perf_counter() - t
            res["value_and_grad_s"] = _best(lambda c=cg, r=real: c(g, r), repeats)
            res["grad_over_forward"] = res["value_and_grad_s"] / forward_s
            res["grad_peak_bytes"] = _peak_bytes(cg)
        say(f"batch {batch}: {rate:,.0f} realization-steps/s")
        out.append(res)
    return out
