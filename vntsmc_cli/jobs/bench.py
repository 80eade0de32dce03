"""Throughput benchmark of the batched study (``vntsmc bench``).

For each batch size:

* **compile times**, cold and warm, of the forward (``compile_s``, ``compile_warm_s``) and
  of ``value_and_grad`` (``grad_compile_s``, ``grad_compile_warm_s``).  *Cold*: JAX's
  persistent compilation cache points at a fresh, empty temporary directory, so tracing,
  lowering and the XLA compilation are all timed.  *Warm*: the same program again after
  :func:`jax.clear_caches`, its executable loaded from that persistent cache (what a second
  ``vntsmc study`` or ``vntsmc tune`` in the same configuration pays).  The forward is
  ``jit(...).lower(...).compile()``, traced and lowered again when warm; the gradient goes
  through the export cache (:mod:`vntsmc_jax.export_cache`, as the tuner's programs do):
  cold it is traced, exported and compiled, warm the exported program is loaded instead of
  traced (``grad_compile_warm_from_export``), and ``grad_compile_warm_retrace_s`` is what a
  warm start paid without the export cache (traced and lowered again, the executable from
  the persistent cache).  ``compile_warm_from_cache`` / ``grad_compile_warm_from_cache``
  say whether the warm compile was indeed a persistent-cache hit (``jax.monitoring``
  events), and ``compile_warm_trace_s`` / ``grad_compile_warm_trace_s`` how long JAX's
  Python tracing of the program takes when warm;
* the forward time of :func:`~vntsmc_jax.batch_metrics` (best of ``repeats`` calls and
  ``repeats`` more that alternate with the study's below, after compilation),
  realization-steps per second, the same study by a plain NumPy loop (one realization at a
  time, :func:`numpy_rollout`) and the ratio ``speedup_vs_numpy``;
* ``recompiled``: whether new realizations or new gains of the same shapes retraced the
  jitted forward (a trace counter in its Python body);
* ``value_and_grad`` of a batched loss (mean settled RMS error) w.r.t. the gains: its time
  (its calls alternating with as many forward calls), its ratio to the best forward time
  and its peak memory (XLA's buffer assignment: arguments + outputs + temporaries; the √N
  block checkpoint of :func:`~vntsmc_jax.drive` keeps it ``O(B·(N/m + m))`` carries);
* ``metrics_dtype`` (the dtype the streamed metrics came back in) and ``loss``, the batched
  loss at the benchmark's gains, to compare precisions;
* what a ``vntsmc study`` waits for: the same forward on realizations of the scenario's
  full default uncertainty model (:func:`~vntsmc_jax.default_uncertainty`: for the arm
  also a payload, a sinusoidal and a band-limited disturbance torque), same batch and
  horizon: ``study_s``, ``study_realization_steps_per_s`` and its ratio to the
  disturbance-free forward rate, ``study_over_forward``.  ``study_disturbance`` says how
  the loop evaluated the disturbance: ``"rotation"`` (the default: advanced on the sample
  grid, :mod:`vntsmc_jax._disturbance`) or ``"direct"`` (``sin`` at every RK4 stage,
  ``direct_disturbance=True``, for comparison);
* the scheduled law (``schedule_knots`` > 0): the same forward with the gains on a
  ``schedule_knots``-knot time schedule of every AVNTSMC gain the law may schedule (knots
  over the settle time, fixed non-zero weights), its calls alternating with as many
  constant-gain forward calls: ``scheduled_forward_s``,
  ``scheduled_realization_steps_per_s`` and ``scheduled_over_forward``, its rate over the
  constant law's (same batch, same run);
* what a scheduled ``vntsmc tune`` waits for (with ``grad``; ``schedule_knots=0`` skips it):
  the tuner's own programs (:class:`~tuning.evaluator.ProblemEvaluator` of a
  :class:`~tuning.problem.TuningProblem`, one candidate) for a ``schedule_knots``-knot time
  schedule of every AVNTSMC gain the law may schedule (knots over the settle time, as
  ``vntsmc tune --schedule K`` spreads them), on the same realizations and horizon:
  ``schedule_grad_compile_s`` and ``schedule_grad_compile_warm_s`` (cold and warm as the
  gradient's above, with ``schedule_grad_compile_warm_from_export``,
  ``schedule_grad_compile_warm_retrace_s`` and ``schedule_grad_compile_warm_trace_s``),
  ``schedule_forward_s``, ``schedule_value_and_grad_s`` and ``schedule_grad_over_forward``,
  the time of its objective-and-gradient call over that of its forward (objective only)
  call.

The batch is sharded over ``jax.devices()`` (:func:`~vntsmc_jax.shard_batch`); on a
CPU host ``vntsmc bench`` asks XLA for one host device per core
(``--xla_force_host_platform_device_count``, set for the bench process only), so the
scan runs on every core, while the NumPy loop runs on one.  ``devices`` in the result
says how many were used.

Realizations of the forward: the paper's arm, AVNTSMC, ``true_params`` of the default
uncertainty model and its initial-state spread (no disturbance, no measurement noise, so
the NumPy loop computes exactly the same thing).  ``dtype="float32"`` casts gains and
realizations to float32; the loop then runs in float32 (the scan carry keeps the state's
dtype).

>>> r = run_benchmark(batches=(2,), horizon=0.01, dtype="float32", numpy_steps=10, grad=False)
>>> sorted(r[0])[:3]
['batch', 'compile_s', 'compile_warm_from_cache']

:func:`bench_job` runs :func:`run_benchmark` for a :class:`~vntsmc_cli.jobs.specs.BenchSpec`
(``vntsmc bench``), writes ``bench.json`` and prints a line per batch size.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental.compilation_cache import compilation_cache

from vntsmc_jax import (
    MetricsConfig,
    Uncertainty,
    batch_metrics,
    default_uncertainty,
    get_scenario,
    require_float64,
    sample_realizations,
    shard_batch,
    study_loop,
)
from vntsmc_jax.export_cache import compile_cached
from vntsmc_jax.uncertainty import disturbance_torque

from .._jax_setup import use_host_devices
from .specs import BenchSpec

__all__ = ["BenchSpec", "bench_job", "numpy_rollout", "run_benchmark"]

D = BenchSpec()

#: ``jax.monitoring`` event of a persistent compilation cache hit.
CACHE_HIT_EVENT = "/jax/compilation_cache/cache_hits"


def bench_uncertainty(sc) -> tuple[Uncertainty, Uncertainty]:
    """The bench's two uncertainty models on scenario ``sc``: ``(study, forward)``.

    ``study`` is the scenario's default model (disturbance and measurement noise
    included); ``forward`` keeps its parameter and initial-state spreads without either,
    the disturbance-free loop the forward and gradient timings run.  The benchmarks under
    ``benchmarks/`` that time the bench's programs take them from here.
    """
    base = default_uncertainty(sc)
    return base, Uncertainty(true_params=base.true_params, x1_spread=base.x1_spread,
                             x2_spread=base.x2_spread)


def numpy_rollout(gains: dict, k_true, k_model, q0, dq0, num_steps: int, dt: float = 5e-4,
                  saturation: float = 80.0) -> np.ndarray:
    """AVNTSMC on the paper's arm, a plain NumPy loop (RK4, ZOH); returns e (N, 2).

    The denominator of ``speedup_vs_numpy``: the defaults of ``docs/equations.md`` (the
    paper's Coriolis matrix,
    measured velocity in the model's Coriolis term, spectral norms), the smoothed switching
    vector (47), forward-Euler adaptation (33)-(35) after the torque is computed.

    Args:
        gains: ``{name: (2,) array}`` of :class:`~vntsmc_jax.AVNTSMCGains` fields.
        k_true, k_model: the arm's ``(k1, ..., k5)`` of the plant and of the controller.
        q0, dq0: initial joint angles and rates.
        num_steps: samples to simulate.
        dt: sampling period (s).
        saturation: torque limit (N·m) on each joint.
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


@contextlib.contextmanager
def _fresh_persistent_cache():
    """Point JAX's persistent compilation cache at a new empty directory (every program
    cached, whatever its compile time); restore the previous settings afterwards."""
    names = ("jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs",
             "jax_persistent_cache_min_entry_size_bytes")
    before = {k: getattr(jax.config, k) for k in names}
    path = tempfile.mkdtemp(prefix="vntsmc-bench-xla-")
    try:
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
        compilation_cache.reset_cache()  # the cache reads its directory once: re-read it
        yield path
    finally:
        for k, v in before.items():
            jax.config.update(k, v)
        compilation_cache.reset_cache()
        shutil.rmtree(path, ignore_errors=True)


class _CacheHits:
    """Counts persistent-cache hits (``jax.monitoring`` events) while active."""

    def __init__(self):
        self.count = 0

    def __call__(self, event: str, **kwargs) -> None:
        if event == CACHE_HIT_EVENT:
            self.count += 1

    def __enter__(self):
        jax.monitoring.register_event_listener(self)
        return self

    def __exit__(self, *exc):
        jax.monitoring.unregister_event_listener(self)


def _cold_and_warm(jitted, *args):
    """``(compiled, cold_s, warm_s, warm_from_cache, warm_trace_s)`` of
    ``jitted.trace(*args).lower().compile()``: first against an empty persistent cache,
    then after :func:`jax.clear_caches` (``warm_trace_s``: the tracing part of ``warm_s``)."""
    with _fresh_persistent_cache():
        jax.clear_caches()
        t = time.perf_counter()
        compiled = jitted.trace(*args).lower().compile()
        cold = time.perf_counter() - t
        jax.clear_caches()
        with _CacheHits() as hits:
            t = time.perf_counter()
            traced = jitted.trace(*args)
            trace = time.perf_counter() - t
            traced.lower().compile()
            warm = time.perf_counter() - t
    return compiled, cold, warm, hits.count > 0, trace


def _cold_and_warm_exported(jitted, args, name: str, parts: dict) -> tuple:
    """Compile times of ``jitted`` through the export cache (:mod:`vntsmc_jax.export_cache`),
    against an empty persistent cache and an empty export directory, each step after
    :func:`jax.clear_caches`.

    Returns ``(compiled, times)``, ``times`` with ``cold`` (trace, export, XLA compile),
    ``warm`` (the exported program loaded, its executable from the persistent cache),
    ``warm_from_cache`` (a persistent-cache hit), ``warm_from_export`` (an export-cache
    hit), ``warm_retrace`` (what a warm start paid without the export cache: tracing and
    lowering again, the executable from the persistent cache) and ``warm_trace`` (the
    tracing alone).
    """
    with _fresh_persistent_cache() as path:
        root = Path(path)
        jax.clear_caches()
        t = time.perf_counter()
        compiled = compile_cached(jitted, args, name=name, parts=parts, cache=root / "exported")
        cold = time.perf_counter() - t
        jax.clear_caches()
        with _CacheHits() as hits:
            t = time.perf_counter()
            loaded = compile_cached(jitted, args, name=name, parts=parts, cache=root / "exported")
            warm = time.perf_counter() - t
        jax.clear_caches()
        t = time.perf_counter()
        compile_cached(jitted, args, name=name, parts=parts, cache=root / "retraced")
        retrace = time.perf_counter() - t
        jax.clear_caches()
        t = time.perf_counter()
        jitted.trace(*args)
        trace = time.perf_counter() - t
    return compiled, {"cold": cold, "warm": warm, "warm_from_cache": hits.count > 0,
                      "warm_from_export": bool(loaded.from_export_cache),
                      "warm_retrace": retrace, "warm_trace": trace}


def _schedule_timings(sc, gains, real, horizon: float, settle: float, knots: int,
                      repeats: int) -> dict:
    """The ``schedule_*`` keys (module docs): the tuner's forward and gradient programs for a
    ``knots``-knot time schedule of ``gains`` (one candidate) on the batch ``real``."""
    from tuning.evaluator import ProblemEvaluator
    from tuning.objective import Weights
    from tuning.parameterization import parameterize
    from tuning.problem import TuningProblem
    from tuning.programs import problem_parts

    par = parameterize(gains, schedule={"knots": int(knots), "span": settle}, horizon=horizon)
    pb = TuningProblem(sc, par, real, real, weights=Weights(settle_time=settle),
                       train_horizon=horizon, validate_horizon=horizon)
    ev = ProblemEvaluator(pb)
    pts = ev.device_points(ev.theta0[None])
    cg, tm = _cold_and_warm_exported(ev.program(True), (pts, real), "tuning.evaluator.grad",
                                     problem_parts(pb))
    cf = ev.program(False).lower(pts, real).compile()
    forward_s = grad_s = float("inf")
    for _ in range(repeats):  # alternate the two calls (like with like on a shared machine)
        forward_s = min(forward_s, _best(lambda: cf(pts, real), 1))
        grad_s = min(grad_s, _best(lambda: cg(pts, real), 1))
    return {"schedule_knots": int(knots), "schedule_grad_compile_s": tm["cold"],
            "schedule_grad_compile_warm_s": tm["warm"],
            "schedule_grad_compile_warm_from_cache": tm["warm_from_cache"],
            "schedule_grad_compile_warm_from_export": tm["warm_from_export"],
            "schedule_grad_compile_warm_retrace_s": tm["warm_retrace"],
            "schedule_grad_compile_warm_trace_s": tm["warm_trace"],
            "schedule_forward_s": forward_s,
            "schedule_value_and_grad_s": grad_s, "schedule_grad_over_forward": grad_s / forward_s}


def _bench_schedule(gains, knots: int, span: float):
    """``gains`` scheduled on ``knots`` time knots over ``[0, span]``, every schedulable gain,
    with fixed non-zero weights (seeded; ±20 % around the constant gains), so that the
    scheduled forward evaluates a schedule that changes the gains."""
    from vntsmc_jax import scheduled_gains

    ks = np.linspace(0.0, span, knots)
    rng = np.random.default_rng(0)
    dtype = jnp.asarray(gains.lam).dtype
    sg = scheduled_gains(gains, ks)
    w = {k: jnp.asarray(rng.uniform(-0.2, 0.2, np.shape(v)), dtype)
         for k, v in sg.weights.items()}
    return scheduled_gains(gains, ks, weights=w)


def run_benchmark(batches=D.batch, horizon: float = D.horizon, dtype: str = D.dtype,
                  repeats: int = 2, numpy_steps: int = 2000, grad: bool = D.grad,
                  progress=None, direct_disturbance: bool = D.direct_disturbance,
                  schedule_knots: int = D.schedule_knots) -> list[dict]:
    """One result dict per batch size (keys in the module docs).

    Args:
        batches: batch sizes B.
        horizon: simulated seconds (``steps = horizon / 0.5 ms``).
        dtype: ``"float64"`` (needs ``jax_enable_x64``) or ``"float32"``.
        repeats: forward and gradient timings are the best of this many calls.
        numpy_steps: samples the NumPy loop simulates for its rate (independent of the
            horizon and of B).
        grad: also time ``value_and_grad``.
        progress: ``str -> None`` for progress lines.
        direct_disturbance: time the study step with the disturbance evaluated directly
            at every integrator stage instead of by rotation.
        schedule_knots: knots of the time schedule whose tuning programs are timed
            (with ``grad``; 0: none).

    Raises:
        ValueError: for an unknown ``dtype``.
        vntsmc_jax.PrecisionError: for ``"float64"`` without ``jax_enable_x64``.
    """
    if dtype not in ("float32", "float64"):
        raise ValueError(f"dtype must be float32 or float64, got {dtype!r}")
    if dtype == "float64":
        require_float64("vntsmc bench --dtype float64")
    if isinstance(schedule_knots, bool) or int(schedule_knots) != schedule_knots \
            or schedule_knots < 0:
        raise ValueError(f"schedule_knots must be a whole number >= 0, got {schedule_knots!r}")
    say = progress or (lambda s: None)
    sc = get_scenario("arm")
    base, unc = bench_uncertainty(sc)
    gains = sc.gains["AVNTSMC"]
    loop = study_loop(sc, gains, horizon=horizon)
    disturbance = disturbance_torque.direct if direct_disturbance else disturbance_torque
    study = study_loop(sc, gains, horizon=horizon, disturbance=disturbance,
                       measurement_noise=base.has_measurement_noise)
    settle = min(1.5, 0.5 * horizon)
    config = MetricsConfig(settle_time=settle)
    real_dtype = jnp.dtype(dtype)

    def cast(tree):
        return jax.tree.map(lambda v: jnp.asarray(v, real_dtype)
                            if jnp.issubdtype(jnp.asarray(v).dtype, jnp.floating) else v, tree)

    g = cast(gains)
    steps = loop.num_steps

    # The NumPy loop: one realization, numpy_steps samples (its rate depends neither on B
    # nor on the horizon; a few samples would time its start-up rather than its loop).
    r1 = sample_realizations(unc, jax.random.key(0), 1, sc)
    kt = [float(np.asarray(getattr(r1.true_params, f))[0]) for f in ("k1", "k2", "k3", "k4", "k5")]
    km = [float(np.asarray(getattr(sc.model_params, f))) for f in ("k1", "k2", "k3", "k4", "k5")]
    gd = {k: np.asarray(v) for k, v in gains._asdict().items()}
    n_np = int(numpy_steps)
    t = time.perf_counter()
    numpy_rollout(gd, kt, km, np.asarray(r1.x0.x1[0]), np.asarray(r1.x0.x2[0]), n_np)
    numpy_rate = n_np / (time.perf_counter() - t)
    say(f"numpy loop: {numpy_rate:,.0f} steps/s")

    traces = {"forward": 0}

    def forward(g, r):  # the Python body runs once per trace (= per compilation)
        traces["forward"] += 1
        return batch_metrics(loop, g, r, config, shared_gains=True)

    fwd = jax.jit(forward)

    def loss(g, r, num_valid):
        """Mean settled RMS error over the batch's valid, non-diverged rows (shard_batch
        pads the batch with copies of its last row)."""
        m = batch_metrics(loop, g, r, config)
        valid = jnp.arange(m.diverged.shape[0]) < num_valid
        w = (valid & ~m.diverged).astype(m.rms_error.dtype)
        return jnp.sum(w * jnp.sum(m.rms_error_settled, axis=-1)) / jnp.maximum(jnp.sum(w), 1.0)

    vg = jax.jit(jax.value_and_grad(loss))
    study_fwd = jax.jit(lambda g, r: batch_metrics(study, g, r, config, shared_gains=True))
    batch_loss = jax.jit(loss)
    if schedule_knots:  # every schedulable gain on K time knots over the settle time
        sg = _bench_schedule(g, int(schedule_knots), settle)
        sloop = study_loop(sc, sg, horizon=horizon)
        sched_fwd = jax.jit(lambda g, r: batch_metrics(sloop, g, r, config, shared_gains=True))
    out = []
    for batch in batches:
        real, num_valid = shard_batch(cast(sample_realizations(unc, jax.random.key(1), batch, sc)))
        num_valid = jnp.asarray(num_valid, jnp.int32)
        compiled, compile_s, compile_warm_s, warm_hit, trace_s = _cold_and_warm(fwd, g, real)
        forward_s = _best(lambda c=compiled, r=real: c(g, r), repeats)
        # What a study waits for: the default uncertainty model, disturbance included.  Its
        # calls alternate with as many more forward calls (the ratio compares like with like
        # on a shared machine).
        real_u, _ = shard_batch(cast(sample_realizations(base, jax.random.key(1), batch, sc)))
        cs = study_fwd.lower(g, real_u).compile()
        study_s = float("inf")
        for _ in range(repeats):
            study_s = min(study_s, _best(lambda c=cs, r=real_u: c(g, r), 1))
            forward_s = min(forward_s, _best(lambda c=compiled, r=real: c(g, r), 1))
        sched = {}
        if schedule_knots:  # the scheduled law on the same realizations, alternating
            cf = sched_fwd.lower(sg, real).compile()
            sched_s = float("inf")
            for _ in range(repeats):
                sched_s = min(sched_s, _best(lambda c=cf, r=real: c(sg, r), 1))
                forward_s = min(forward_s, _best(lambda c=compiled, r=real: c(g, r), 1))
            sched = {"scheduled_knots": int(schedule_knots), "scheduled_forward_s": sched_s,
                     "scheduled_realization_steps_per_s": batch * steps / sched_s,
                     "scheduled_over_forward": forward_s / sched_s}
        metrics = compiled(g, real)
        rate = batch * steps / forward_s
        res = {"batch": batch, "steps": steps, "dtype": dtype, "devices": len(jax.devices()),
               "compile_s": compile_s, "compile_warm_s": compile_warm_s,
               "compile_warm_from_cache": warm_hit, "compile_warm_trace_s": trace_s,
               "forward_s": forward_s,
               "forward_realization_steps_per_s": rate,
               "numpy_realization_steps_per_s": numpy_rate,
               "speedup_vs_numpy": rate / numpy_rate,
               "forward_peak_bytes": _peak_bytes(compiled),
               "metrics_dtype": str(metrics.rms_error.dtype),
               "study_s": study_s,
               "study_realization_steps_per_s": batch * steps / study_s,
               "study_over_forward": forward_s / study_s,
               "study_disturbance": "direct" if direct_disturbance else "rotation", **sched}
        # Changing realizations and gains must not retrace (nor recompile).
        # (``lower().compile()`` bypasses the jit call cache: one call fills it for this shape.)
        real2, _ = shard_batch(cast(sample_realizations(unc, jax.random.key(2), batch, sc)))
        jax.block_until_ready(fwd(g, real))
        before = traces["forward"]
        jax.block_until_ready(fwd(g, real2))
        jax.block_until_ready(fwd(jax.tree.map(lambda v: v * 1.01, g), real2))
        res["recompiled"] = traces["forward"] > before
        if grad:
            parts = {"steps": steps, "settle_time": settle, "direct": direct_disturbance}
            cg, tm = _cold_and_warm_exported(vg, (g, real, num_valid), "bench.value_and_grad",
                                             parts)
            res["grad_compile_s"], res["grad_compile_warm_s"] = tm["cold"], tm["warm"]
            res["grad_compile_warm_trace_s"] = tm["warm_trace"]
            res["grad_compile_warm_retrace_s"] = tm["warm_retrace"]
            res["grad_compile_warm_from_cache"] = tm["warm_from_cache"]
            res["grad_compile_warm_from_export"] = tm["warm_from_export"]
            # Its calls alternate with as many more forward calls, as the study's do.
            grad_s = float("inf")
            for _ in range(repeats):
                grad_s = min(grad_s, _best(lambda c=cg, r=real: c(g, r, num_valid), 1))
                forward_s = min(forward_s, _best(lambda c=compiled, r=real: c(g, r), 1))
            res["value_and_grad_s"] = grad_s
            res["grad_over_forward"] = grad_s / forward_s
            res["grad_peak_bytes"] = _peak_bytes(cg)
            res["loss"] = float(cg(g, real, num_valid)[0])
            if schedule_knots:
                res.update(_schedule_timings(sc, g, real, horizon, settle, schedule_knots,
                                             repeats))
        else:
            res["loss"] = float(batch_loss(g, real, num_valid))
        say(f"batch {batch}: {rate:,.0f} realization-steps/s, study "
            f"{res['study_realization_steps_per_s']:,.0f}")
        out.append(res)
    return out


def _line(r: dict) -> str:
    """The one-line summary of a batch size's result."""
    line = (f"batch {r['batch']:5d}: {r['forward_realization_steps_per_s'] / 1e6:7.3f} M "
            f"realization-steps/s ({r['speedup_vs_numpy']:,.0f}x NumPy), forward "
            f"{r['forward_s']:.2f} s on {r['devices']} device(s), compile "
            f"{r['compile_s']:.1f} s (warm {r['compile_warm_s']:.1f} s); study "
            f"{r['study_realization_steps_per_s'] / 1e6:.3f} M/s "
            f"({r['study_over_forward']:.0%} of forward, disturbance by "
            f"{r['study_disturbance']})")
    if "scheduled_over_forward" in r:
        line += (f"; {r['scheduled_knots']}-knot scheduled forward "
                 f"{r['scheduled_realization_steps_per_s'] / 1e6:.3f} M/s "
                 f"({r['scheduled_over_forward']:.0%} of the constant law's)")
    if "value_and_grad_s" in r:
        mb = (r["grad_peak_bytes"] or 0) / 2**20
        line += (f", value_and_grad {r['value_and_grad_s']:.2f} s "
                 f"({r['grad_over_forward']:.2f}x), grad peak {mb:.0f} MiB, grad "
                 f"compile {r['grad_compile_s']:.1f} s (warm "
                 f"{r['grad_compile_warm_s']:.1f} s from the export cache, "
                 f"{r['grad_compile_warm_retrace_s']:.1f} s retraced)")
    if "schedule_grad_compile_s" in r:
        line += (f"; {r['schedule_knots']}-knot schedule: gradient "
                 f"{r['schedule_grad_over_forward']:.2f}x its forward, compile "
                 f"{r['schedule_grad_compile_s']:.1f} s (warm "
                 f"{r['schedule_grad_compile_warm_s']:.1f} s)")
    return line


def bench_job(spec: BenchSpec | None = None, /, **fields) -> list[dict]:
    """Run the whole job: ``spec`` (default ``BenchSpec()``, with ``fields`` replaced) on
    ``host_devices`` CPU devices (:func:`~vntsmc_cli._jax_setup.use_host_devices`, before
    JAX creates its backend), ``bench.json`` in ``spec.out``, a line per batch size on
    stdout (``spec.json``: its JSON object instead), progress on stderr.

    Returns:
        The results (:func:`run_benchmark`).
    """
    spec = replace(spec or D, **fields)
    spec.check()
    asked = use_host_devices(spec.host_devices)
    want = (os.cpu_count() or 1) if spec.host_devices is None else spec.host_devices
    if asked and jax.default_backend() == "cpu" and jax.device_count() != want:
        print(f"note: JAX was initialized before --host-devices could take effect: "
              f"{jax.device_count()} device(s), not {want}", file=sys.stderr)

    def log(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    results = run_benchmark(tuple(spec.batch), spec.horizon, spec.dtype, grad=spec.grad,
                            progress=log, direct_disturbance=spec.direct_disturbance,
                            schedule_knots=spec.schedule_knots)
    out = Path(spec.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench.json").write_text(json.dumps(results, indent=2) + "\n")
    for r in results:
        print(json.dumps(r) if spec.json else _line(r))
    print(f"wrote {out / 'bench.json'}", file=sys.stderr)
    return results
