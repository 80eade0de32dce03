"""Batched studies: ``vmap`` of the closed loop over realizations, metrics streamed in the scan.

:func:`batch_metrics` runs the loop of one realization with a metrics accumulator in
its carry (nothing is recorded per sample, so memory does not grow with the horizon),
``vmap``-ed over the batch of :class:`~vntsmc_jax.uncertainty.Realizations`.  It is pure:
``jit`` it, differentiate it with respect to the gains, or shard its batch
(:mod:`vntsmc_jax._sharding`).

The scan is :func:`~vntsmc_jax._rollout.drive`, the one driver every consumer uses;
its streaming mode checkpoints blocks of ``m ≈ √N`` samples (one level), so gradient
memory is ``O(B·(N/m + m))`` per-sample residuals instead of ``O(B·N)``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._metrics import Metrics, MetricsConfig
from ._rollout import ClosedLoop, Trajectory, block_size, drive
from .uncertainty import Realizations, disturbance_torque, noisy_measurement

__all__ = ["batch_metrics", "batch_trajectories", "block_size", "run_metrics", "study_loop"]


def study_loop(scenario, gains=None, *, horizon: float | None = None,
               measurement_noise: bool = False, controller_options=None, cache: dict | None = None,
               **config) -> ClosedLoop:
    """A :class:`ClosedLoop` of ``scenario`` wired for realizations.

    The loop's disturbance is :func:`~vntsmc_jax.uncertainty.disturbance_torque`, and
    with ``measurement_noise`` its measurement stage is
    :func:`~vntsmc_jax.uncertainty.noisy_measurement` (pass
    ``uncertainty.has_measurement_noise``).  ``cache``: reuse one loop per program
    (:meth:`~vntsmc_jax.Scenario.loop_for`).

    >>> from vntsmc_jax import get_scenario
    >>> loop = study_loop(get_scenario("arm"), "AVNTSMC", horizon=0.01)
    >>> loop.num_steps
    20
    """
    config.setdefault("disturbance", disturbance_torque)
    if measurement_noise:
        config.setdefault("measurement", noisy_measurement)
    return scenario.loop_for(gains, cache, horizon=horizon,
                             controller_options=controller_options, **config)


def run_metrics(loop: ClosedLoop, gains, true_params, model_params, x0, disturbance_params=None,
                measurement_params=None, config: MetricsConfig = MetricsConfig(),
                block: int | None = None, truncate: int = 0,
                checkpoint: bool = True) -> Metrics:
    """Metrics of one rollout, accumulated inside the scan (one realization).

    :func:`~vntsmc_jax._rollout.drive` in its streaming mode, checkpointed in blocks of
    ``block`` samples (default :func:`~vntsmc_jax._rollout.block_size`); ``truncate``:
    truncated-BPTT window (0: the exact gradient).  ``checkpoint=False`` keeps every
    sample's residuals for the reverse pass instead of recomputing each block (memory
    ``O(N)`` per realization; the same values and the same gradient up to the order of
    the reverse's sums).
    """
    return drive(loop, gains, true_params, model_params, x0, disturbance_params,
                 measurement_params, metrics=config, block=block, checkpoint=checkpoint,
                 truncate=truncate).metrics


def batch_metrics(loop: ClosedLoop, gains, realizations: Realizations,
                  config: MetricsConfig = MetricsConfig(), block: int | None = None,
                  truncate: int = 0, shared_gains: bool = False) -> Metrics:
    """Metrics of every realization: ``vmap`` of :func:`run_metrics`; leaves (B, ...).

    Pure and differentiable in ``gains`` (shared by the batch); ``jit`` it with
    ``loop``, ``config``, ``block`` and ``shared_gains`` static.  ``shared_gains=True`` is
    for forward-only use (studies, benchmarks): the same values (to rounding, which a
    chaotic run amplifies), and a gain schedule evaluated once per sample for the whole
    batch, not per realization; differentiate the default, whose reverse pass sums the
    realizations' gains cotangents once, at the end.  Build ``loop`` with :func:`study_loop`.

    >>> import jax
    >>> from vntsmc_jax import get_scenario
    >>> from vntsmc_jax.uncertainty import default_uncertainty, sample_realizations
    >>> sc = get_scenario("arm")
    >>> loop = study_loop(sc, "AVNTSMC", horizon=0.05)
    >>> r = sample_realizations(default_uncertainty(sc), jax.random.key(0), 4, sc)
    >>> study = jax.jit(batch_metrics, static_argnames=("loop", "config", "block"))
    >>> m = study(loop, sc.gains["AVNTSMC"], r, MetricsConfig(settle_time=0.01))
    >>> m.rms_error.shape
    (4, 2)

    Its gradient compiles the backward scan too, which takes a while on a CPU:

    >>> loss = lambda g: study(loop, g, r, MetricsConfig(0.01)).rms_error.mean()
    >>> grads = jax.grad(loss)(sc.gains["AVNTSMC"])  # doctest: +SKIP
    """

    def one(g, real):
        return run_metrics(loop, g, real.true_params, real.model_params, real.x0,
                           real.disturbance_params, real.measurement_params, config, block,
                           truncate)

    # The gains are broadcast to the batch before the vmap: in reverse mode each
    # realization then accumulates its own gains cotangent through the scan and the sum
    # over the batch happens once, at the end (with the shared gains as a vmap constant,
    # every sample of the backward scan reduces over the batch, and a sharded batch
    # all-reduces across devices at every sample).  A forward-only caller passes
    # ``shared_gains=True``: the gains stay one vmap constant, so whatever depends on the
    # gains alone (a time schedule's gains at each sample, their exponentials) is computed
    # once per sample for the whole batch instead of once per realization.
    if shared_gains:
        return jax.vmap(lambda real: one(gains, real))(realizations)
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
