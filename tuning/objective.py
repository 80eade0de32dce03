"""The tuning objective: streaming per-realization metrics and their weighted, risk-aware sum.

For one realization the closed loop runs ``N`` samples ``t_k = k Ts`` and accumulates,
inside the scan (memory independent of the horizon):

    MSE_i   = Σ_{t_k >= t_s} e_i(t_k)^2 / #{t_k >= t_s}            tracking, after settle time t_s
    TV_i    = Σ_k |u_i(t_k) - u_i(t_{k-1})| / T                     chattering (N·m/s)
    SQ_i    = Σ_k (u_i(t_k) - u_i(t_{k-1}))^2 / (Ts T)               squared increments (option)
    SAT     = Σ_{k,i} ρ_ki / (1 + ρ_ki) / (n N),  ρ = max(|u_raw,i|/ū_i - 1, 0)   saturation
    EFF     = Σ_{k,i} (u_i / ū_i)^2 / (n N)                          control effort
    DIV     = 1 if the run diverged, else 0

and the per-realization loss is the documented weighted sum (defaults in :class:`Weights`)

    ℓ = w_track m0 log(1 + Σ_i c_i MSE_i / m0) + w_chat Σ_i TV_i + w_sat SAT + w_eff EFF
        + w_div DIV

The tracking term equals ``w_track Σ c_i MSE_i`` for errors well below ``m0``
(``tracking_scale``, default 0.01 rad², an RMS error of 0.1 rad) and grows only
logarithmically for a run that has lost tracking, so one such run (MSE ~1e3 rad² with
the paper's gains) cannot drown the batch gradient.  ``tracking_scale = 0`` gives the
plain weighted MSE.

The batch objective is a risk measure of the ℓ over realizations: the mean, or
CVaR_α, the mean of the worst ``ceil(α B)`` losses.

Gradients (see :mod:`tuning.gradients`): the sampled loop with a thin boundary layer
is locally expanding (the one-step Jacobian has eigenvalues far above 1), so a
gradient through thousands of samples overflows.  ``truncate = W`` cuts the
gradient path of the state every ``W`` samples (truncated backpropagation through
time: the forward run is exact and unchanged; each window contributes its local
sensitivity), and each window is checkpointed.  ``truncate = 0`` is the exact gradient.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from vntsmc_jax import ClosedLoop

__all__ = ["Metrics", "Weights", "loss_terms", "risk", "rollout_metrics", "TERMS"]

Array = jax.Array

TERMS = ("tracking", "chattering", "saturation", "effort", "divergence")


class Weights(NamedTuple):
    """Objective weights and options (defaults documented; units in brackets).

    ``tracking = 1e3`` [1/rad²]: an RMS error of 0.03 rad costs about 1.
    ``chattering = 1e-3`` [s/(N·m)]: 1000 N·m/s of torque variation costs 1, so the
    paper's chattering NTSMC (~3e4 N·m/s) pays ~30 while a smooth law (~100) pays ~0.1.
    ``saturation = 10``: a law saturated all the time with a large excess pays ~10.
    ``effort = 0``: off by default.  ``divergence = 1e3``: a diverged run costs more
    than any tracking loss of a run that tracks.
    """

    tracking: float = 1e3
    chattering: float = 1e-3
    saturation: float = 10.0
    effort: float = 0.0
    divergence: float = 1e3
    tracking_scale: float = 1e-2  # m0 [rad²]; 0: plain weighted MSE
    joint_weights: tuple | None = None  # (n,) c_i, default all 1
    settle_time: float = 0.5  # t_s [s]
    chattering_measure: str = "tv"  # "tv" or "squared"
    risk: str = "mean"  # "mean" or "cvar"
    alpha: float = 0.25  # CVaR level: the worst α-fraction

    def check(self) -> Weights:
        for k in ("tracking", "chattering", "saturation", "effort", "divergence", "settle_time",
                  "tracking_scale"):
            v = getattr(self, k)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"weight {k!r} must be a finite number >= 0, got {v!r}")
        if self.chattering_measure not in ("tv", "squared"):
            raise ValueError(f"chattering_measure must be 'tv' or 'squared', got "
                             f"{self.chattering_measure!r}")
        if self.risk not in ("mean", "cvar"):
            raise ValueError(f"risk must be 'mean' or 'cvar', got {self.risk!r}")
        if not 0 < self.alpha <= 1:
            raise ValueError(f"alpha must lie in (0, 1], got {self.alpha!r}")
        return self


class Metrics(NamedTuple):
    """Per-realization closed-loop metrics (add a leading batch axis B when vmapped)."""

    mse: Array  # (n,) tracking MSE after the settle time [rad²]
    tv: Array  # (n,) torque total variation per second [N·m/s]
    sq: Array  # (n,) squared increments per second, Σ Δu² / (Ts T) [(N·m)²/s²·s]
    max_err: Array  # (n,) max |e| after the settle time [rad]
    sat: Array  # () mean of ρ/(1+ρ), ρ the relative excess over the limit (in [0, 1))
    sat_frac: Array  # () fraction of samples with some input saturated
    effort: Array  # () mean (u/ū)²
    diverged: Array  # () 1.0 if the run diverged


class _Acc(NamedTuple):
    se: Array  # (n,)
    tv: Array  # (n,)
    sq: Array  # (n,)
    emax: Array  # (n,)
    sat: Array  # ()
    satn: Array  # ()
    eff: Array  # ()
    u_prev: Array  # (n,)


def rollout_metrics(loop: ClosedLoop, gains, real, *, settle_time: float = 0.5,
                    truncate: int = 0) -> Metrics:
    """Run one realization through ``loop`` and return its :class:`Metrics` (streaming).

    Args:
        loop: a configured :class:`~vntsmc_jax.ClosedLoop` (its ``step`` is used; its
            ``record_every`` is ignored).
        gains: controller gains.
        real: one row of :class:`~vntsmc_jax.uncertainty.Realizations` (fields
            ``true_params``, ``model_params``, ``x0``, ``disturbance_params``,
            ``measurement_params``).
        settle_time: t_s of the tracking terms [s].
        truncate: W > 0 cuts the state's gradient every W samples (truncated BPTT);
            0: the exact gradient.  ``loop.num_steps`` must be a multiple of W.

    Returns:
        :class:`Metrics` of this run.

    >>> import jax
    >>> from vntsmc_jax import get_scenario, study_loop
    >>> from vntsmc_jax.uncertainty import nominal_realizations
    >>> sc = get_scenario("arm")
    >>> loop = study_loop(sc, horizon=0.01)
    >>> real = jax.tree.map(lambda v: v[0], nominal_realizations(sc, 1))
    >>> m = rollout_metrics(loop, sc.gains["AVNTSMC"], real, settle_time=0.0)
    >>> m.mse.shape
    (2,)
    """
    n = loop.plant.n
    N = loop.num_steps
    W = N if truncate in (0, None) else int(truncate)
    if W < 1 or N % W:
        raise ValueError(f"truncate={truncate} must divide the number of samples {N}")
    dt = loop.sampling_period
    lim = jnp.asarray(loop.saturation if loop.saturation is not None else (1.0,) * n)
    k_settle = int(math.ceil(settle_time / dt - 1e-9))
    if k_settle >= N:
        raise ValueError(f"settle_time {settle_time} s leaves no samples of a {N * dt} s horizon")
    mparams = getattr(real, "measurement_params", None)
    extra = {} if mparams is None else {"measurement_params": mparams}

    def one(c, k):
        carry, acc = c
        carry, rec = loop.step(gains, real.true_params, real.model_params,
                               real.disturbance_params, carry, k, **extra)
        after = (k >= k_settle).astype(rec.e.dtype)
        du = jnp.where(k > 0, rec.u - acc.u_prev, jnp.zeros_like(rec.u))
        excess = jnp.maximum(jnp.abs(rec.u_raw) - lim, 0.0) / lim
        acc = _Acc(
            acc.se + after * rec.e**2,
            acc.tv + jnp.abs(du),
            acc.sq + du**2,
            jnp.maximum(acc.emax, after * jnp.abs(rec.e)),
            acc.sat + jnp.sum(excess / (1.0 + excess)),
            acc.satn + jnp.any(excess > 0).astype(rec.e.dtype),
            acc.eff + jnp.sum((rec.u / lim) ** 2),
            rec.u,
        )
        return (carry, acc), None

    def window(c, j):
        carry, acc = c
        # Truncated BPTT: the state enters each window as a constant.
        carry = carry._replace(x=jax.lax.stop_gradient(carry.x),
                               ctrl=jax.lax.stop_gradient(carry.ctrl)) if W < N else carry
        c, _ = jax.lax.scan(one, (carry, acc), j * W + jnp.arange(W))
        return c, None

    carry = loop.init(gains, real.x0)
    z = jnp.zeros((n,), dtype=carry.x.x1.dtype)
    zs = jnp.zeros((), dtype=z.dtype)
    acc = _Acc(z, z, z, z, zs, zs, zs, z)
    (carry, acc), _ = jax.lax.scan(jax.checkpoint(window), (carry, acc), jnp.arange(N // W))
    T = N * dt
    return Metrics(
        mse=acc.se / (N - k_settle),
        tv=acc.tv / T,
        sq=acc.sq / (dt * T),
        max_err=acc.emax,
        sat=acc.sat / (n * N),
        sat_frac=acc.satn / N,
        effort=acc.eff / (n * N),
        diverged=carry.diverged.astype(z.dtype),
    )


def loss_terms(m: Metrics, w: Weights) -> dict:
    """The weighted terms of ℓ for (a batch of) metrics: ``{term: (...,)}``."""
    n = m.mse.shape[-1]
    c = jnp.ones((n,)) if w.joint_weights is None else jnp.asarray(w.joint_weights, dtype=float)
    c = c.reshape((1,) * (m.mse.ndim - 1) + (n,))
    chat = m.tv if w.chattering_measure == "tv" else m.sq
    return {
        "tracking": w.tracking * (
            w.tracking_scale * jnp.log1p(jnp.sum(c * m.mse, axis=-1) / w.tracking_scale)
            if w.tracking_scale else jnp.sum(c * m.mse, axis=-1)),
        "chattering": w.chattering * jnp.sum(chat, axis=-1),
        "saturation": w.saturation * m.sat,
        "effort": w.effort * m.effort,
        "divergence": w.divergence * m.diverged,
    }


def risk_weights(losses: Array, w: Weights) -> Array:
    """Weights ``ω`` (B,) with ``Σ ω = 1`` so that the risk is ``Σ ω_b ℓ_b``.

    Mean: ``1/B``.  CVaR_α: ``1/k`` on the ``k = ceil(α B)`` largest losses (a
    subgradient of CVaR), 0 elsewhere; non-finite losses count as the worst.
    """
    B = losses.shape[0]
    if w.risk == "mean":
        return jnp.full((B,), 1.0 / B)
    k = max(1, int(math.ceil(w.alpha * B - 1e-9)))
    key = jnp.where(jnp.isfinite(losses), losses, jnp.inf)
    _, idx = jax.lax.top_k(key, k)
    return jnp.zeros((B,)).at[idx].set(1.0 / k)


def risk(losses: Array, w: Weights) -> Array:
    """The risk measure of per-realization losses (B,): mean or CVaR_α."""
    om = jax.lax.stop_gradient(risk_weights(losses, w))
    return jnp.sum(om * losses)


def batch_objective(metrics: Metrics, w: Weights) -> tuple[Array, dict]:
    """``(risk of ℓ, {term: risk-weighted mean})`` of a batch of metrics (B, ...)."""
    terms = loss_terms(metrics, w)
    per = sum(terms.values())
    om = jax.lax.stop_gradient(risk_weights(per, w))
    return jnp.sum(om * per), {k: jnp.sum(om * v) for k, v in terms.items()}


