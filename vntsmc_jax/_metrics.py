"""Per-run performance metrics, accumulated sample by sample inside the scan.

A :class:`MetricsAccumulator` is updated once per sample with the true tracking error
``e_k = x1(t_k) - x1d(t_k)`` (not the measured one), the applied torque ``u_k`` and the
law's output before saturation; :func:`finalize` turns it into :class:`Metrics`.  The
memory is independent of the horizon.  With ``N`` samples, ``K`` of them at or after
``settle_time``, ``T = N·Ts``:

    rms_error_i      = sqrt(Σ_k e_ki² / N)          max_error_i = max_k |e_ki|          (M1)
    rms_error_settled, max_error_settled: the same over the K samples t_k >= settle_time (M2)
    settle_time_i    = t of the last sample with |e_ki| > tolerance, plus Ts (0: never;
                       T: still outside at the end)                                     (M3)
    overshoot        = max(0, max_k -sign(e_1(0)) e_1k), joint 1 crossing past zero     (M4)
    peak_torque_i    = max_k |u_ki|,  rms_torque_i = sqrt(Σ_k u_ki² / N)                (M5)
    saturated_fraction_i = #{k : |u_raw_ki| > limit_i} / N                              (M6)
    torque_variation_i   = Σ_{k>=1} |u_ki - u_(k-1)i| / T   (chattering, N·m/s)          (M7)

Once a run diverges the accumulator stops updating (the metrics describe the run up to
its divergence) and non-finite inputs are masked, so metrics and their gradients stay
finite; :func:`~vntsmc_jax.summarize` excludes diverged runs.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["METRIC_NAMES", "Metrics", "MetricsAccumulator", "MetricsConfig"]

Array = jax.Array


class MetricsConfig(NamedTuple):
    """Static settings of the metrics (hashable)."""

    settle_time: float = 1.5  # s, start of the "settled" window (M2)
    tolerance: float = 0.01  # error band of the settle time (M3), x1 units (rad)


class Metrics(NamedTuple):
    """Per-run metrics (M1)-(M7); batched, every leaf gains a leading axis ``B``."""

    rms_error: Array  # (n,)
    max_error: Array  # (n,)
    rms_error_settled: Array  # (n,)
    max_error_settled: Array  # (n,)
    settle_time: Array  # (n,) s
    overshoot: Array  # () joint 1
    peak_torque: Array  # (n,)
    rms_torque: Array  # (n,)
    saturated_fraction: Array  # (n,)
    torque_variation: Array  # (n,) per second
    diverged: Array  # () bool
    divergence_time: Array  # () s, inf if the run did not diverge


METRIC_NAMES = Metrics._fields


class MetricsAccumulator(NamedTuple):
    sum_e2: Array  # (n,)
    max_e: Array  # (n,)
    sum_e2_late: Array  # (n,)
    max_e_late: Array  # (n,)
    last_out: Array  # (n,) time of the last sample outside the tolerance, plus Ts
    sign0: Array  # () sign of e_1(0)
    overshoot: Array  # ()
    peak_u: Array  # (n,)
    sum_u2: Array  # (n,)
    sat_count: Array  # (n,)
    tv: Array  # (n,)
    u_prev: Array  # (n,)


def init_accumulator(n: int, dtype) -> MetricsAccumulator:
    z = jnp.zeros((n,), dtype)
    return MetricsAccumulator(z, z, z, z, z, jnp.zeros((), dtype), jnp.zeros((), dtype),
                              z, z, z, z, z)


def _finite(v: Array) -> Array:
    return jnp.where(jnp.isfinite(v), v, jnp.zeros_like(v))


def update_accumulator(acc: MetricsAccumulator, k: Array, e: Array, u: Array, u_raw: Array,
                       alive: Array, *, dt: float, late_from: int, tolerance: float,
                       saturation) -> MetricsAccumulator:
    """Fold sample ``k`` into ``acc`` (no change unless ``alive``)."""
    e, u, u_raw = _finite(e), _finite(u), _finite(u_raw)
    ae, au = jnp.abs(e), jnp.abs(u)
    late = k >= late_from
    first = k == 0
    sign0 = jnp.where(first, jnp.sign(e[0]), acc.sign0)
    if saturation is None:
        sat = jnp.zeros_like(u)
    else:
        sat = (jnp.abs(u_raw) > jnp.asarray(saturation, u.dtype)).astype(u.dtype)
    t_next = (k + 1) * dt
    new = MetricsAccumulator(
        sum_e2=acc.sum_e2 + e * e,
        max_e=jnp.maximum(acc.max_e, ae),
        sum_e2_late=acc.sum_e2_late + jnp.where(late, e * e, 0.0),
        max_e_late=jnp.where(late, jnp.maximum(acc.max_e_late, ae), acc.max_e_late),
        last_out=jnp.where(ae > tolerance, t_next, acc.last_out),
        sign0=sign0,
        overshoot=jnp.maximum(acc.overshoot, -sign0 * e[0]),
        peak_u=jnp.maximum(acc.peak_u, au),
        sum_u2=acc.sum_u2 + u * u,
        sat_count=acc.sat_count + sat,
        tv=acc.tv + jnp.where(first, 0.0, jnp.abs(u - acc.u_prev)),
        u_prev=u,
    )
    return jax.tree.map(lambda a, b: jnp.where(alive, b, a), acc, new)


def _safe_sqrt(x: Array) -> Array:
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def finalize(acc: MetricsAccumulator, diverged: Array, divergence_time: Array, *,
             num_steps: int, late_from: int, dt: float) -> Metrics:
    """Metrics from the accumulator after ``num_steps`` samples."""
    n_late = num_steps - late_from
    horizon = num_steps * dt
    return Metrics(
        rms_error=_safe_sqrt(acc.sum_e2 / num_steps),
        max_error=acc.max_e,
        rms_error_settled=_safe_sqrt(acc.sum_e2_late / n_late),
        max_error_settled=acc.max_e_late,
        settle_time=jnp.minimum(acc.last_out, horizon),
        overshoot=acc.overshoot,
        peak_torque=acc.peak_u,
        rms_torque=_safe_sqrt(acc.sum_u2 / num_steps),
        saturated_fraction=acc.sat_count / num_steps,
        torque_variation=acc.tv / horizon,
        diverged=diverged,
        divergence_time=divergence_time,
    )
