"""Batched studies: ``vmap`` of the closed loop over realizations, metrics streamed in the scan.

:func:`batch_metrics` runs the loop of one realization with a metrics accumulator in
its carry (nothing is recorded per sample, so memory does not grow with the horizon),
``vmap``-ed over the batch of :class:`~vntsmc_jax.uncertainty.Realizations`.  It is pure:
``jit`` it, differentiate it with respect to the gains, or shard its batch
(:mod:`vntsmc_jax._sharding`).

Time runs as two nested scans, ``N = q·m + r`` samples in ``q`` blocks of ``m ≈ √N``
(plus a tail of ``r``), with each block under ``jax.checkpoint`` and each sample inside a
block under a second ``jax.checkpoint``: reverse-mode autodiff stores only the
block-boundary carries, recomputes one block at a time storing only its per-sample
carries, and re-derives one sample's intermediates at a time in the backward pass.
Gradient memory is ``O(B·(N/m + m))`` carries instead of ``O(B·N)`` residuals; the time
is about one forward pass more than a single-level checkpoint would need in FLOPs, but
far less memory traffic, which dominates on CPU.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp

from ._metrics import Metrics, MetricsConfig, finalize, init_accumulator, update_accumulator
from ._rollout import ClosedLoop, Trajectory
from .uncertainty import Realizations, disturbance_torque, noisy_measurement

__all__ = ["batch_metrics", "batch_trajectories", "block_size", "run_metrics", "study_loop"]


def study_loop(scenario, gains=None, *, horizon: float | None = None,
               measurement_noise: bool = False, controller_options=None, **config) -> ClosedLoop:
    """A :class:`ClosedLoop` of ``scenario`` wired for realizations.

    The loop's disturbance is :func:`~vntsmc_jax.uncertainty.disturbance_torque`, and
    with ``measurement_noise`` its measurement stage is
    :func:`~vntsmc_jax.uncertainty.noisy_measurement` (pass
    ``uncertainty.has_measurement_noise``).

    >>> from vntsmc_jax import get_scenario
    >>> loop = study_loop(get_scenario("arm"), "AVNTSMC", horizon=0.01)
    >>> loop.num_steps
    20
    """
    config.setdefault("disturbance", disturbance_torque)
    if measurement_noise:
        config.setdefault("measurement", noisy_measurement)
    return scenario.closed_loop(gains, horizon=horizon, controller_options=controller_options,
                                **config)


def block_size(num_steps: int) -> int:
    """Checkpoint block length ``m ≈ √N`` (the remainder runs as a tail)."""
    return max(1, int(round(math.sqrt(num_steps))))


def _late_from(loop: ClosedLoop, config: MetricsConfig) -> int:
    dt = loop.sampling_period
    k = int(math.ceil(config.settle_time / dt - 1e-9))
    if not 0 <= k < loop.num_steps:
        raise ValueError(
            f"settle_time={config.settle_time} s must lie in [0, horizon="
            f"{loop.num_steps * dt:g} s)")
    return k


def run_metrics(loop: ClosedLoop, gains, true_params, model_params, x0, disturbance_params=None,
                measurement_params=None, config: MetricsConfig = MetricsConfig(),
                block: int | None = None) -> Metrics:
    """Metrics (M1)-(M7) of one rollout, accumulated inside the scan (one realization).

    Same arguments as :meth:`ClosedLoop.rollout` plus the metrics ``config`` and the
    checkpoint ``block`` length (default :func:`block_size`).
    """
    dt = loop.sampling_period
    num_steps = loop.num_steps
    late_from = _late_from(loop, config)
    m = block_size(num_steps) if block is None else int(block)
    carry = loop.init(gains, x0)
    acc = init_accumulator(loop.plant.n, carry.x.x1.dtype)
    upd = partial(update_accumulator, dt=dt, late_from=late_from, tolerance=config.tolerance,
                  saturation=loop.saturation)

    def one(state, k):
        c, a = state
        c2, rec = loop.step(gains, true_params, model_params, disturbance_params, c, k,
                            measurement_params)
        e = c.x.x1 - rec.x1d  # true (not measured) error at t_k
        alive = ~c.diverged
        return (c2, upd(a, k, e, rec.u, rec.u_raw, alive)), None

    # Per-sample remat inside each block: the block's recomputation stores only the
    # carry of each sample, and the backward pass re-derives one sample's intermediates
    # at a time (far fewer stacked residual buffers than saving them all).  Both
    # checkpoints sit inside scans, which already prevent CSE across iterations.
    body = jax.checkpoint(one, prevent_cse=False)

    def run(state, start, length):
        ks = start + jnp.arange(length)
        return jax.lax.scan(body, state, ks)[0]

    @partial(jax.checkpoint, prevent_cse=False)
    def block_fn(state, j):
        return run(state, j * m, m), None

    q, r = divmod(num_steps, m)
    state = (carry, acc)
    state = jax.lax.scan(block_fn, state, jnp.arange(q))[0]
    if r:
        state = jax.checkpoint(lambda s: run(s, q * m, r))(state)
    carry, acc = state
    return finalize(acc, carry.diverged, carry.divergence_time, num_steps=num_steps,
                    late_from=late_from, dt=dt)


def batch_metrics(loop: ClosedLoop, gains, realizations: Realizations,
                  config: MetricsConfig = MetricsConfig(), block: int | None = None) -> Metrics:
    """Metrics of every realization: ``vmap`` of :func:`run_metrics`; leaves (B, ...).

    Pure and differentiable in ``gains`` (shared by the batch); ``jit`` it with
    ``loop``, ``config`` and ``block`` static.  Build ``loop`` with :func:`study_loop`.

    >>> import jax
    >>> from vntsmc_jax import get_scenario
    >>> from vntsmc_jax.uncertainty import default_uncertainty, sample_realizations
    >>> sc = get_scenario("arm")
    >>> loop = study_loop(sc, "AVNTSMC", horizon=0.05)
    >>> r = sample_realizations(default_uncertainty(sc), jax.random.key(0), 3, sc)
    >>> m = batch_metrics(loop, sc.gains["AVNTSMC"], r, MetricsConfig(settle_time=0.01))
    >>> m.rms_error.shape
    (3, 2)
    >>> loss = lambda g: batch_metrics(loop, g, r, MetricsConfig(0.01)).rms_error.mean()
    >>> grads = jax.grad(loss)(sc.gains["AVNTSMC"])
    """

    def one(g, real):
        return run_metrics(loop, g, real.true_params, real.model_params, real.x0,
                           real.disturbance_params, real.measurement_params, config, block)

    # The gains are broadcast to the batch before the vmap: in reverse mode each
    # realization then accumulates its own gains cotangent through the scan and the sum
    # over the batch happens once, at the end (with the shared gains as a vmap constant,
    # every sample of the backward scan reduces over the batch, and a sharded batch
    # all-reduces across devices at every sample).
    num = jax.tree.leaves(realizations)[0].shape[0]
    per_realization = jax.tree.map(lambda v: jnp.broadcast_to(v, (num,) + jnp.shape(v)), gains)
    return jax.vmap(one)(per_realization, realizations)


def batch_trajectories(loop: ClosedLoop, gains, realizations: Realizations) -> Trajectory:
    """Full trajectories of a (small) batch: ``vmap`` of :meth:`ClosedLoop.rollout`.

    Select a subset first (``jax.tree.map(lambda v: v[:8], r)``) and build the loop with
    ``record_every`` to decimate; leaves are (B, N / record_every, ...).
    """

    def one(real):
        return loop.rollout(gains, real.true_params, real.model_params, real.x0,
                            real.disturbance_params, real.measurement_params)

    return jax.vmap(one)(realizations)
